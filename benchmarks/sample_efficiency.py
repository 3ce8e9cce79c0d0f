"""How many closed-loop trials does each learner need? The recommended learner against BO libraries.

Runs, on one registered environment (``--env``, default TwoLinkISS-v0) with its defaults, the
project's ``"best"`` learner (QuadGP), the paper's GP-UCB and MES, random search, and two
off-the-shelf Bayesian optimisers with their default settings (scikit-optimize's ``gp_minimize``
and ``bayes_opt``, each given the action box), for every seed, the (learner, seed) runs in
parallel through the run queue (``runqueue.py``: local processes, or a Dask or Ray cluster);
and prints, at 10, 15 and 20 trials, the median and the worst
estimate error ``|theta_hat - theta|`` (Euclidean) over the seeds, and the learner's own overhead (the
wall time of the whole run minus the time spent in the environment).

    python benchmarks/sample_efficiency.py                 # 10 seeds, about 3 minutes
    python benchmarks/sample_efficiency.py --seeds 0 1 2    # quicker
    python benchmarks/sample_efficiency.py --env TwoLinkISSFull-v0 --budgets 20 40 80
    python benchmarks/sample_efficiency.py --backend dask --scheduler tcp://HOST:8786   # on a Dask cluster
    python benchmarks/sample_efficiency.py --backend ray --scheduler auto              # on a Ray cluster

The printed report (Markdown) also goes to ``--out``/report.txt, and with the figure of the
median and worst error against trials (``errors.png``) to the run's results page,
``--out``/index.md (``--page DIR`` copies it there, e.g. docs/measured/sample-efficiency);
``--noise-std`` runs every learner on the noisy-cost environment.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import plots
from common import (
    EnvArgs,
    ResultsPage,
    TimedEnv,
    arg,
    env_id_of,
    make_env,
    make_vec,
    markdown_table,
    page_field,
    parse_args,
    seeds_arg,
)
from external import EXTERNAL, run_external
from runqueue import Job, QueueArgs, run_jobs

import agents
import iac_gym  # noqa: F401


@dataclasses.dataclass
class Args(EnvArgs, QueueArgs):
    out: str = arg("results/sample_efficiency", "output folder for report.txt (results/ is git-ignored)")
    seeds: list = seeds_arg(range(10))
    budgets: list = arg([10, 15, 20], "trial counts at which estimates are compared", low=1)
    learners: list = arg(["best", "gpucb", "mes", "random", "gp_minimize", "bayes_opt"],
                         f"learners: agents.make names or {', '.join(EXTERNAL)}",
                         choices=[*agents.names(), *EXTERNAL], distinct=True)
    gpucb_observations: int = arg(100, "observations before timing one GP-UCB iteration", low=0)
    page: str = page_field()


def run_agent(name: str, seed: int, n: int, args: Args) -> tuple[np.ndarray, float]:
    """Estimates after each trial (n, d) and the learner's overhead, s."""
    env = TimedEnv(make_env(args))
    t0 = time.perf_counter()
    if name in EXTERNAL:
        estimates = run_external(name, env, n, seed)[0].estimates
    else:
        agent = agents.make(name, env.action_space, seed=seed)
        estimates = agents.run(agent, env, n, seed=seed).estimates
        agent.close()
    return estimates, time.perf_counter() - t0 - env.step_time


def main(args: Args, argv: list[str] | None = None) -> None:
    out = Path(args.out)
    page = ResultsPage(f"Sample efficiency on {env_id_of(args)}", __file__, argv)
    with page.report(out / "report.txt"):
        medians = report(args, out, page)
    page.verdict(verdict(medians))
    page.write(out, args.page)


def verdict(medians: dict[str, dict[int, float]]) -> str:
    """For each budget, the learner with the lowest median error and the runner-up."""
    parts = []
    for b in next(iter(medians.values())):
        ranked = sorted(medians, key=lambda name: medians[name][b])
        parts.append(f"after {b} trials `{ranked[0]}` ({medians[ranked[0]][b]:.1e})"
                     + (f", then `{ranked[1]}` ({medians[ranked[1]][b]:.1e})" if len(ranked) > 1 else ""))
    return "Lowest median estimate error: " + "; ".join(parts) + "."


