"""Which learner estimates the model uncertainties best, in how many closed-loop trials?

Runs every learner over several seeds with the same trial budget on the same configuration of
one registered environment (``--env``, default TwoLinkISS-v0), the (learner, seed) runs in
parallel through the run queue (``runqueue.py``: local processes, or a Dask or Ray cluster), and
reports per learner the median and inter-quartile range over seeds of:
trials to reach J <= 1% of J(0) (J(0): the cost at theta_hat = 0), trials to reach
|theta_hat - theta| <= 0.05 (Euclidean, over all d parameters), the final estimate error, the
best J, the cumulative regret sum_k J_k (the minimum of J is 0, at the truth), and the wall time.

Writes into ``--out``: ``runs/<learner>__seed<k>.csv`` as each run finishes (written by this
process, wherever the run ran; a rerun with the
same folder replays finished runs instead of computing them again, and says so, so an interrupted
benchmark loses nothing; ``--fresh`` deletes them first), ``trials.csv`` (one row per trial of
every run), ``table.md`` (also printed), ``learning_curves.png`` (median and inter-quartile band
over seeds, log-scale cost and estimate error, the table's thresholds dotted), ``config.json``
and the results page ``index.md`` (table, figure, command, date, machine, wall time and a run
id stamped in the figure too; ``--page DIR`` copies it there).

    python benchmarks/compare_agents.py --quick                  # 3 seeds x 50 trials, every learner
    python benchmarks/compare_agents.py --quick --agents best mes gpucb random --fresh   # what `make demo` runs
    python benchmarks/compare_agents.py --out results/full       # 10 seeds x 100 trials
    python benchmarks/compare_agents.py --env TwoLinkISSFull-v0 --out results/full4   # another id
    python benchmarks/compare_agents.py --agents best mes --seeds 0 1 --budget 50 --noise-std 0.01
    python benchmarks/compare_agents.py --backend dask --scheduler tcp://HOST:8786   # on a Dask cluster
    python benchmarks/compare_agents.py --backend ray --scheduler auto              # on a Ray cluster
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import socket
import time
from pathlib import Path
from typing import ClassVar

import gymnasium as gym
import numpy as np
import plots
from common import (
    DEFAULT_ENV,
    EnvArgs,
    ResultsPage,
    arg,
    check_env_id,
    env_accepts,
    env_settings,
    first_trial,
    json_object,
    machine_line,
    page_field,
    parse_args,
    seeds_arg,
)
from external import EXTERNAL, run_external
from runqueue import Job, QueueArgs, run_jobs

import agents
import iac_gym  # noqa: F401
from agents.sb3 import default_hyperparameters

ALL_AGENTS = ["mes", "gpucb", "best", "random", "ppo", "a2c", "sac", "td3", "gp_minimize"]


def fields(d: int) -> list[str]:
    """The per-trial CSV columns for d parameters: action_1..action_d, estimate_1..estimate_d."""
    return (["agent", "seed", "trial", *(f"action_{k + 1}" for k in range(d)), "cost",
             *(f"estimate_{k + 1}" for k in range(d)), "estimate_error", "trial_seconds", "worker"])


SB3_WARMUP = ("sac", "td3")  # off-policy learners that start with random warm-up trials


@dataclasses.dataclass
class Args(EnvArgs, QueueArgs):
    QUICK: ClassVar[dict] = dict(seeds=[0, 1, 2], budget=50)

    out: str = arg("results/compare", "output folder (results/ is git-ignored)")
    agents: list = arg(ALL_AGENTS, f"learners: agents.make names or {', '.join(EXTERNAL)}",
                       choices=[*agents.names(), *EXTERNAL], distinct=True)
    seeds: list = seeds_arg(range(10))
    budget: int = arg(100, "trials per run", low=1)
    env_kwargs: str = arg("{}", "JSON object of the environment's keyword arguments (the environment checks them)",
                          parse=json_object, check=env_accepts(lambda text, args: env_config(args)))
    quick: bool = arg(False, "3 seeds x 50 trials; --seeds and --budget given explicitly win")
    fresh: bool = arg(False, "delete the finished runs in --out and compute every run again")
    page: str = page_field()


def env_config(args: Args) -> dict:
    kwargs = json.loads(args.env_kwargs)
    if not isinstance(kwargs, dict):
        raise ValueError(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r}")
    return {**kwargs, **env_settings(args)}


def warmup_trials(budget: int) -> int:
    """SAC and TD3's random warm-up in this benchmark: SB3Agent's default, at most budget // 5.

    Otherwise a 50-trial budget would be all warm-up, and their rows random search's.
    """
    return min(default_hyperparameters("SAC")["learning_starts"], budget // 5)


def agent_settings(name: str, budget: int) -> dict:
    """Keyword arguments of ``agents.make(name, ...)`` in this benchmark."""
    if name.lower() in SB3_WARMUP:
        return {"hyperparameters": {"learning_starts": warmup_trials(budget)}}
    return {}


def run_one(name: str, seed: int, budget: int, env_id: str, env_kwargs: dict, truth: list) -> list[list]:
    """One (learner, seed) run on a worker: its rows of the per-trial CSV (``fields``)."""
    try:
        import torch  # only with the learn extra (the SB3 learners)
    except ImportError:
        torch = None
    if torch is not None:
        torch.set_num_threads(1)
    env = gym.make(f"iac_gym:{env_id}", **env_kwargs)  # the prefix imports iac_gym in a fresh worker
    env.unwrapped.simulate(np.zeros(len(truth)))  # numba's one-off compilation, outside the timed run
    if name in EXTERNAL:
        history, _ = run_external(name, env, budget, seed)
    else:
        agent = agents.make(name, env.action_space, seed=seed, **agent_settings(name, budget))
        history = agents.run(agent, env, budget, seed=seed)
        agent.close()
    errors = np.linalg.norm(history.estimates - np.asarray(truth), axis=1)
    worker = f"{socket.gethostname()}:{os.getpid()}"
    return [[name, seed, k + 1, *history.actions[k], history.costs[k], *history.estimates[k], errors[k],
             history.times[k], worker] for k in range(budget)]


def grid_note(names: list[str], action_space, truth: list, budget: int) -> str:
    """A sentence for the page when GP-UCB runs on a candidate grid that holds the truth: its final
    error is then the rounding of the grid's coordinates (about 1e-16), not how close it gets
    between grid points (empty otherwise)."""
    name = next((n for n in names if n.lower() == "gpucb"), None)
    if name is None:
        return ""
    learner = agents.make(name, action_space, seed=0, **agent_settings(name, budget))
    learner.ask()  # sets up its candidates
    if learner.candidate_set_ != "grid":
        return ""
    distance = float(np.min(np.linalg.norm(learner.candidates_ - np.asarray(truth), axis=1)))
    if distance > 1e-9:
        return ""
    steps = [np.ptp(np.unique(axis)) / max(np.unique(axis).size - 1, 1) for axis in learner.candidates_.T]
    return (f"GP-UCB proposes points of a grid over the box (spacing {learner.grid_spacing:g} in normalised "
            f"coordinates, {len(learner.candidates_)} points), and the truth {np.round(truth, 12).tolist()} is one "
            f"of them ({distance:.2e} away, in floating point): its final error of about 1e-16 is that rounding, "
            f"once it settles on that point, not an accuracy it has between grid points (its estimate is a grid "
            f"point: for a truth off the grid, up to {0.5 * float(np.linalg.norm(steps)):.3g} away, half a cell's "
            f"diagonal).")


def run_path(out: Path, name: str, seed: int) -> Path:
    return out / "runs" / f"{name}__seed{seed}.csv"


def save_run(path: Path, rows: list[list], d: int) -> None:
    """Write one run's per-trial CSV (``d`` parameters) atomically: a killed benchmark never leaves
    half a file."""
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(fields(d))
        w.writerows(rows)
    os.replace(tmp, path)


def read_config(path: Path) -> dict:
    """The configuration recorded in an output folder, or exit naming the file if it is unreadable."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"{path} is unreadable ({exc}); delete it (and {path.parent / 'runs'} if its runs "
                         "are of another configuration) or use another --out folder") from None


