"""Safe learning: how often do the safe learners exceed a limit on the tracking error, and what does it cost?

Runs four learners on TwoLinkISS-v0 (d = 2) and ThreeLinkISS-v0 (d = 3), each over several seeds,
with a limit on the safety signal ``info["max_abs_e"]`` (the trial's largest absolute tracking
error, rad):

- ``best``: the recommended learner without any limit (for reference: what safety costs);
- ``best-safe``: ``agents.make("best", ..., safety=limit)``, QuadGP's safe variant;
- ``gpucb-safe``: ``agents.make("gpucb", ..., safety=limit)``, GP-UCB restricted to the safe set;
- ``safeopt``: ``agents.make("safeopt", ..., safety=limit)``.

Every learner starts at theta_hat = 0 (the box centre, the known-safe point). The limits are
multiples (``--limit-factors``, default 1.5 and 3) of the signal of the trial at theta_hat = 0,
measured by this script on each environment at its start (TwoLinkISS-v0: 0.055 rad, so 0.082 and
0.164 rad; ThreeLinkISS-v0: 0.061 rad). Each configuration runs without noise and with the
environments' ``noise_std=0.01`` (on the cost's measurements; the signal is the true state's).
Budget: 20 d trials (``--trials-per-parameter``).

Reported per (environment, limit, noise, learner): the unsafe trials (signal above the limit;
count over all seeds and trials) and the worst excess over the limit; the estimate error
|theta_hat - theta| (Euclidean; median and worst over seeds) at half the budget (10 d) and at its
end (20 d); the learner's overhead per trial (ask, observe, tell and estimate: the run's wall time
less the environment's); and two targets for the safe learners: no more unsafe trials than
SafeOpt, and an error at 20 d within 2x of the unconstrained ``best``'s (medians), each met or
not. The true parameters are read only for the error, after each run: the learners never see them.

Writes into ``--out``: ``trials.csv`` (one row per trial of every run), ``table.md`` (also
printed), ``max_abs_e.png`` (the median over seeds of each trial's max |e| per learner, one panel
per environment, at the tightest limit without noise, the limit dashed) and the results page
``index.md`` (``--page DIR`` copies it there).

    python benchmarks/safe_learning.py --page docs/measured/safe-learning   # 10 seeds, everything
    python benchmarks/safe_learning.py --envs TwoLinkISS-v0 --seeds 0 --trials-per-parameter 3 --noise 0
    python benchmarks/safe_learning.py --backend dask --scheduler tcp://HOST:8786   # on a Dask cluster
    python benchmarks/safe_learning.py --backend ray --scheduler auto              # on a Ray cluster
"""

from __future__ import annotations

import csv
import dataclasses
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import plots
from common import ResultsPage, TimedEnv, arg, machine_line, markdown_table, page_field, parse_args, seeds_arg
from runqueue import Job, QueueArgs, run_jobs

import agents
import iac_gym

ENVS = ["TwoLinkISS-v0", "ThreeLinkISS-v0"]
LEARNERS = {"best": ("best", False), "best-safe": ("best", True), "gpucb-safe": ("gpucb", True),
            "safeopt": ("safeopt", True)}
"""Row name: (``agents.make`` name, whether it gets the limit)."""
REFERENCE, SAFE_REFERENCE = "best", "safeopt"
ERROR_FACTOR = 2.0
"""Target: a safe learner's median error at the end within this factor of the unconstrained ``best``'s."""


@dataclasses.dataclass
class Args(QueueArgs):
    out: str = arg("results/safe-learning", "output folder (results/ is git-ignored)")
    envs: list = arg(ENVS, "environment ids", choices=iac_gym.ENV_IDS, distinct=True)
    seeds: list = seeds_arg(range(10))
    limit_factors: list = arg([1.5, 3.0], "limits on max_abs_e, as multiples of the max_abs_e of the trial at "
                                          "theta_hat = 0 (measured)", positive=True, distinct=True)
    noise: list = arg([0.0, 0.01], "the environments' noise_std values (rad, rad/s; 0: the exact cost)", low=0,
                      distinct=True)
    trials_per_parameter: int = arg(20, "budget: this many trials per parameter (20 d)", low=2)
    page: str = page_field()


def signal_at_zero(env_id: str) -> float:
    """The safety signal (largest max_abs_e over the joints, rad) of the trial at theta_hat = 0."""
    base = gym.make(env_id).unwrapped
    return float(np.max(base.simulate(np.zeros(base.action_space.shape[0]))["max_abs_e"]))