def report(args: Args, out: Path, page: ResultsPage | None = None) -> dict[str, dict[int, float]]:
    """Run the learners, print the page's text and draw its figure; return each learner's median error per budget."""
    budgets = sorted(int(b) for b in args.budgets)
    n = budgets[-1]
    env_id = env_id_of(args)
    base = make_env(args).unwrapped
    truth = base.true_theta  # reporting only: the learners never see it
    base.simulate(np.zeros(truth.size))  # compile once, outside the timings
    print(f"{env_id} with its defaults, noise_std = {args.noise_std}, true theta = {truth.tolist()}, "
          f"seeds {[int(s) for s in args.seeds]}.\n")
    seeds = [int(seed) for seed in args.seeds]
    jobs = [Job((name, seed), run_agent, (name, seed, n, args)) for name in args.learners for seed in seeds]
    done = run_jobs(jobs, args)  # {(learner, seed): (estimates, overhead)}, seeded per run
    errors = {name: np.stack([np.linalg.norm(done[name, seed][0] - truth, axis=1) for seed in seeds])
              for name in args.learners}  # (seeds, n)
    overhead = {name: [done[name, seed][1] for seed in seeds] for name in args.learners}
    rows = [[f"`{name}`", *(f"{np.median(errors[name][:, b - 1]):.1e} ({errors[name][:, b - 1].max():.1e})"
                            for b in budgets), f"{np.median(overhead[name]):.2f}"] for name in args.learners]
    print(markdown_table(["learner", *(f"{b} trials" for b in budgets), "overhead per run [s]"], rows))
    print(f"\nError: |theta_hat - theta| (Euclidean) of the learner's estimate after that many trials, median "
          f"(worst) over {len(args.seeds)} seeds; overhead: the run's wall time minus the time in the "
          f"environment, median over seeds, all {n} trials.\n")
    print("Batch GP-UCB (GP-BUCB, paper settings) on `gym.make_vec(num_envs=8)`, error after each batch of 8: "
          + ", ".join(f"{e:.3f}" for e in batch_gpucb_errors(6, 8, args, truth)) + ".\n")
    seconds, n_grid, kind = gpucb_iteration_seconds(args, truth)
    print(f"GP-UCB (paper settings, {n_grid} {kind} points) per iteration at {args.gpucb_observations} "
          f"observations: {seconds * 1e3:.1f} ms (median of 5).")
    figure(errors, budgets, f"{env_id}, noise_std = {args.noise_std}: {len(args.seeds)} seeds",
           plots.parameter_unit(base), out / "errors.png", page)
    return {name: {b: float(np.median(errors[name][:, b - 1])) for b in budgets} for name in args.learners}


def figure(errors: dict, budgets: list[int], title: str, unit: str, path: Path,
           page: ResultsPage | None = None) -> Path:
    """Median (bold) and worst (thin, dotted) estimate error over seeds against trials, per learner;
    the table's trial counts as vertical lines."""
    from matplotlib.ticker import MaxNLocator

    fig, axes = plots.new_figure(9.5, 4.2)
    ax = axes[0, 0]
    others = iter(plots.MUTED * 2)
    for name, e in errors.items():
        bold = name.lower() in plots.HIGHLIGHT
        color = plots.HIGHLIGHT[name.lower()] if bold else next(others)
        k = np.arange(1, e.shape[1] + 1)
        ax.semilogy(k, np.maximum(np.median(e, axis=0), 1e-12), color=color, lw=2.4 if bold else 1.0,
                    zorder=3 if bold else 2, label=f"{name}: median")
        ax.semilogy(k, np.maximum(e.max(axis=0), 1e-12), color=color, lw=0.9, ls=":", zorder=1)
    for b in budgets:
        ax.axvline(b, color="0.5", lw=0.8, ls="--")
    ax.plot([], [], color="0.3", lw=0.9, ls=":", label="worst seed (dotted)")
    ax.set_xlabel("trial")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel(plots.unit_label("estimate error |theta_hat - theta|", unit))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    ax.set_title(title, fontsize=10)
    return plots.save(fig, path, page, "estimate error against trials: median (bold) and worst seed (dotted); "
                                       "dashed: the table's trial counts")


def batch_gpucb_errors(n_batches: int, size: int, args: Args, truth: np.ndarray) -> list[float]:
    """|theta_hat - theta| (Euclidean) of batch GP-UCB after each batch of ``size`` trials run together."""
    vec = make_vec(args, size)
    vec.reset(seed=0)
    agent = agents.GPUCB(vec.single_action_space)
    errors = []
    for _ in range(n_batches):
        batch = agent.ask(size)
        agent.tell(batch, vec.step(batch)[1])
        errors.append(float(np.linalg.norm(agent.estimate - truth)))
    return errors


def gpucb_iteration_seconds(args: Args, truth: np.ndarray) -> tuple[float, int, str]:
    """Median time of one ask() of the paper's GP-UCB after ``gpucb_observations`` tells (on a
    synthetic quadratic around the truth), |D'|, and whether D' is the grid or random."""
    agent = agents.GPUCB(make_env(args).action_space, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(args.gpucb_observations):
        a = agent.ask()
        agent.tell(a, -float(np.sum((a - truth) ** 2)) + 0.01 * rng.normal())
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        a = agent.ask()
        times.append(time.perf_counter() - t0)
        agent.tell(a, -float(np.sum((a - truth) ** 2)))
    return float(np.median(times)), len(agent.candidates_), agent.candidate_set_


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
