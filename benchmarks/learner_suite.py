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
20d; d = 49: 5d against Optuna's GPSampler and BoTorch, 10d against the GPSampler; on the robots
this repository's ``gpucb`` and ``mes`` beside them, with their defaults). Each
library's estimate is given twice: its best observed point, and the minimiser of its own model's
posterior mean fitted on the same trials. QuadGP's estimate is always its posterior-mean
minimiser; on the noisy d = 2 configurations it also runs to 50 and 100 trials (does it
converge?). Then the targets, each met or not with the figures,
the learners' overhead (wall time minus time in the environment) and the coverage of QuadGP's
90 % credible regions (``QuadGP.credible_region``) of the truth.

    python benchmarks/learner_suite.py                       # every configuration: about 2 hours on 2 idle cores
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
from agents.quadgp import ABLATIONS, Rules

ROOT = Path(__file__).resolve().parent.parent
LEVEL = 0.9
"""Nominal probability of the credible regions whose coverage is reported."""
NOISE_TRIALS = 40
"""Trials at the truth (other noise seeds) that measure the cost's noise for the reference bound."""
BOUND_WITHIN = 2.0
"""Target on the noisy configurations: `best`'s median error at most this factor above the bound."""
ABLATED = {f"best-no-{rule.replace('_', '-')}": rule for rule in ABLATIONS}
"""``best`` with one of its rules switched off (``agents.quadgp.Rules.without``): the ablations."""
OURS = ("best", *ABLATED)
"""QuadGP and its ablations: run to the long budgets too, with credible regions."""
COMPARED = ("gpucb", "mes")
"""This repository's other learners (``agents.make`` defaults), on the configurations that ask for
them (``SuiteConfig.compared``): reported beside the others, no targets."""


@dataclasses.dataclass(frozen=True)
class SuiteConfig:
    """One configuration: a registered id with keyword arguments, its budgets (trials)."""

    env_id: str
    kwargs: dict
    budgets: tuple
    long_budgets: tuple = ()  # QuadGP only: does its estimate keep improving?
    max_seeds: int | None = None  # the first this many of --seeds only (compute)
    ablations: bool = True  # the ablation learners run here too (compute)
    compared: bool = False  # COMPARED run here too
    learners: tuple | None = None  # only these of --learners run here (compute); None: all

    def runs(self, learner: str) -> bool:
        """Whether ``learner`` (one of --learners) runs on this configuration."""
        if self.learners is not None and learner not in self.learners:
            return False
        return (learner not in ABLATED or self.ablations) and (learner not in COMPARED or self.compared)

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
LONG = (50, 100)


def diagonal(*weights: float) -> tuple:
    """A diagonal cost weight as nested tuples (a run's key is plain data): z = [e1, e1', e2, e2']."""
    return tuple(tuple(w if i == j else 0.0 for j in range(len(weights))) for i, w in enumerate(weights))