def load_run(path: Path) -> dict:
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    col = lambda key: np.array([float(r[key]) for r in rows])  # noqa: E731
    return dict(cost=col("cost"), error=col("estimate_error"), seconds=col("trial_seconds"), rows=rows)


def summarise(runs: dict, J0: float) -> dict:
    metrics = {}
    for name, by_seed in runs.items():
        per_seed = [dict(to_1pct=first_trial(r["cost"] <= 0.01 * J0), to_005=first_trial(r["error"] <= 0.05),
                         final_error=r["error"][-1], best_J=r["cost"].min(), regret=r["cost"].sum(),
                         seconds=r["seconds"].sum()) for r in by_seed.values()]
        metrics[name] = {k: np.array([s[k] for s in per_seed]) for k in per_seed[0]}
    return metrics


def fmt(values: np.ndarray, style: str) -> str:
    """median [q25, q75] over seeds; for trial counts also how many seeds got there."""
    finite = np.isfinite(values)
    if style == "trials":
        if not finite.any():
            return f"never (0/{values.size})"
        q = np.percentile(values, [50, 25, 75], method="inverted_cdf")  # observed values; never = worst
        txt = lambda v: "never" if not np.isfinite(v) else f"{v:.0f}"  # noqa: E731
        return f"{txt(q[0])} [{txt(q[1])}, {txt(q[2])}] ({finite.sum()}/{values.size})"
    q = np.percentile(values, [50, 25, 75])
    return f"{q[0]:{style}} [{q[1]:{style}}, {q[2]:{style}}]"


