"""Does the recommended learner hold beyond the default? An evaluation suite against BO libraries.

Runs ``"best"`` (QuadGP) and the external Bayesian optimisers (``external.py``: scikit-optimize's
``gp_minimize``, ``bayes_opt``, Optuna's ``GPSampler``, a standard BoTorch loop, each with its
defaults) on every configuration of ``CONFIGS`` (``TwoLinkISS-v0`` with six truths across the
box, other gains and cost weights, noise of std 0.01 and 0.05; ``SoftLandingISS-v0``, the
actuator, with and without noise; ``ThreeLinkISS-v0``, d = 3, and ``TwoLinkISSFull-v0``, d = 4,
each without noise and at both noise levels; ``ThreeLinkISSFull-v0``, d = 9; the robots from their
URDFs, ``PandaISS-v0``, d = 7, ``UR5ISS-v0``, d = 6, and ``PandaISSFull-v0``, d = 49), 10 seeds each
(5 at d = 9, 3 at d = 49), and prints per configuration the median and the worst estimate error
``|theta_hat - theta|`` over the seeds at its budgets (d = 2: 10, 15, 20 trials; d > 2: 5d, 10d,
20d; d = 9: 5d and 10d; d = 49: 5d for every learner, 10d and 20d for QuadGP only). Each
library's estimate is given twice: its best observed point, and the minimiser of its own model's
posterior mean fitted on the same trials. QuadGP's estimate is always its posterior-mean
minimiser; on the noisy d = 2 configurations it also runs to 50 and 100 trials (does it
converge?). Then the targets, each met or not with the figures,
the learners' overhead (wall time minus time in the environment) and the coverage of QuadGP's
90 % credible regions (``QuadGP.credible_region``) of the truth.

    python benchmarks/learner_suite.py                       # the configurations before the robots: about 2 hours
    python benchmarks/learner_suite.py --configs panda-d7 ur5-d6 panda-d49 --learners best optuna --seeds 0 1 2
    python benchmarks/learner_suite.py --configs default noise-0.01 --seeds 0 1 2
    python benchmarks/learner_suite.py --backend dask --scheduler tcp://HOST:8786   # on a Dask cluster
    python benchmarks/learner_suite.py --backend ray --scheduler auto              # on a Ray cluster

The (configuration, learner, seed) runs go through the run queue (``runqueue.py``: local
processes, or a Dask or Ray cluster), longest first.

Finished runs are kept in ``--out``/runs (one JSON file per configuration, learner and seed) and
reused by a later call only if the configuration, the budget, the learner's code and library
version and the environment's costs at two fixed estimates are unchanged (``--no-resume``: run
everything again). The report (Markdown) goes to ``--out``/report.txt and, with the figure
(``suite.png``), to the run's results page ``--out``/index.md; ``--page DIR`` copies the page
there (e.g. docs/measured/learner-suite).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import time
from importlib import metadata
from pathlib import Path

import numpy as np
import plots
from common import ResultsPage, TimedEnv, arg, markdown_row, markdown_table, page_field, parse_args, seeds_arg
from external import EXTERNAL, NO_MODEL, run_external
from minimiser_bound import crb_covariance, hessian, median_norm, quadratic_radius
from runqueue import Job, QueueArgs, run_jobs

import agents

ROOT = Path(__file__).resolve().parent.parent
LEVEL = 0.9
"""Nominal probability of the credible regions whose coverage is reported."""
NOISE_TRIALS = 40
"""Trials at the truth (other noise seeds) that measure the cost's noise for the reference bound."""
BOUND_WITHIN = 2.0
"""Target on the noisy configurations: `best`'s median error at most this factor above the bound."""


@dataclasses.dataclass(frozen=True)
class SuiteConfig:
    """One configuration: a registered id with keyword arguments, its budgets (trials)."""

    env_id: str
    kwargs: dict
    budgets: tuple
    long_budgets: tuple = ()  # QuadGP only: does its estimate keep improving?
    max_seeds: int | None = None  # the first this many of --seeds only (compute)

    def key(self) -> dict:
        """What a run's result depends on (``max_seeds`` only picks runs)."""
        return {"env_id": self.env_id, "kwargs": self.kwargs, "budgets": self.budgets,
                "long_budgets": self.long_budgets}

    def seeds(self, seeds: list) -> list:
        return list(seeds)[: self.max_seeds]

    @property
    def noisy(self) -> bool:
        return bool(self.kwargs.get("noise_std"))