SOFT = {"gains": ((4.0, 3.0), (4.0, 3.0)), "cost_weight": diagonal(10.0, 1.0, 10.0, 1.0)}
STIFF = {"gains": ((25.0, 10.0), (25.0, 10.0))}
VELOCITY = {"cost_weight": diagonal(400.0, 10.0, 100.0, 10.0)}
CONFIGS = {
    "default": SuiteConfig("TwoLinkISS-v0", {}, D2),
    "truth-edge": SuiteConfig("TwoLinkISS-v0", {"true_theta": (0.95, 0.1)}, D2),
    "truth-corner": SuiteConfig("TwoLinkISS-v0", {"true_theta": (-0.9, 0.9)}, D2),
    "truth-corner-2": SuiteConfig("TwoLinkISS-v0", {"true_theta": (0.85, -0.9)}, D2),
    "truth-interior": SuiteConfig("TwoLinkISS-v0", {"true_theta": (-0.4, -0.55)}, D2),
    "truth-edge-2": SuiteConfig("TwoLinkISS-v0", {"true_theta": (-0.15, -0.95)}, D2),
    "stiff-gains": SuiteConfig("TwoLinkISS-v0", STIFF, D2),
    "soft-gains-weights": SuiteConfig("TwoLinkISS-v0", SOFT, D2),
    "weights-velocity": SuiteConfig("TwoLinkISS-v0", VELOCITY, D2),
    # truths near edges and corners under other gains and weights: the cases no rule was tuned on
    "edge-soft": SuiteConfig("TwoLinkISS-v0", {"true_theta": (0.1, 0.97), **SOFT}, D2),
    "edge-stiff": SuiteConfig("TwoLinkISS-v0", {"true_theta": (-0.97, -0.2), **STIFF}, D2),
    "corner-velocity": SuiteConfig("TwoLinkISS-v0", {"true_theta": (0.92, 0.92), **VELOCITY}, D2),
    "corner-soft": SuiteConfig("TwoLinkISS-v0", {"true_theta": (-0.93, -0.93), **SOFT}, D2),
    "edge-velocity-stiff": SuiteConfig("TwoLinkISS-v0", {"true_theta": (0.6, -0.97), **STIFF, **VELOCITY}, D2),
    "noise-0.01": SuiteConfig("TwoLinkISS-v0", {"noise_std": 0.01}, D2, LONG),
    "noise-0.05": SuiteConfig("TwoLinkISS-v0", {"noise_std": 0.05}, D2, LONG),
    "noise-0.01-corner": SuiteConfig("TwoLinkISS-v0", {"noise_std": 0.01, "true_theta": (-0.9, 0.9)}, D2, LONG),
    "noise-0.01-edge-stiff": SuiteConfig("TwoLinkISS-v0", {"noise_std": 0.01, "true_theta": (0.95, 0.1), **STIFF},
                                         D2, LONG),
    "noise-0.05-corner-velocity": SuiteConfig("TwoLinkISS-v0", {"noise_std": 0.05, "true_theta": (0.85, -0.9),
                                                                **VELOCITY}, D2, LONG),
    "actuator": SuiteConfig("SoftLandingISS-v0", {}, D2),
    "actuator-edge": SuiteConfig("SoftLandingISS-v0", {"true_theta": (-0.9, 0.8)}, D2),
    "actuator-corner": SuiteConfig("SoftLandingISS-v0", {"true_theta": (0.95, 0.95)}, D2),
    "actuator-noise-0.01": SuiteConfig("SoftLandingISS-v0", {"noise_std": 0.01}, D2, LONG),
    "three-link-d3": SuiteConfig("ThreeLinkISS-v0", {}, (15, 30, 60)),
    "three-link-d3-edge": SuiteConfig("ThreeLinkISS-v0", {"true_theta": (-0.8, 0.9, 0.3)}, (15, 30, 60)),
    "three-link-d3-noise-0.01": SuiteConfig("ThreeLinkISS-v0", {"noise_std": 0.01}, (15, 30, 60)),
    "three-link-d3-noise-0.05": SuiteConfig("ThreeLinkISS-v0", {"noise_std": 0.05}, (15, 30, 60)),
    "full-E-d4": SuiteConfig("TwoLinkISSFull-v0", {}, (20, 40, 80)),
    "full-E-d4-edge": SuiteConfig("TwoLinkISSFull-v0", {"true_theta": (0.9, -0.7, -0.9, 0.5)}, (20, 40, 80)),
    "full-E-d4-noise-0.01": SuiteConfig("TwoLinkISSFull-v0", {"noise_std": 0.01}, (20, 40, 80)),
    "full-E-d4-noise-0.05": SuiteConfig("TwoLinkISSFull-v0", {"noise_std": 0.05}, (20, 40, 80)),
    # seeds beyond 5 and the ablations left out: the libraries' runs of 180 trials take minutes each
    "three-link-d9": SuiteConfig("ThreeLinkISSFull-v0", {}, (45, 90, 180), max_seeds=5, ablations=False),
    "panda-d7": SuiteConfig("PandaISS-v0", {}, (35, 70, 140), compared=True),
    "ur5-d6": SuiteConfig("UR5ISS-v0", {}, (30, 60, 120), compared=True),
    # The libraries' Gaussian processes in 49 dimensions: 5d = 245 trials against Optuna's GPSampler and
    # BoTorch, 10d = 490 against the GPSampler only (one 245-trial run of BoTorch takes about 9
    # minutes on this machine, so its 490 trials are left out).
    "panda-d49": SuiteConfig("PandaISSFull-v0", {}, (245,), (490,), max_seeds=3, ablations=False,
                             learners=("best", "optuna", "botorch")),
    "panda-d49-10d": SuiteConfig("PandaISSFull-v0", {}, (490,), max_seeds=3, ablations=False,
                                 learners=("best", "optuna")),
}