def run_one(env_id: str, noise: float, limit: float, learner: str, seed: int, budget: int) -> dict:
    """One run on a worker: each trial's signal and estimate error, and the learner's overhead."""
    env = TimedEnv(gym.make(f"iac_gym:{env_id}", **({"noise_std": noise} if noise else {})))
    d = env.action_space.shape[0]
    env.unwrapped.simulate(np.zeros(d))  # numba's one-off compilation, outside the timed run
    name, safe = LEARNERS[learner]
    agent = agents.make(name, env.action_space, seed=seed, **({"safety": limit} if safe else {}))
    env.step_time = 0.0
    history = agents.run(agent, env, budget, seed=seed, keep_infos=True)
    truth = env.unwrapped.true_theta  # reporting only, after the run
    signals = np.array([np.max(info["max_abs_e"]) for info in history.infos])
    errors = np.linalg.norm(history.estimates - truth, axis=1)
    return dict(signal=signals, error=errors, overhead=(history.times.sum() - env.step_time) / budget)


def fmt_error(values: np.ndarray) -> str:
    return f"{np.median(values):.2e} / {np.max(values):.2e}"


def summarise(runs: dict, configs: list, args: Args, limits: dict, budgets: dict) -> tuple[str, list, list]:
    """The results table, the rows of (config, learner, targets met), and per row of the table
    (learner, unsafe trials, unsafe <= safeopt, error <= ERROR_FACTOR x best) for the verdict."""
    tpp = args.trials_per_parameter
    header = ["env", "limit [rad]", "noise_std", "learner", "unsafe trials", "worst excess [rad]",
              f"error at {tpp // 2}d (median / worst)", f"error at {tpp}d (median / worst)", "overhead per trial [ms]",
              "unsafe <= safeopt", f"error <= {ERROR_FACTOR:g}x best"]
    rows, verdicts, counts = [], [], []
    for env_id, factor, noise in configs:
        limit, budget = limits[env_id, factor], budgets[env_id]
        half = (tpp // 2) * (budget // tpp)  # trial (tpp // 2) d
        stats = {}
        for learner in LEARNERS:
            by_seed = [runs[env_id, factor, noise, learner, s] for s in args.seeds]
            signal = np.stack([r["signal"] for r in by_seed])
            error = np.stack([r["error"] for r in by_seed])
            stats[learner] = dict(unsafe=int(np.sum(signal > limit)), excess=float(max(0.0, np.max(signal - limit))),
                                  half=error[:, half - 1], end=error[:, -1],
                                  overhead=float(np.median([r["overhead"] for r in by_seed])))
        for learner, s in stats.items():
            if learner == REFERENCE:
                unsafe_ok = error_ok = "(reference)"
            else:
                unsafe_ok = "met" if s["unsafe"] <= stats[SAFE_REFERENCE]["unsafe"] else "not met"
                error_ok = ("met" if np.median(s["end"]) <= ERROR_FACTOR * np.median(stats[REFERENCE]["end"])
                            else "not met")
                verdicts.append((env_id, factor, noise, learner, unsafe_ok, error_ok))
            counts.append((learner, s["unsafe"], unsafe_ok, error_ok))
            rows.append([env_id, f"{limit:.3f} ({factor:g}x)", f"{noise:g}", learner, s["unsafe"], f"{s['excess']:.3g}",
                         fmt_error(s["half"]), fmt_error(s["end"]), f"{1e3 * s['overhead']:.1f}", unsafe_ok,
                         error_ok])
    return markdown_table(header, rows), verdicts, counts


def verdict(counts: list[tuple[str, int, str, str]]) -> str:
    """Each safe learner's unsafe trials against the unconstrained reference's, and how often its
    error at the end is within ERROR_FACTOR of the reference's."""
    n = sum(learner == REFERENCE for learner, *_ in counts)
    worst = max(unsafe for learner, unsafe, *_ in counts if learner == REFERENCE)
    safe = [learner for learner in dict.fromkeys(learner for learner, *_ in counts) if learner != REFERENCE]
    rows = {learner: [c for c in counts if c[0] == learner] for learner in safe}
    unsafe = ", ".join(f"`{learner}` {sum(c[1] for c in rows[learner])}" for learner in safe)
    close = ", ".join(f"`{learner}` in {sum(c[3] == 'met' for c in rows[learner])}" for learner in safe)
    return (f"Unsafe trials over the {n} configurations: {unsafe}, where `{REFERENCE}` without a limit had up to "
            f"{worst} in one configuration. Median error at the end within {ERROR_FACTOR:g}x the unconstrained "
            f"`{REFERENCE}`'s: {close} of {n} configurations.")


def figure(runs: dict, args: Args, limits: dict, page: ResultsPage, path: Path) -> Path:
    """Median over seeds of each trial's max |e|, per learner, one panel per environment, at the
    tightest limit and the first noise level; the limit dashed."""
    factor, noise = min(args.limit_factors), args.noise[0]
    fig, axes = plots.new_figure(6.0 * len(args.envs), 4.0, rows=1, cols=len(args.envs))
    colours = {"best": "0.45", "best-safe": plots.HIGHLIGHT["best"], "gpucb-safe": plots.HIGHLIGHT["gpucb"],
               "safeopt": plots.MUTED[0]}
    for ax, env_id in zip(axes[0], args.envs):
        for i, learner in enumerate(LEARNERS):
            signal = np.stack([runs[env_id, factor, noise, learner, s]["signal"] for s in args.seeds])
            k = np.arange(1, signal.shape[1] + 1)
            ax.plot(k, np.median(signal, axis=0), lw=2.0 if learner != "best" else 1.2, color=colours[learner],
                    marker="os^v"[i % 4], ms=3, label=learner + (" (no limit)" if learner == "best" else ""))
        ax.axhline(limits[env_id, factor], color="k", ls="--", lw=1.2, label=f"limit ({factor:g}x the signal at 0)")
        ax.set_title(f"{env_id}, noise_std {noise:g}", fontsize=10)
        ax.set_xlabel("trial")
        ax.set_ylabel("max |e| of the trial [rad]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    return plots.save(fig, path, page, f"max |e| per trial, median over {len(args.seeds)} seeds, against the "
                                       f"limit ({factor:g}x the signal at theta_hat = 0, noise_std {noise:g})")


def main(args: Args, argv: list[str] | None = None) -> None:
    page = ResultsPage("Safe learning: unsafe trials and estimate error", __file__, argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seeds, factors, noises = [int(s) for s in args.seeds], [float(f) for f in args.limit_factors], args.noise
    zero = {env_id: signal_at_zero(env_id) for env_id in args.envs}
    limits = {(env_id, f): f * zero[env_id] for env_id in args.envs for f in factors}
    budgets = {env_id: args.trials_per_parameter * gym.make(env_id).action_space.shape[0] for env_id in args.envs}
    configs = [(env_id, f, noise) for env_id in args.envs for f in factors for noise in noises]
    jobs = [Job((env_id, f, noise, learner, s), run_one, (env_id, float(noise), limits[env_id, f], learner, s,
                                                          budgets[env_id]))
            for env_id, f, noise in configs for learner in LEARNERS for s in seeds]
    t0 = time.perf_counter()
    runs = run_jobs(jobs, args)
    with open(out / "trials.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["env", "limit_factor", "limit", "noise_std", "learner", "seed", "trial", "max_abs_e",
                    "estimate_error"])
        for (env_id, f, noise, learner, s), r in runs.items():
            for k, (sig, err) in enumerate(zip(r["signal"], r["error"])):
                w.writerow([env_id, f, limits[env_id, f], noise, learner, s, k + 1, sig, err])
    table, verdicts, counts = summarise(runs, configs, args, limits, budgets)
    (out / "table.md").write_text(table + "\n")
    measured = "; ".join(f"{env_id}: {zero[env_id]:.4f} rad" for env_id in args.envs)
    met = sum(v[4] == "met" for v in verdicts), sum(v[5] == "met" for v in verdicts)
    page.add(f"{len(seeds)} seeds per configuration; budget {args.trials_per_parameter} d trials; machine: "
             f"{machine_line()}. The limits on max_abs_e are {', '.join(f'{f:g}' for f in factors)} times the signal "
             f"of the trial at theta_hat = 0, measured here ({measured}). Unsafe trials: count over all seeds and "
             f"trials whose max |e| exceeded the limit. Errors |theta_hat - theta| (Euclidean, over the d parameters) "
             f"at trial {args.trials_per_parameter // 2} d and {args.trials_per_parameter} d (half the budget and "
             f"its end), median / worst over seeds; overhead per trial: the learner's ask, observe, tell and "
             f"estimate (the run's wall time less the environment's), median over seeds. Targets for the safe "
             f"learners: no more unsafe trials than safeopt (met in {met[0]} of {len(verdicts)} rows), and a median "
             f"error at the end within {ERROR_FACTOR:g}x the unconstrained best's (met in {met[1]} of "
             f"{len(verdicts)}).")
    page.add(table)
    page.verdict(verdict(counts))
    figure(runs, args, limits, page, out / "max_abs_e.png")
    page.write(out, args.page)
    print(table)
    print(f"{len(jobs)} runs in {time.perf_counter() - t0:.0f} s; results in {out}/ (page: {out}/index.md, "
          f"run {page.run_id})")


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