D2 = (10, 15, 20)


def diagonal(*weights: float) -> tuple:
    """A diagonal cost weight as nested tuples (a run's key is plain data): z = [e1, e1', e2, e2']."""
    return tuple(tuple(w if i == j else 0.0 for j in range(len(weights))) for i, w in enumerate(weights))

CONFIGS = {
    "default": SuiteConfig("TwoLinkISS-v0", {}, D2),
    "truth-edge": SuiteConfig("TwoLinkISS-v0", {"true_theta": (0.95, 0.1)}, D2),
    "truth-corner": SuiteConfig("TwoLinkISS-v0", {"true_theta": (-0.9, 0.9)}, D2),
    "truth-corner-2": SuiteConfig("TwoLinkISS-v0", {"true_theta": (0.85, -0.9)}, D2),
    "truth-interior": SuiteConfig("TwoLinkISS-v0", {"true_theta": (-0.4, -0.55)}, D2),
    "stiff-gains": SuiteConfig("TwoLinkISS-v0", {"gains": ((25.0, 10.0), (25.0, 10.0))}, D2),
    "soft-gains-weights": SuiteConfig("TwoLinkISS-v0", {"gains": ((4.0, 3.0), (4.0, 3.0)),
                                                        "cost_weight": diagonal(10.0, 1.0, 10.0, 1.0)}, D2),
    "weights-velocity": SuiteConfig("TwoLinkISS-v0", {"cost_weight": diagonal(400.0, 10.0, 100.0, 10.0)}, D2),
    "noise-0.01": SuiteConfig("TwoLinkISS-v0", {"noise_std": 0.01}, D2, (50, 100)),
    "noise-0.05": SuiteConfig("TwoLinkISS-v0", {"noise_std": 0.05}, D2, (50, 100)),
    "noise-0.01-corner": SuiteConfig("TwoLinkISS-v0", {"noise_std": 0.01, "true_theta": (-0.9, 0.9)}, D2, (50, 100)),
    "truth-edge-2": SuiteConfig("TwoLinkISS-v0", {"true_theta": (-0.15, -0.95)}, D2),
    "actuator": SuiteConfig("SoftLandingISS-v0", {}, D2),
    "actuator-noise-0.01": SuiteConfig("SoftLandingISS-v0", {"noise_std": 0.01}, D2, (50, 100)),
    "three-link-d3": SuiteConfig("ThreeLinkISS-v0", {}, (15, 30, 60)),
    "three-link-d3-noise-0.01": SuiteConfig("ThreeLinkISS-v0", {"noise_std": 0.01}, (15, 30, 60)),
    "three-link-d3-noise-0.05": SuiteConfig("ThreeLinkISS-v0", {"noise_std": 0.05}, (15, 30, 60)),
    "full-E-d4": SuiteConfig("TwoLinkISSFull-v0", {}, (20, 40, 80)),
    "full-E-d4-noise-0.01": SuiteConfig("TwoLinkISSFull-v0", {"noise_std": 0.01}, (20, 40, 80)),
    "full-E-d4-noise-0.05": SuiteConfig("TwoLinkISSFull-v0", {"noise_std": 0.05}, (20, 40, 80)),
    # 20d = 180 trials and seeds beyond 5 left out: one 90-trial run of BoTorch takes 197 s on
    # this machine, of gp_minimize 113 s.
    "three-link-d9": SuiteConfig("ThreeLinkISSFull-v0", {}, (45, 90), max_seeds=5),
    "panda-d7": SuiteConfig("PandaISS-v0", {}, (35, 70, 140)),
    "ur5-d6": SuiteConfig("UR5ISS-v0", {}, (30, 60, 120)),
    # The libraries' Gaussian processes in 49 dimensions past 245 trials would take hours per run.
    "panda-d49": SuiteConfig("PandaISSFull-v0", {}, (245,), (490, 980), max_seeds=3),
}