@dataclasses.dataclass
class Args(QueueArgs):
    out: str = arg("results/learner_suite", "output folder (results/ is git-ignored)")
    seeds: list = seeds_arg(range(10))
    learners: list = arg(["best", *COMPARED, *EXTERNAL], f"'best', its ablations ({', '.join(ABLATED)}), "
                         f"{', '.join(COMPARED)} (where a configuration asks for them) and any of "
                         f"{', '.join(EXTERNAL)}", choices=[*OURS, *COMPARED, *EXTERNAL], distinct=True)
    configs: list = arg(list(CONFIGS), "configurations to run, by name", choices=CONFIGS,
                        distinct=True)
    resume: bool = arg(True, "reuse finished runs in --out/runs whose settings and code are unchanged")
    compute: bool = arg(True, "compute the runs not stored (--no-compute: report the stored ones only, each "
                              "row with its count of seeds, and list the runs left out)")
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
    budgets = sorted({*config.budgets, *(config.long_budgets if learner in OURS else ())})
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
                if learner not in OURS:
                    return
                t1 = time.perf_counter()
                region = agent.credible_region(LEVEL)
                out["covered"][k] = bool(region.contains(truth))
                out["covered_coords"][k] = region.covers(truth).tolist()
                regions_time[0] += time.perf_counter() - t1

        regions_time = [0.0]
        agent = (agents.make(learner, env.action_space, seed=seed) if learner in ("best", *COMPARED)
                 else agents.QuadGP(env.action_space, seed=seed, rules=Rules().without(ABLATED[learner])))
        history = agents.run(agent, env, n, seed=seed, on_trial=at_budget)
        agent.close()
    out["error"] = np.linalg.norm(history.estimates - truth, axis=1).tolist()
    out["wall"] = time.perf_counter() - t0  # s, this run on its worker (reporting only)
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
    unknown = [c for c in args.configs if c not in CONFIGS] + [l for l in args.learners
                                                                  if l not in (*OURS, *COMPARED, *EXTERNAL)]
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
                "converges": "its median error lower at its longer budgets than at the longest budget the others ran",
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
    runs = [(c, l, int(s)) for c in args.configs for l in args.learners for s in CONFIGS[c].seeds(args.seeds)
            if CONFIGS[c].runs(l)]
    keys = {run: run_key(*run) for run in runs}
    results = {run: stored_run(run_path(out, *run), keys[run]) if args.resume else None for run in runs}
    todo = sorted((run for run in runs if results[run] is None), key=work, reverse=True)
    if not args.compute:
        runs, left_out, todo = [run for run in runs if results[run] is not None], todo, []
        results = {run: results[run] for run in runs}
    print(provenance(out, [run for run in runs if results[run] is not None], len(runs)))
    if not args.compute:
        print(not_computed(left_out))
    jobs = [Job(run, computed_run, run) for run in todo]  # (config, learner, seed): seeded per run
    results.update(run_jobs(jobs, args, on_done=lambda run, result: save_run(run_path(out, *run), keys[run], result,
                                                                               run_id)))
    by_pair: dict = {}
    for (c, l, _), result in results.items():
        by_pair.setdefault((c, l), []).append(result)
    return by_pair


