"""How does the recommended learner's own work per trial grow with the number of trials and d?

Runs ``"best"`` (QuadGP) with its defaults, and Optuna's ``GPSampler`` (its defaults, through
``study.ask`` / ``study.tell``) as the reference, on a synthetic noisy quadratic bowl (no
environment: every second measured is the learner's) for N trials at each d of ``--runs``, and
times each ask and tell. Prints per learner and d, at trial counts up to the longest run: the
median and the largest time of one trial (ask + tell) over the trials since the previous count
(the largest shows the hyperparameter refits), the cumulative time, and the estimate's error
(Optuna's: its best observed point); then ``best``'s median time per trial over Optuna's at each
row (target: at most 1, at every d), the target of at most 10 ms per trial at d = 2 up to 100
trials, and how fast ``best``'s mean time per trial grows past 100 trials (the exponent of a
power law fitted on a log-log scale), against the target of at most quadratic growth.

    python benchmarks/learner_overhead.py                          # d = 2 to 49: about an hour on 2 idle cores
    python benchmarks/learner_overhead.py --runs 2:200 --seeds 0 --learners best

Each (d, seed) run is one process in turn (timings on an otherwise idle machine mean most). The
report (Markdown) goes to ``--out``/report.txt and, with the figure (``overhead.png``), to the
run's results page ``--out``/index.md; ``--page DIR`` copies it there (e.g.
docs/measured/learner-overhead).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
from common import CommonArgs, ResultsPage, arg, markdown_row, markdown_table, page_field, parse_args, seeds_arg
from gymnasium import spaces

import agents

LEARNERS = ("best", "optuna")
"""``best`` and the reference it is timed against (Optuna's ``GPSampler``)."""
D2_TARGET_MS, D2_TARGET_TRIALS = 10.0, 100
"""Target: ``best``'s median time per trial at d = 2 at most this, up to this many trials."""
GROWTH_FROM = 100
"""The growth exponent is fitted on the trials from this count on."""
GROWTH_TARGET = 2.0
"""Target: the time per trial grows no faster than n^GROWTH_TARGET past ``GROWTH_FROM`` trials."""
CHECKPOINTS = (25, 50, 100, 150, 200, 300, 400, 500)
"""Trial counts of the table (those up to each d's length)."""


def dim_and_trials(text: str) -> tuple[int, int]:
    """``--runs``'s parse: ``D:N``, N trials at d = D (D >= 1, N >= 2)."""
    parts = text.split(":")
    try:
        d, n = (int(p) for p in parts)
    except ValueError:
        raise ValueError(f"takes D:N (parameters, trials), e.g. 2:500, got {text!r}") from None
    if d < 1 or n < 2:
        raise ValueError(f"takes D >= 1 parameters and N >= 2 trials, got {text!r}")
    return d, n


def one_run_per_d(run: tuple[int, int], args) -> None:
    """``--runs``'s check: each d once."""
    if sum(d == run[0] for d, _ in args.runs) > 1:
        raise ValueError(f"takes each d once, got d = {run[0]} more than once")


@dataclasses.dataclass
class Args(CommonArgs):
    out: str = arg("results/learner_overhead", "output folder (results/ is git-ignored)")
    noise_std: float = arg(0.01, "standard deviation of the synthetic cost's noise (units of the cost)", low=0)
    runs: list = arg([(2, 500), (4, 200), (9, 200), (49, 245)], "D:N: N trials at d = D parameters, one per d",
                     parse=dim_and_trials, check=one_run_per_d)
    learners: list = arg(list(LEARNERS), f"any of {', '.join(LEARNERS)}", choices=LEARNERS, distinct=True)
    seeds: list = seeds_arg(range(3))
    page: str = page_field()


def bowl(d: int) -> tuple[np.ndarray, np.ndarray]:
    """The synthetic cost's minimiser (d,) in [-0.6, 0.6]^d and Hessian (d, d): eigenvalues 0.5 to 2
    along a rotation, both fixed (seed 0) so that every run solves the same problem."""
    rng = np.random.default_rng(0)
    rotation = np.linalg.qr(rng.standard_normal((d, d)))[0]
    return rng.uniform(-0.6, 0.6, d), rotation @ np.diag(np.linspace(0.5, 2.0, d)) @ rotation.T


def run(d: int, n: int, seed: int, noise_std: float, learner: str = "best") -> dict:
    """One run: the time of each trial (ask + tell, s) and the estimate's error after each."""
    if learner == "optuna":
        return run_optuna(d, n, seed, noise_std)
    x_star, H = bowl(d)
    learner = agents.make("best", spaces.Box(-1.0, 1.0, (d,), np.float64), seed=seed)
    rng = np.random.default_rng(1000 + seed)
    times, errors = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        x = learner.ask()
        t1 = time.perf_counter()
        cost = 0.5 * (x - x_star) @ H @ (x - x_star) + 0.1 + noise_std * rng.standard_normal()
        t2 = time.perf_counter()
        learner.tell(x, -cost)
        times.append(time.perf_counter() - t2 + (t1 - t0))
        errors.append(float(np.linalg.norm(learner.estimate - x_star)))
    learner.close()
    return {"time": np.asarray(times), "error": np.asarray(errors)}


def run_optuna(d: int, n: int, seed: int, noise_std: float) -> dict:
    """``run`` for Optuna's ``GPSampler`` (defaults, seeded): ``study.ask`` with d float
    parameters on [-1, 1], ``study.tell``; its estimate is its best observed point."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    x_star, H = bowl(d)
    study = optuna.create_study(sampler=optuna.samplers.GPSampler(seed=seed))
    space = {f"x{i}": optuna.distributions.FloatDistribution(-1.0, 1.0) for i in range(d)}
    rng = np.random.default_rng(1000 + seed)
    times, errors, best, best_x = [], [], np.inf, np.zeros(d)
    for _ in range(n):
        t0 = time.perf_counter()
        trial = study.ask(space)
        t1 = time.perf_counter()
        x = np.array([trial.params[f"x{i}"] for i in range(d)])
        cost = 0.5 * (x - x_star) @ H @ (x - x_star) + 0.1 + noise_std * rng.standard_normal()
        t2 = time.perf_counter()
        study.tell(trial, cost)
        times.append(time.perf_counter() - t2 + (t1 - t0))
        if cost < best:
            best, best_x = cost, x
        errors.append(float(np.linalg.norm(best_x - x_star)))
    return {"time": np.asarray(times), "error": np.asarray(errors)}


def binned_means(times: np.ndarray, start: int, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """The mean time per trial over (at most) ``bins`` geometric bins of the trials from ``start``
    to the last: the bins' geometric centres (trial counts) and their means, each (bins,)."""
    edges = np.unique(np.geomspace(start, len(times), bins + 1).astype(int))
    return np.sqrt(edges[:-1] * edges[1:]), np.array([times[a:b].mean() for a, b in zip(edges[:-1], edges[1:])])


def growth_exponent(times: np.ndarray, start: int = GROWTH_FROM) -> float:
    """The exponent p of mean time per trial ~ n^p past ``start`` trials: a least-squares line
    through log(mean time over each of 8 geometric bins of trials) against log(n)."""
    centres, means = binned_means(times, start, 8)
    return float(np.polyfit(np.log(centres), np.log(means), 1)[0])


def main(args: Args, argv: list[str] | None = None) -> None:
    out = Path(args.out)
    page = ResultsPage("The recommended learner's work per trial", __file__, argv)
    with page.report(out / "report.txt"):
        runs = {(learner, d, s): run(d, n, s, args.noise_std, learner)
                for learner in args.learners for d, n in args.runs for s in args.seeds}
        medians, growth = report(args, runs)
        plot(args, runs, out / "overhead.png", page)
    page.verdict(verdict(medians, growth))
    page.write(out, args.page)


def verdict(medians: dict, growth: list[tuple[int, int, float]]) -> str:
    """``best``'s range of median time per trial for each d, the targets against Optuna and at
    d = 2, and the growth exponents against their target."""
    ours = {d: rows for (learner, d), rows in medians.items() if learner == "best"}
    text = "A median of " + ", ".join(
        f"{min(ms for _, ms in rows):.1f} to {max(ms for _, ms in rows):.1f} ms per trial at d = {d} up to "
        f"{rows[-1][0]} trials" for d, rows in ours.items()) + "."
    ratios = ratio_rows(medians)
    if ratios:
        worst = max(ratios, key=lambda r: r[2])
        text += (f" Against Optuna's GPSampler: at most {worst[2]:.2f} times its median time per trial (d = "
                 f"{worst[0]}, {worst[1]} trials); the target of at most 1 at every d is "
                 f"{'met' if worst[2] <= 1 else 'NOT MET'}.")
    if 2 in ours:
        top = max(ms for k, ms in ours[2] if k <= D2_TARGET_TRIALS)
        text += (f" At d = 2 up to {D2_TARGET_TRIALS} trials at most {top:.1f} ms: the target of {D2_TARGET_MS:g} ms "
                 f"is {'met' if top <= D2_TARGET_MS else 'NOT MET'} (on this machine, at its load).")
    if growth:
        met = all(p <= GROWTH_TARGET for _, _, p in growth)
        text += (f" Past {GROWTH_FROM} trials the mean time per trial grows as "
                 + " and ".join(f"n^{p:.2f} (d = {d})" for d, _, p in growth)
                 + f": the target p <= {GROWTH_TARGET:g} is {'met' if met else 'NOT MET'}.")
    return text


def ratio_rows(medians: dict) -> list[tuple[int, int, float]]:
    """(d, trials, ``best``'s median time per trial over Optuna's) for every row both have."""
    out = []
    for (learner, d), rows in medians.items():
        theirs = dict(medians.get(("optuna", d), []))
        if learner == "best":
            out += [(d, k, ms / theirs[k]) for k, ms in rows if k in theirs and theirs[k] > 0]
    return out


def report(args: Args, runs: dict) -> tuple[dict, list[tuple[int, int, float]]]:
    """Print the page's tables; return the rows' median times per trial, ms ({(learner, d): [(trials, ms)]}),
    and ``best``'s growth exponents [(d, trials, p)]."""
    print(f"`best` (QuadGP, defaults) and Optuna's GPSampler (defaults) on a noisy quadratic bowl (noise std "
          f"{args.noise_std:g}; minimiser in [-0.6, 0.6]^d, Hessian eigenvalues 0.5 to 2), seeds "
          f"{[int(s) for s in args.seeds]}: the time of one trial (ask + tell) over the trials since the previous "
          f"row, median / largest over trials and seeds; cumulative time and error |theta_hat - theta| (Optuna: its "
          f"best observed point), medians over seeds\n")
    print(markdown_table(["learner", "d", "trials", "per trial, median [ms]", "per trial, largest [ms]",
                          "cumulative [s]", "error"]))
    verdicts, medians = [], {}
    for learner in args.learners:
        for d, n in args.runs:
            seeds = [runs[(learner, d, s)] for s in args.seeds]
            counts = [k for k in CHECKPOINTS if k < n] + [n]
            for previous, k in zip([0, *counts], counts):
                window = np.concatenate([r["time"][previous:k] for r in seeds])
                cumulative = np.median([r["time"][:k].sum() for r in seeds])
                error = np.median([r["error"][k - 1] for r in seeds])
                print(markdown_row([learner, d, k, f"{1e3 * np.median(window):.1f}", f"{1e3 * window.max():.0f}",
                                    f"{cumulative:.1f}", f"{error:.1e}"]))
                medians.setdefault((learner, d), []).append((k, 1e3 * float(np.median(window))))
            if learner == "best" and n >= 2 * GROWTH_FROM:
                exponent = float(np.median([growth_exponent(r["time"]) for r in seeds]))
                verdicts.append((d, n, exponent))
    ratios = ratio_rows(medians)
    if ratios:
        print("\n`best`'s median time per trial over Optuna's GPSampler's, per d and row; target: at most 1\n")
        print(markdown_table(["d", "trials", "ratio", "target"],
                             [[d, k, f"{r:.2f}", "met" if r <= 1 else "NOT MET"] for d, k, r in ratios]))
    if verdicts:
        print(f"\ngrowth of `best`'s mean time per trial past {GROWTH_FROM} trials (exponent p of n^p, a line "
              f"through 8 geometric bins on log-log axes, median over seeds); target p <= {GROWTH_TARGET:g}\n")
        print(markdown_table(["d", "trials", "p", "target"],
                             [[d, n, f"{p:.2f}", "met" if p <= GROWTH_TARGET else "NOT MET"] for d, n, p in verdicts]))
    return medians, verdicts


def plot(args: Args, runs: dict, path: Path, page: ResultsPage) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    colours = {}
    for learner in args.learners:
        for d, n in args.runs:
            binned = [binned_means(runs[(learner, d, s)]["time"], 5, 24) for s in args.seeds]
            centres, means = binned[0][0], np.median([m for _, m in binned], axis=0)
            style = "o-" if learner == "best" else "x--"
            line, = ax.loglog(centres, 1e3 * np.asarray(means), style, ms=3, color=colours.get(d),
                              label=f"{learner}, d = {d}")
            colours[d] = line.get_color()
            k = np.searchsorted(centres, GROWTH_FROM)
            if learner == "best" and k < len(centres):
                ref = 1e3 * means[k] * (centres[k:] / centres[k]) ** GROWTH_TARGET
                ax.loglog(centres[k:], ref, ":", color=line.get_color(), lw=0.8)
    ax.set_xlabel("trials n")
    ax.set_ylabel("mean time per trial [ms]")
    ax.legend(frameon=False, fontsize=7, ncol=2)
    ax.set_title("learner's own time per trial (ask + tell)")
    page.figure(fig, path, "Mean time per trial against trials: best (solid), Optuna's GPSampler (dashed); dotted: "
                           "n^2 from 100 trials on for scale")
    plt.close(fig)


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