@dataclasses.dataclass
class Args(QueueArgs):
    out: str = arg("results/learner_suite", "output folder (results/ is git-ignored)")
    seeds: list = seeds_arg(range(10))
    learners: list = arg(["best", *EXTERNAL], f"'best' and any of {', '.join(EXTERNAL)}",
                         choices=["best", *EXTERNAL], distinct=True)
    configs: list = arg(list(CONFIGS), "configurations to run, by name", choices=CONFIGS,
                        distinct=True)
    resume: bool = arg(True, "reuse finished runs in --out/runs whose settings and code are unchanged")
    page: str = page_field()


def make_env(config: SuiteConfig):
    import gymnasium as gym

    import iac_gym  # noqa: F401  (registers the environments)

    return gym.make(config.env_id, **config.kwargs)


@functools.lru_cache(maxsize=None)
def true_theta(name: str) -> np.ndarray:
    """The truth of configuration ``name`` (for the reports and the job order; not for the learners)."""
    return make_env(CONFIGS[name]).unwrapped.true_theta


@functools.lru_cache(maxsize=None)
def env_fingerprint(name: str) -> list[float]:
    """The exact J at theta = 0 and at the box's upper corner of configuration ``name``: changes
    whenever the environment does."""
    env = make_env(CONFIGS[name]).unwrapped
    env.reset(seed=0)
    return [float(env.simulate(x)["J"]) for x in (np.zeros(env.action_space.shape), env.action_space.high)]


@functools.lru_cache(maxsize=None)
def reference_bound(name: str) -> dict:
    """The Cramér–Rao reference bound (``minimiser_bound``) of noisy configuration ``name``: the
    cost's noise sigma (standard deviation of J at the truth over ``NOISE_TRIALS`` noise seeds), the
    Hessian of the noiseless J at the truth (central differences), the radius where J's quadratic
    model holds to sigma, and the bound's median error after n trials for n = 1 .. the longest
    budget. Reporting only: it reads the truth."""
    config = CONFIGS[name]
    noisy = make_env(config).unwrapped
    clean = make_env(dataclasses.replace(config, kwargs={k: v for k, v in config.kwargs.items()
                                                         if k != "noise_std"})).unwrapped
    clean.reset(seed=0)
    truth = noisy.true_theta
    costs = []
    for seed in range(NOISE_TRIALS):
        noisy.reset(seed=seed)
        costs.append(-noisy.step(truth.astype(noisy.action_space.dtype))[1])
    sigma = float(np.std(costs, ddof=1))

    def cost(x):
        return float(clean.simulate(np.asarray(x, dtype=np.float64))["J"])

    H = hessian(cost, truth)
    radius = quadratic_radius(cost, truth, H, sigma, noisy.action_space.low, noisy.action_space.high)
    n_max = max(config.budgets + config.long_budgets)
    return {"sigma": sigma, "eigenvalues": np.linalg.eigvalsh(H).tolist(), "radius": radius,
            "median": [median_norm(crb_covariance(H, sigma, radius, n)) for n in range(1, n_max + 1)]}


def code_version(learner: str) -> str:
    """What a learner's results depend on besides the environment: its source, or its library."""
    if learner in EXTERNAL:
        dist = {"gp_minimize": "scikit-optimize", "bayes_opt": "bayesian-optimization", "optuna": "optuna",
                "botorch": "botorch"}[learner]
        source = (ROOT / "benchmarks" / "external.py").read_bytes()
        return f"{dist} {metadata.version(dist)} " + hashlib.sha256(source).hexdigest()[:16]
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sorted((ROOT / "agents").glob("*.py"))))
    return "agents " + digest.hexdigest()[:16]


def run_once(config: SuiteConfig, learner: str, seed: int) -> dict:
    """One learning run: errors after every trial, model errors and overheads at the budgets."""
    env = TimedEnv(make_env(config))
    truth = env.unwrapped.true_theta  # reporting only: the learners never see it
    budgets = sorted({*config.budgets, *(config.long_budgets if learner == "best" else ())})
    n = budgets[-1]
    t0 = time.perf_counter()
    out = {"overhead": {}, "model_error": {}, "covered": {}, "covered_coords": {}}
    if learner in EXTERNAL:
        history, model = run_external(learner, env, n, seed, model_at=budgets)
        total = time.perf_counter() - t0
        out["overhead"][n] = total - env.step_time  # includes nothing of the model estimates below
        out["model_error"] = {k: None if x is None else float(np.linalg.norm(x - truth)) for k, x in model.items()}
    else:
        def at_budget(k: int, agent) -> None:
            if k in budgets:
                out["overhead"][k] = time.perf_counter() - t0 - env.step_time - regions_time[0]
                t1 = time.perf_counter()
                region = agent.credible_region(LEVEL)
                out["covered"][k] = bool(region.contains(truth))
                out["covered_coords"][k] = region.covers(truth).tolist()
                regions_time[0] += time.perf_counter() - t1

        regions_time = [0.0]
        agent = agents.make(learner, env.action_space, seed=seed)
        history = agents.run(agent, env, n, seed=seed, on_trial=at_budget)
        agent.close()
    out["error"] = np.linalg.norm(history.estimates - truth, axis=1).tolist()
    return out