def not_computed(todo: list[tuple]) -> str:
    """The runs left out (``--no-compute``): seeds per configuration and learner."""
    if not todo:
        return "Every run was stored: none left out.\n"
    missing: dict = {}
    for c, l, s in todo:
        missing.setdefault((c, l), []).append(s)
    listed = "; ".join(f"{c} {l} (seeds {', '.join(map(str, sorted(seeds)))})" for (c, l), seeds in missing.items())
    return (f"Not computed (left out of every table, `--no-compute`, for the machine's time): {len(todo)} runs: "
            f"{listed}.\n")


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
        if learner in OURS:
            budgets = sorted({*config.budgets, *config.long_budgets})
            out.append((learner, "posterior mean", {k: errors_at(runs, k) for k in budgets}))
            continue
        if learner in COMPARED:
            out.append((learner, "its estimate", {k: errors_at(runs, k) for k in config.budgets}))
            continue
        out.append((learner, "best observed", {k: errors_at(runs, k) for k in config.budgets}))
        if learner not in NO_MODEL:
            out.append((learner, "posterior mean", {k: errors_at(runs, k, model=True) for k in config.budgets}))
    return out


def cell(errors: np.ndarray | None) -> str:
    return "(no model yet)" if errors is None else f"{np.median(errors):.1e} / {errors.max():.1e}"


def report(args: Args, results: dict) -> list[tuple[str, str, int, bool]]:
    """Print the page's text; return the targets' outcomes (see ``verdict``)."""
    print(f"Seeds {[int(s) for s in args.seeds]} (fewer where a configuration says, or where runs were left out: "
          f"each row's seeds column); error = "
          f"|theta_hat - theta| (Euclidean), median / worst over the seeds.\n")
    for name in args.configs:
        config = CONFIGS[name]
        truth = true_theta(name)
        budgets = sorted({*config.budgets, *config.long_budgets})
        print(f"## {name}: {config.env_id} {config.kwargs or '(defaults)'}, d = {truth.size}, "
              f"truth {np.round(truth, 3).tolist()}, up to {len(config.seeds(args.seeds))} seeds")
        if not rows(args, config, results, name):
            print("Not computed.\n")
            continue
        print(markdown_table(["learner", "estimate", "seeds", *(f"{k} trials" for k in budgets)]))
        for learner, kind, cells in rows(args, config, results, name):
            if learner not in ABLATED:  # the ablations have their own table
                print(markdown_row([learner, kind, len(results[(name, learner)]),
                                    *(cell(cells[k]) if k in cells else "" for k in budgets)]))
        print()
    outcomes = targets(args, results) + bounds(args, results)
    ablations(args, results)
    overheads(args, results)
    print()
    coverage(args, results)
    return outcomes


def peer_best(args: Args, config: SuiteConfig, results: dict, name: str, k: int) -> tuple[float, str]:
    """The lowest median error at k trials among the external rows, and whose."""
    best = (np.inf, "none")
    for learner, kind, cells in rows(args, config, results, name):
        errors = cells.get(k)
        if learner in EXTERNAL and errors is not None and np.median(errors) < best[0]:
            best = (float(np.median(errors)), f"{learner} ({kind})")
    return best


def peer_best_worst(args: Args, config: SuiteConfig, results: dict, name: str, k: int) -> tuple[float, str]:
    """The lowest worst-seed error at k trials among the external rows, and whose."""
    best = (np.inf, "none")
    for learner, kind, cells in rows(args, config, results, name):
        errors = cells.get(k)
        if learner in EXTERNAL and errors is not None and errors.max() < best[0]:
            best = (float(errors.max()), f"{learner} ({kind})")
    return best