def table(metrics: dict, args: Args, n_seeds: int, budget: int, J0: float) -> str:
    warmup = [a for a in metrics if a.lower() in SB3_WARMUP]
    note = (f"; {', '.join(warmup)}: {warmup_trials(budget)} random warm-up trials (at most budget // 5)"
            if warmup else "")
    lines = [f"{args.env} {env_config(args) or '(defaults)'}; {n_seeds} seeds x {budget} trials; "
             f"J(0) = {J0:.4g}; median [25%, 75%] over seeds{note}; machine: {machine_line()}", "",
             "| learner | trials to J <= 1% J(0) | trials to error <= 0.05 | final error | best J | "
             "cumulative regret | wall time [s] |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, m in metrics.items():
        lines.append(f"| {name} | {fmt(m['to_1pct'], 'trials')} | {fmt(m['to_005'], 'trials')} | "
                     f"{fmt(m['final_error'], '.2e')} | {fmt(m['best_J'], '.2e')} | {fmt(m['regret'], '.3g')} | "
                     f"{fmt(m['seconds'], '.2f')} |")
    return "\n".join(lines) + "\n"


def headline(metrics: dict) -> list[tuple[str, float, int, int, float]]:
    """Per learner: the median trials to J <= 1% J(0) (inf: never; as ``fmt`` counts them), how many
    seeds got there, of how many, and the median final error."""
    rows = []
    for name, m in metrics.items():
        trials = m["to_1pct"]
        median = float(np.percentile(trials, 50, method="inverted_cdf")) if np.isfinite(trials).any() else np.inf
        rows.append((name, median, int(np.isfinite(trials).sum()), trials.size, float(np.median(m["final_error"]))))
    return rows


def verdict(rows: list[tuple[str, float, int, int, float]], budget: int) -> str:
    """Which learners reach J <= 1% of J(0), in how many trials (median seed), and the lowest final errors."""
    n_seeds = rows[0][3]
    reached = sorted((r for r in rows if np.isfinite(r[1])), key=lambda r: r[1])
    never = [f"`{r[0]}`" for r in rows if not np.isfinite(r[1])]
    text = (f"Fewest trials to J <= 1% of J(0) (median over {n_seeds} seeds, {budget} trials each): "
            + (", ".join(f"`{r[0]}` {r[1]:.0f} ({r[2]}/{r[3]} seeds)" for r in reached) or "none") + "; ")
    text += (f"the median seed of {', '.join(never)} never gets there. " if never else "every learner gets there. ")
    low = sorted(rows, key=lambda r: r[4])[:2]
    return text + "Lowest final error: " + ", then ".join(f"`{r[0]}` {r[4]:.2e}" for r in low) + "."


def twins(curves: dict[str, np.ndarray]) -> dict[str, str]:
    """For each curve equal to an earlier one, the earlier one's name (they would hide each other)."""
    same = {}
    names = list(curves)
    for i, name in enumerate(names):
        for other in names[:i]:
            if other not in same and np.array_equal(curves[name], curves[other]):
                same[name] = other
                break
    return same


def learning_curves(runs: dict, path: Path, title: str, J0: float | None = None, unit: str = "",
                    page: ResultsPage | None = None) -> Path:
    """Write ``learning_curves_figure(runs, title, J0, unit)`` to ``path`` (and onto ``page``)."""
    return plots.save(learning_curves_figure(runs, title, J0, unit), path, page,
                      "best J so far and estimate error against trials, median and inter-quartile band over seeds")


def learning_curves_figure(runs: dict, title: str, J0: float | None = None, unit: str = ""):
    """Median and inter-quartile band over seeds of the best J so far and of the estimate error.

    The recommended learner (``best``) and the paper's two (``mes``, ``gpucb``) are drawn bold in
    fixed colours, the others thin; the table's thresholds (1% of ``J0``, an error of 0.05) are
    dotted lines. The legend sits beside the axes; markers are offset per learner, and a learner
    whose curves are identical to another's says so in the legend.
    """
    from matplotlib.ticker import MaxNLocator

    fig, axes = plots.new_figure(12.5, 4.2, rows=1, cols=2)
    medians = {key: {} for key in ("cost", "error")}
    others = iter(plots.MUTED * 2)
    for i, (name, by_seed) in enumerate(runs.items()):
        key_name = name.lower()
        bold = key_name in plots.HIGHLIGHT
        color = plots.HIGHLIGHT[key_name] if bold else next(others)
        for ax, key in zip(axes[0], ("cost", "error")):
            values = np.maximum(np.stack([r[key] for r in by_seed.values()]), 1e-12)
            if key == "cost":
                values = np.minimum.accumulate(values, axis=1)
            k = np.arange(1, values.shape[1] + 1)
            q25, q50, q75 = np.percentile(values, [25, 50, 75], axis=0)
            medians[key][name] = q50
            every = max(1, len(k) // 8)
            line, = ax.semilogy(k, q50, lw=2.4 if bold else 1.0, color=color, zorder=3 if bold else 2,
                                marker="os^vD<>px"[i % 9], ms=4 if bold else 3,
                                markevery=(i * every // max(1, len(runs)), every), label=name)
            ax.fill_between(k, q25, q75, color=color, alpha=0.2 if bold else 0.08, lw=0)
    same = {key: twins(m) for key, m in medians.items()}
    labels = []
    for name in runs:
        both = same["cost"].get(name) is not None and same["cost"].get(name) == same["error"].get(name)
        if both:
            labels.append(f"{name} (= {same['cost'][name]}: same curves)")
        elif name in same["cost"] or name in same["error"]:
            key = "cost" if name in same["cost"] else "error"
            labels.append(f"{name} ({key} curve = {same[key][name]})")
        else:
            labels.append(name)
    lines = list(axes[0, 1].get_lines())
    if J0 is not None:
        lines.append(axes[0, 0].axhline(0.01 * J0, color="k", ls=":", lw=1.2))
        labels.append("threshold: 1% of J(0), error 0.05")
        axes[0, 1].axhline(0.05, color="k", ls=":", lw=1.2)
    axes[0, 0].set_ylabel("best J so far [rad^2 s, weighted]")
    axes[0, 1].set_ylabel(plots.unit_label("estimate error |theta_hat - theta|", unit))
    for ax in axes[0]:
        ax.set_xlabel("trial")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 1].legend(lines, labels, fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                      borderaxespad=0.0)
    fig.suptitle(title, fontsize=10)
    return fig


def main(args: Args, argv: list[str] | None = None) -> None:
    check_env_id(args.env)
    page = ResultsPage(f"Learners compared on {args.env}", __file__, argv)
    seeds, budget = [int(s) for s in args.seeds], int(args.budget)
    unknown = [a for a in args.agents if a not in EXTERNAL and a.lower() not in agents.names()]
    if unknown:
        raise SystemExit(f"unknown learners {unknown}; known: {agents.names() + list(EXTERNAL)}")
    out = Path(args.out)
    if args.fresh:
        for old in (out / "runs").glob("*.csv"):
            old.unlink()
    (out / "runs").mkdir(parents=True, exist_ok=True)
    env_kwargs = env_config(args)
    config = dict(budget=budget, env_kwargs=env_kwargs, sac_td3_warmup=warmup_trials(budget))
    if args.env != DEFAULT_ENV:
        config["env"] = args.env  # (folders of the default id written before --env existed stay valid)
    config_path = out / "config.json"
    if config_path.exists() and read_config(config_path) != config:
        raise SystemExit(f"{out} holds runs of another configuration ({config_path.read_text()}); "
                         "use another --out folder")
    tmp = config_path.with_name(f"config.json.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(config, indent=2))
    os.replace(tmp, config_path)  # atomic: a killed run never leaves a truncated config
    base = gym.make(args.env, **env_kwargs).unwrapped
    truth = base.true_theta.tolist()  # reporting only: the learners never see it
    at_zero = base.simulate(np.zeros(len(truth)))
    J0 = at_zero.get("J_noiseless", at_zero["J"])  # the exact cost, with or without noise
    pairs = [(a, s) for a in args.agents for s in seeds]
    todo = [(a, s) for a, s in pairs if not run_path(out, a, s).exists()]
    print(f"{len(pairs) - len(todo)} of {len(pairs)} runs already in {out}/runs; running {len(todo)}")
    if len(todo) < len(pairs):
        print(f"REPLAYED: {len(pairs) - len(todo)} saved runs are read back, not computed again (pass --fresh, "
              f"or delete {out}/runs, to compute them with the code as it is now)")
    t0 = time.perf_counter()
    jobs = [Job((a, s), run_one, (a, s, budget, args.env, env_kwargs, truth)) for a, s in todo]  # seeded per run
    run_jobs(jobs, args, on_done=lambda key, rows: save_run(run_path(out, *key), rows, len(truth)))
    runs = {a: {s: load_run(run_path(out, a, s)) for s in seeds} for a in args.agents}
    with open(out / "trials.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fields(len(truth)))
        w.writeheader()
        for by_seed in runs.values():
            for r in by_seed.values():
                w.writerows(r["rows"])
    metrics = summarise(runs, J0)
    text = table(metrics, args, len(seeds), budget, J0)
    (out / "table.md").write_text(text)
    computed = (f"{len(todo)} of {len(pairs)} runs computed in this run, {len(pairs) - len(todo)} replayed from "
                f"`{out}/runs`" if len(todo) < len(pairs) else f"all {len(pairs)} runs computed in this run")
    page.add(f"Every learner over {len(seeds)} seeds, {budget} trials each ({computed}). Median [25%, 75%] over "
             "seeds; \"trials to ...\" counts the first trial that got there, with how many seeds ever did; J(0) is "
             "the cost at theta_hat = 0; the regret is the sum of the trials' J (the minimum of J is 0, at the "
             "truth); the wall time is the run's, environment included.")
    page.add(text)
    note = grid_note(args.agents, base.action_space, truth, budget)
    if note:
        page.add(note)
    page.verdict(verdict(headline(metrics), budget))
    learning_curves(runs, out / "learning_curves.png", f"{args.env}: {len(seeds)} seeds x {budget} trials, "
                    "median and inter-quartile band", J0, plots.parameter_unit(base), page)
    page.write(out, args.page)
    print(text)
    print(f"{len(todo)} runs in {time.perf_counter() - t0:.0f} s; results in {out}/ (page: {out}/index.md, "
          f"run {page.run_id})")


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