def run_key(config_name: str, learner: str, seed: int) -> dict:
    """What a stored run must match to be reused: the settings, the code and the environment."""
    key = {"config": CONFIGS[config_name].key(), "learner": learner, "seed": seed, "code": code_version(learner),
           "env": env_fingerprint(config_name)}
    return json.loads(json.dumps(key))  # tuples as lists, as they are stored


def run_path(out: Path, config_name: str, learner: str, seed: int) -> Path:
    return out / "runs" / config_name / f"{learner}-seed{seed}.json"


def stored_run(path: Path, key: dict) -> dict | None:
    """The result stored at ``path`` if it was computed with ``key``, else None."""
    if not path.exists():
        return None
    stored = json.loads(path.read_text())
    return stored["result"] if stored.get("key") == key else None


def save_run(path: Path, key: dict, result: dict, run_id: str = "") -> None:
    """Store a run's result with its key and the id of the benchmark run that computed it,
    atomically (a killed benchmark never leaves half a file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{time.time_ns()}.tmp")
    tmp.write_text(json.dumps({"key": key, "result": result, "run_id": run_id}))
    tmp.replace(path)


def computed_run(config_name: str, learner: str, seed: int) -> dict:
    """``run_once`` on a worker, as it is stored (budgets as str keys)."""
    return json.loads(json.dumps(run_once(CONFIGS[config_name], learner, seed)))


def main(args: Args, argv: list[str] | None = None) -> None:
    unknown = [c for c in args.configs if c not in CONFIGS] + [l for l in args.learners if l not in ("best", *EXTERNAL)]
    if unknown:
        raise SystemExit(f"unknown configurations or learners {unknown}; configurations: {', '.join(CONFIGS)}")
    out = Path(args.out)
    page = ResultsPage("The learner suite", __file__, argv)
    with page.report(out / "report.txt"):
        results = run_all(args, out, page.run_id)
        outcomes = report(args, results)
        plot(args, results, out / "suite.png", page)
        print(f"\nFinished runs reused: {args.resume} ({page.run_id}).")
    page.verdict(verdict(outcomes))
    page.write(out, args.page)


TARGET_KINDS = {"median": "`best`'s median error <= the lowest external median",
                "worst": "its worst seed <= the lowest external worst seed",
                "default": "on the default configuration, its worst seed at 20 trials <= 5e-3",
                "converges": "under noise, its median error lower at 50 and 100 trials than at 20",
                "bound": f"under noise, its median error within {BOUND_WITHIN:g}x of the reference bound from 50 "
                         "trials on"}


def verdict(outcomes: list[tuple[str, str, int, bool]]) -> str:
    """How many targets of each kind ``best`` met, naming the median-error rows it missed.

    ``outcomes``: (kind, configuration, trials, met) per target row, kinds as in ``TARGET_KINDS``."""
    lines = []
    for kind, what in TARGET_KINDS.items():
        rows = [(name, k, met) for kind_, name, k, met in outcomes if kind_ == kind]
        if not rows:
            continue
        line = f"- {what}: met in {sum(met for *_, met in rows)} of {len(rows)}"
        missed = [f"{name} at {k}" for name, k, met in rows if not met]
        lines.append(line + (f" (not: {', '.join(missed)})" if missed and kind == "median" else ""))
    return "The targets (each row is in the tables below):\n\n" + "\n".join(lines)


def work(run: tuple) -> int:
    """A run's size, trials x parameters: the queue starts the longest first, so that the last
    runs do not leave one worker working alone."""
    config = CONFIGS[run[0]]
    return max(config.budgets + config.long_budgets) * true_theta(run[0]).size


def run_all(args: Args, out: Path, run_id: str = "") -> dict:
    """{(config, learner): [result per seed]}: the stored runs reused (``--resume``), the others
    computed through the run queue and stored as each finishes (with ``run_id``). Prints how many
    runs were computed and which earlier runs computed the reused ones."""
    runs = [(c, l, int(s)) for c in args.configs for l in args.learners for s in CONFIGS[c].seeds(args.seeds)]
    keys = {run: run_key(*run) for run in runs}
    results = {run: stored_run(run_path(out, *run), keys[run]) if args.resume else None for run in runs}
    todo = sorted((run for run in runs if results[run] is None), key=work, reverse=True)
    print(provenance(out, [run for run in runs if results[run] is not None], len(runs)))
    jobs = [Job(run, computed_run, run) for run in todo]  # (config, learner, seed): seeded per run
    results.update(run_jobs(jobs, args, on_done=lambda run, result: save_run(run_path(out, *run), keys[run], result,
                                                                               run_id)))
    by_pair: dict = {}
    for (c, l, _), result in results.items():
        by_pair.setdefault((c, l), []).append(result)
    return by_pair


def provenance(out: Path, reused: list[tuple], total: int) -> str:
    """'N of M runs computed in this run', and the ids of the earlier runs that computed the rest."""
    if not reused:
        return f"All {total} runs computed in this run.\n"
    by = {}
    for run in reused:
        run_id = json.loads(run_path(out, *run).read_text()).get("run_id") or "an earlier run (id not stored)"
        by[run_id] = by.get(run_id, 0) + 1
    earlier = ", ".join(f"{n} by `{run_id}`" if run_id.startswith("learner_suite") else f"{n} by {run_id}"
                        for run_id, n in sorted(by.items()))
    return (f"{total - len(reused)} of {total} runs computed in this run; {len(reused)} reused from `{out}/runs` "
            f"(same configuration, budget, learner code or library version and environment), computed: {earlier}.\n")


def errors_at(runs: list[dict], k: int, model: bool = False) -> np.ndarray | None:
    """Estimate errors after k trials over the seeds; ``model``: the posterior-mean estimates."""
    if model:
        values = [r["model_error"][str(k)] for r in runs]
        return None if any(v is None for v in values) else np.asarray(values)
    return np.asarray([r["error"][k - 1] for r in runs])


def rows(args: Args, config: SuiteConfig, results: dict, name: str) -> list[tuple[str, str, dict]]:
    """(learner, estimate kind, {budget: errors over seeds or None}) for one configuration."""
    out = []
    for learner in args.learners:
        runs = results.get((name, learner))
        if runs is None:
            continue
        if learner == "best":
            budgets = sorted({*config.budgets, *config.long_budgets})
            out.append(("best", "posterior mean", {k: errors_at(runs, k) for k in budgets}))
            continue
        out.append((learner, "best observed", {k: errors_at(runs, k) for k in config.budgets}))
        if learner not in NO_MODEL:
            out.append((learner, "posterior mean", {k: errors_at(runs, k, model=True) for k in config.budgets}))
    return out


def cell(errors: np.ndarray | None) -> str:
    return "(no model yet)" if errors is None else f"{np.median(errors):.1e} / {errors.max():.1e}"


def report(args: Args, results: dict) -> list[tuple[str, str, int, bool]]:
    """Print the page's text; return the targets' outcomes (see ``verdict``)."""
    print(f"Seeds {[int(s) for s in args.seeds]} (fewer where a configuration says); error = "
          f"|theta_hat - theta| (Euclidean), median / worst over the seeds.\n")
    for name in args.configs:
        config = CONFIGS[name]
        truth = true_theta(name)
        budgets = sorted({*config.budgets, *config.long_budgets})
        print(f"## {name}: {config.env_id} {config.kwargs or '(defaults)'}, d = {truth.size}, "
              f"truth {np.round(truth, 3).tolist()}, {len(config.seeds(args.seeds))} seeds")
        print(markdown_table(["learner", "estimate", *(f"{k} trials" for k in budgets)]))
        for learner, kind, cells in rows(args, config, results, name):
            print(markdown_row([learner, kind, *(cell(cells[k]) if k in cells else "" for k in budgets)]))
        print()
    outcomes = targets(args, results) + bounds(args, results)
    overheads(args, results)
    print()
    coverage(args, results)
    return outcomes


def peer_best(args: Args, config: SuiteConfig, results: dict, name: str, k: int) -> tuple[float, str]:
    """The lowest median error at k trials among the external rows, and whose."""
    best = (np.inf, "none")
    for learner, kind, cells in rows(args, config, results, name):
        errors = cells.get(k)
        if learner != "best" and errors is not None and np.median(errors) < best[0]:
            best = (float(np.median(errors)), f"{learner} ({kind})")
    return best


def peer_best_worst(args: Args, config: SuiteConfig, results: dict, name: str, k: int) -> tuple[float, str]:
    """The lowest worst-seed error at k trials among the external rows, and whose."""
    best = (np.inf, "none")
    for learner, kind, cells in rows(args, config, results, name):
        errors = cells.get(k)
        if learner != "best" and errors is not None and errors.max() < best[0]:
            best = (float(errors.max()), f"{learner} ({kind})")
    return best


def targets(args: Args, results: dict) -> list[tuple[str, str, int, bool]]:
    """The targets as one table: best's median error against the lowest external median; returns
    (kind, configuration, trials, met) per row with external rows to compare with."""
    print("targets: `best`'s median error <= the lowest median among the external rows (at 20 trials for "
          "d = 2, at every budget for d > 2); its worst seed <= the lowest worst seed among them (\"worst\" rows: "
          "at 10 and 15 trials for d = 2, at 5d for d > 2); noisy: lower at 50 and 100 trials than at 20; "
          "default: worst seed at 20 trials <= 5e-3\n")
    print(markdown_table(["configuration", "trials", "`best` median / worst", "lowest external median (whose)",
                          "target"]))
    outcomes = []
    for name in args.configs:
        config = CONFIGS[name]
        runs = results.get((name, "best"))
        if runs is None:
            continue
        d = true_theta(name).size
        for k in (config.budgets if d > 2 else (20,)):
            errors = errors_at(runs, k)
            peer, who = peer_best(args, config, results, name, k)
            verdict = "no external rows" if who == "none" else ("met" if np.median(errors) <= peer else "NOT MET")
            print(markdown_row([name, k, cell(errors), f"{peer:.1e} ({who})", verdict]))
            outcomes += [("median", name, k, verdict == "met")] if who != "none" else []
        for k in ((10, 15) if d == 2 else (5 * d,)):
            worst = float(errors_at(runs, k).max())
            peer, who = peer_best_worst(args, config, results, name, k)
            verdict = "no external rows" if who == "none" else ("met" if worst <= peer else "NOT MET")
            print(markdown_row([f"{name}, worst seed", k, f"{worst:.1e}", f"{peer:.1e} ({who}, its worst)", verdict]))
            outcomes += [("worst", name, k, verdict == "met")] if who != "none" else []
        if name == "default":
            worst = float(errors_at(runs, 20).max())
            print(markdown_row(["default, worst seed", 20, f"{worst:.1e}", "",
                                f"{'met' if worst <= 5e-3 else 'NOT MET'} (<= 5e-3)"]))
            outcomes.append(("default", name, 20, worst <= 5e-3))
        base = max(config.budgets)  # every learner's longest run
        for k in config.long_budgets:
            before, later = np.median(errors_at(runs, base)), np.median(errors_at(runs, k))
            print(markdown_row([f"{name}, converges", k, cell(errors_at(runs, k)), "",
                                f"{'met' if later < before else 'NOT MET'} ({later:.1e} vs {before:.1e} at {base})"]))
            outcomes.append(("converges", name, k, bool(later < before)))
    return outcomes


def bounds(args: Args, results: dict) -> list[tuple[str, str, int, bool]]:
    """On the noisy configurations: `best`'s median error against the reference bound; returns
    ("bound", configuration, trials, met) per row with a target."""
    noisy = [name for name in args.configs if CONFIGS[name].noisy and (name, "best") in results]
    if not noisy:
        return []
    print(f"\nthe reference bound on the noisy configurations (`minimiser_bound.py`): sigma = the standard "
          f"deviation of J at the truth over {NOISE_TRIALS} noise seeds, H = the Hessian of the noiseless J at the "
          f"truth, r = where J's quadratic model departs from J by sigma; target: `best`'s median error within "
          f"{BOUND_WITHIN:g}x of the bound at 50 and 100 trials\n")
    print(markdown_table(["configuration", "sigma", "eig(H)", "r", "trials", "bound (median)", "`best` median",
                          "ratio", "target"]))
    outcomes = []
    for name in noisy:
        b = reference_bound(name)
        runs = results[(name, "best")]
        for k in sorted({*CONFIGS[name].budgets, *CONFIGS[name].long_budgets}):
            median, bound = float(np.median(errors_at(runs, k))), b["median"][k - 1]
            verdict = "" if k < 50 else ("met" if median <= BOUND_WITHIN * bound else "NOT MET")
            print(markdown_row([name, f"{b['sigma']:.2e}", ", ".join(f"{v:.2f}" for v in b["eigenvalues"]),
                                f"{b['radius']:.3f}", k, f"{bound:.1e}", f"{median:.1e}", f"{median / bound:.1f}",
                                verdict]))
            outcomes += [("bound", name, k, verdict == "met")] if verdict else []
    return outcomes


def overheads(args: Args, results: dict) -> None:
    print("\nlearner overhead per run (wall time minus time in the environment, s), median over seeds:")
    for name in args.configs:
        config = CONFIGS[name]
        parts = []
        for learner in args.learners:
            runs = results.get((name, learner))
            if runs:
                k = max(config.budgets)  # every learner's run reaches it (`best` also has the long budgets)
                parts.append(f"{learner} {np.median([r['overhead'][str(k)] for r in runs]):.2f} ({k} trials)")
        print(f"- {name}: " + ", ".join(parts))


def coverage(args: Args, results: dict) -> None:
    """How often QuadGP's credible regions hold the truth, on the noiseless and the noisy configurations."""
    for label, noisy in (("noiseless", False), ("noisy", True)):
        joint, coords = [], []
        for name in args.configs:
            if CONFIGS[name].noisy != noisy:
                continue
            for r in results.get((name, "best"), []):
                joint += [bool(v) for v in r["covered"].values()]
                coords += [bool(np.all(v)) for v in r["covered_coords"].values()]
        if joint:
            print(f"QuadGP's {LEVEL:.0%} credible regions, {label} configurations ({len(joint)} runs x budgets): "
                  f"the joint region holds the truth in {np.mean(joint):.0%}, all per-coordinate intervals "
                  f"in {np.mean(coords):.0%}")