def target_budgets(config: SuiteConfig, d: int) -> tuple[tuple, tuple]:
    """The budgets of the median targets (every budget: d = 2 from 10 trials on, d > 2 from 5d on)
    and of the worst-seed targets (d = 2: 10, 15 and 20 trials; d > 2: 5d and 10d)."""
    if d == 2:
        return tuple(k for k in config.budgets if k >= 10), tuple(k for k in config.budgets if k in (10, 15, 20))
    return tuple(k for k in config.budgets if k >= 5 * d), tuple(k for k in config.budgets if k in (5 * d, 10 * d))


def outcomes_of(args: Args, results: dict, learner: str = "best") -> list[tuple]:
    """(kind, configuration, trials, met, learner's value, lowest external value, whose) for every
    median and worst-seed target of ``learner`` with external rows to compare with."""
    out = []
    for name in args.configs:
        config, runs = CONFIGS[name], results.get((name, learner))
        if runs is None:
            continue
        medians, worsts = target_budgets(config, true_theta(name).size)
        for k in sorted({*medians, *worsts}):
            errors = errors_at(runs, k)
            if k in medians:
                peer, who = peer_best(args, config, results, name, k)
                if who != "none":
                    out.append(("median", name, k, bool(np.median(errors) <= peer), float(np.median(errors)), peer,
                                who))
            if k in worsts:
                peer, who = peer_best_worst(args, config, results, name, k)
                if who != "none":
                    out.append(("worst", name, k, bool(errors.max() <= peer), float(errors.max()), peer, who))
    return out


def targets(args: Args, results: dict) -> list[tuple[str, str, int, bool]]:
    """The targets as one table, a row per configuration and budget: best's median error against
    the lowest external median, its worst seed against the lowest external worst seed; returns
    (kind, configuration, trials, met) per target."""
    print("targets, a row per configuration and budget: `best`'s median error <= the lowest median among the "
          "external rows (at every budget: d = 2 from 10 trials on, d > 2 from 5d on); its worst seed <= the lowest "
          "worst seed among them (d = 2: at 10, 15 and 20 trials; d > 2: at 5d and 10d); converges: lower at "
          "`best`'s longer budgets than at the longest the others ran; default: worst seed at 20 trials <= 5e-3; "
          "each configuration's seeds as in its own table above\n")
    print(markdown_table(["configuration", "trials", "`best` median / worst", "lowest external median (whose)",
                          "median", "lowest external worst (whose)", "worst seed"]))
    found = {(kind, name, k): (met, peer, who) for kind, name, k, met, _, peer, who in outcomes_of(args, results)}
    outcomes = []
    for name in args.configs:
        config, runs = CONFIGS[name], results.get((name, "best"))
        if runs is None:
            print(markdown_row([name, ", ".join(map(str, config.budgets)), "not computed", "", "", "", ""]))
            continue
        medians, worsts = target_budgets(config, true_theta(name).size)
        for k in sorted({*medians, *worsts}):
            cells = [name, k, cell(errors_at(runs, k))]
            for kind, budgets in (("median", medians), ("worst", worsts)):
                if (kind, name, k) in found:
                    met, peer, who = found[(kind, name, k)]
                    cells += [f"{peer:.1e} ({who})", "met" if met else "NOT MET"]
                    outcomes.append((kind, name, k, met))
                else:
                    cells += ["(no external runs)", "not computed"] if k in budgets else ["", ""]
            print(markdown_row(cells))
        if name == "default":
            worst = float(errors_at(runs, 20).max())
            print(markdown_row(["default, worst seed", 20, f"{worst:.1e}", "", "", "",
                                f"{'met' if worst <= 5e-3 else 'NOT MET'} (<= 5e-3)"]))
            outcomes.append(("default", name, 20, worst <= 5e-3))
        base = max(config.budgets)  # every learner's longest run
        for k in config.long_budgets:
            before, later = np.median(errors_at(runs, base)), np.median(errors_at(runs, k))
            print(markdown_row([f"{name}, converges", k, cell(errors_at(runs, k)), "",
                                f"{'met' if later < before else 'NOT MET'} ({later:.1e} vs {before:.1e} at {base})",
                                "", ""]))
            outcomes.append(("converges", name, k, bool(later < before)))
    return outcomes


