"""How does the recommended learner's own work per trial grow with the number of trials and d?

Runs ``"best"`` (QuadGP) with its defaults on a synthetic noisy quadratic bowl (no environment:
every second measured is the learner's) for ``--trials`` trials at each d of ``--dims``, and
times each ``ask`` and ``tell``. Prints per d, at trial counts up to the longest run: the median
and the largest time of one trial (ask + tell) over the trials since the previous count (the
largest shows the hyperparameter refits), the cumulative time, and the estimate's error; then
how fast the mean time per trial grows past 100 trials (the exponent of a power law fitted on a
log-log scale), against the target of at most quadratic growth.

    python benchmarks/learner_overhead.py                          # d = 2 to 500 trials, d = 9 to 200: a few minutes
    python benchmarks/learner_overhead.py --runs 2:200 --seeds 0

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
    runs: list = arg([(2, 500), (9, 200)], "D:N: N trials at d = D parameters, one per d", parse=dim_and_trials,
                     check=one_run_per_d)
    seeds: list = seeds_arg(range(3))
    page: str = page_field()


def bowl(d: int) -> tuple[np.ndarray, np.ndarray]:
    """The synthetic cost's minimiser (d,) in [-0.6, 0.6]^d and Hessian (d, d): eigenvalues 0.5 to 2
    along a rotation, both fixed (seed 0) so that every run solves the same problem."""
    rng = np.random.default_rng(0)
    rotation = np.linalg.qr(rng.standard_normal((d, d)))[0]
    return rng.uniform(-0.6, 0.6, d), rotation @ np.diag(np.linspace(0.5, 2.0, d)) @ rotation.T


def run(d: int, n: int, seed: int, noise_std: float) -> dict:
    """One run: the time of each trial (ask + tell, s) and the estimate's error after each."""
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
        runs = {(d, s): run(d, n, s, args.noise_std) for d, n in args.runs for s in args.seeds}
        medians, growth = report(args, runs)
        plot(args, runs, out / "overhead.png", page)
    page.verdict(verdict(medians, growth))
    page.write(out, args.page)


def verdict(medians: dict[int, list[tuple[int, float]]], growth: list[tuple[int, int, float]]) -> str:
    """The range of the median time per trial for each d, and the growth exponents against their target."""
    text = "A median of " + ", ".join(
        f"{min(ms for _, ms in rows):.1f} to {max(ms for _, ms in rows):.1f} ms per trial at d = {d} up to "
        f"{rows[-1][0]} trials" for d, rows in medians.items()) + "."
    if growth:
        met = all(p <= GROWTH_TARGET for _, _, p in growth)
        text += (f" Past {GROWTH_FROM} trials the mean time per trial grows as "
                 + " and ".join(f"n^{p:.2f} (d = {d})" for d, _, p in growth)
                 + f": the target p <= {GROWTH_TARGET:g} is {'met' if met else 'NOT MET'}.")
    return text


def report(args: Args, runs: dict) -> tuple[dict[int, list[tuple[int, float]]], list[tuple[int, int, float]]]:
    """Print the page's tables; return the rows' median times per trial, ms ({d: [(trials, ms)]}), and the
    growth exponents [(d, trials, p)]."""
    print(f"`best` (QuadGP, defaults) on a noisy quadratic bowl (noise std {args.noise_std:g}; minimiser in "
          f"[-0.6, 0.6]^d, Hessian eigenvalues 0.5 to 2), seeds {[int(s) for s in args.seeds]}: the time of one "
          f"trial (ask + tell) over the trials since the previous row, median / largest over trials and seeds; "
          f"cumulative time and error |theta_hat - theta|, medians over seeds\n")
    print(markdown_table(["d", "trials", "per trial, median [ms]", "per trial, largest [ms]", "cumulative [s]",
                          "error"]))
    verdicts, medians = [], {}
    for d, n in args.runs:
        seeds = [runs[(d, s)] for s in args.seeds]
        counts = [k for k in CHECKPOINTS if k < n] + [n]
        for previous, k in zip([0, *counts], counts):
            window = np.concatenate([r["time"][previous:k] for r in seeds])
            cumulative = np.median([r["time"][:k].sum() for r in seeds])
            error = np.median([r["error"][k - 1] for r in seeds])
            print(markdown_row([d, k, f"{1e3 * np.median(window):.1f}", f"{1e3 * window.max():.0f}",
                                f"{cumulative:.1f}", f"{error:.1e}"]))
            medians.setdefault(d, []).append((k, 1e3 * float(np.median(window))))
        if n >= 2 * GROWTH_FROM:
            exponent = float(np.median([growth_exponent(r["time"]) for r in seeds]))
            verdicts.append((d, n, exponent))
    if verdicts:
        print(f"\ngrowth of the mean time per trial past {GROWTH_FROM} trials (exponent p of n^p, a line through "
              f"8 geometric bins on log-log axes, median over seeds); target p <= {GROWTH_TARGET:g}\n")
        print(markdown_table(["d", "trials", "p", "target"],
                             [[d, n, f"{p:.2f}", "met" if p <= GROWTH_TARGET else "NOT MET"] for d, n, p in verdicts]))
    return medians, verdicts


def plot(args: Args, runs: dict, path: Path, page: ResultsPage) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for d, n in args.runs:
        binned = [binned_means(runs[(d, s)]["time"], 5, 24) for s in args.seeds]
        centres, means = binned[0][0], np.median([m for _, m in binned], axis=0)
        line, = ax.loglog(centres, 1e3 * np.asarray(means), "o-", ms=3, label=f"d = {d}")
        k = np.searchsorted(centres, GROWTH_FROM)
        if k < len(centres):
            ref = 1e3 * means[k] * (centres[k:] / centres[k]) ** GROWTH_TARGET
            ax.loglog(centres[k:], ref, ":", color=line.get_color(), label=f"n^{GROWTH_TARGET:g} from {GROWTH_FROM}")
    ax.set_xlabel("trials n")
    ax.set_ylabel("mean time per trial [ms]")
    ax.legend(frameon=False)
    ax.set_title("`best`: learner's own time per trial (ask + tell)")
    page.figure(fig, path, "Mean time per trial against trials, with n^2 from 100 trials on for scale")
    plt.close(fig)


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