def plot(args: Args, results: dict, path: Path, page: ResultsPage | None = None) -> Path:
    """Median error against trials per configuration, every learner's reported estimate; the
    configuration's budgets (the tables' columns) as dashed lines."""
    n = len(args.configs)
    cols = min(4, n)
    fig, axes = plots.new_figure(4.0 * cols, 3.0 * ((n + cols - 1) // cols), rows=(n + cols - 1) // cols, cols=cols)
    others = {learner: color for learner, color in zip([l for l in args.learners if l not in plots.HIGHLIGHT],
                                                       plots.MUTED * 2)}
    for ax, name in zip(axes.flat, args.configs):
        config = CONFIGS[name]
        for learner in args.learners:
            runs = results.get((name, learner))
            if runs:
                err = np.median(np.asarray([r["error"][: len(runs[0]["error"])] for r in runs]), axis=0)
                bold = learner in plots.HIGHLIGHT
                ax.semilogy(np.arange(1, err.size + 1), np.maximum(err, 1e-12), label=learner,
                            color=plots.HIGHLIGHT.get(learner, others.get(learner)), lw=2.2 if bold else 1.0,
                            zorder=3 if bold else 2)
        if config.noisy and (name, "best") in results:
            bound = reference_bound(name)["median"]
            ax.semilogy(np.arange(1, len(bound) + 1), bound, color="k", lw=1.0, ls=":", label="bound (CRB)")
        for k in sorted({*config.budgets, *config.long_budgets}):
            ax.axvline(k, color="0.5", lw=0.8, ls="--")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("trial")
        ax.set_ylabel(plots.unit_label("median |theta_hat - theta|", plots.parameter_unit(make_env(config))),
                      fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    return plots.save(fig, path, page, "median estimate error against trials, per configuration; dashed: the "
                                       "tables' trial counts; dotted (noisy configurations): the Cramér–Rao "
                                       "reference bound")


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