RATIO_FLOOR = 1e-12
"""Errors below this count as it in the ablation ratios."""


def ablations(args: Args, results: dict) -> None:
    """Each rule of ``best`` switched off in turn: its targets met against ``best``'s on the same
    configurations, and the geometric mean (over the targets' configurations and budgets) of its
    median error and of its worst seed relative to ``best``'s."""
    ablated = [l for l in args.learners if l in ABLATED]
    if not ablated:
        return
    print("\nablations: `best` with one rule switched off (`agents.quadgp.Rules.without`), on the configurations "
          "it ran; targets as above (median, worst seed); ratios: geometric mean over those targets' "
          "configurations and budgets of the ablated learner's median error (worst seed) over `best`'s, > 1: the "
          "rule helps; under noise, the same ratios at `best`'s longer budgets (50 and 100 trials: does the "
          "error keep falling?)\n")
    print(markdown_table(["rule switched off", "configurations", "targets met: median", "worst seed",
                          "`best`: median", "worst seed", "median error ratio", "worst-seed ratio",
                          "largest worst-seed ratio (where)", "under noise, longer budgets: median / worst ratio"]))
    best = {(kind, name, k): (met, value) for kind, name, k, met, value, *_ in outcomes_of(args, results)}
    for learner in ablated:
        mine = [o for o in outcomes_of(args, results, learner) if (o[0], o[1], o[2]) in best]
        if not mine:
            continue
        names = sorted({o[1] for o in mine})
        counts, ratios = [], {}
        for kind in ("median", "worst"):
            rows = [o for o in mine if o[0] == kind]
            counts.append(f"{sum(o[3] for o in rows)} of {len(rows)}")
            counts.append(f"{sum(best[(kind, o[1], o[2])][0] for o in rows)} of {len(rows)}")
            ratios[kind] = [(error_ratio(o[4], best[(kind, o[1], o[2])][1]), o[1], o[2]) for o in rows]
        geo = {kind: geometric_mean([r for r, *_ in ratios[kind]]) for kind in ratios}
        top = max(ratios["worst"], default=(np.nan, "", 0))
        print(markdown_row([f"`{ABLATED[learner]}` ({learner})", len(names), counts[0], counts[2], counts[1], counts[3],
                            f"{geo['median']:.2f}", f"{geo['worst']:.2f}", f"{top[0]:.1f} ({top[1]} at {top[2]})",
                            long_budget_ratios(results, learner, names)]))


def long_budget_ratios(results: dict, learner: str, names: list[str]) -> str:
    """The geometric means, over the noisy configurations of ``names`` and their longer budgets, of
    ``learner``'s median error and worst seed over `best`'s (the same seeds): "median / worst", or ""
    where neither ran a longer budget."""
    pairs = [(results[(name, learner)], results[(name, "best")], k) for name in names
             for k in CONFIGS[name].long_budgets if (name, learner) in results and (name, "best") in results]
    if not pairs:
        return ""
    median, worst = (geometric_mean([error_ratio(f(errors_at(mine, k)), f(errors_at(ours, k)))
                                     for mine, ours, k in pairs]) for f in (np.median, np.max))
    return f"{median:.2f} / {worst:.2f} ({len(pairs)} rows)"


def error_ratio(mine: float, ours: float) -> float:
    """mine / ours, each error floored at ``RATIO_FLOOR`` (an exact solve's 0 keeps the ratio finite)."""
    return max(mine, RATIO_FLOOR) / max(ours, RATIO_FLOOR)


def geometric_mean(values: list[float]) -> float:
    return float(np.exp(np.mean(np.log(values))))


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
        for learner in (l for l in args.learners if l not in ABLATED):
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
        for learner in (l for l in args.learners if l not in ABLATED):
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
