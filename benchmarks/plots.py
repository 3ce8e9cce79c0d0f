"""Figures shared by the benchmark scripts (matplotlib, Agg backend, no global pyplot state).

Every figure is saved through ``save``: with a ``common.ResultsPage`` it carries that run's id
(in its PNG metadata and in a corner) and appears on the run's results page.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

HIGHLIGHT = {"best": "#d62728", "quadgp": "#d62728", "mes": "#1f77b4", "gpucb": "#2ca02c"}
"""Learners drawn bold, in fixed colours, in the comparison figures: the recommended one and the paper's two."""
MUTED = ["#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf", "#ff7f0e"]
"""Colours of the other learners (thin lines)."""


def new_figure(width: float = 7.0, height: float = 4.0, rows: int = 1, cols: int = 1, **kw):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, **kw)
    return fig, axes


def save(fig, path: Path, page=None, caption: str = "") -> Path:
    """Write ``fig`` to ``path``; with a ``ResultsPage``, stamped with its run id and shown on it."""
    if page is not None:
        return page.figure(fig, path, caption or Path(path).stem)
    fig.tight_layout()
    fig.savefig(path)
    return path


def unit_label(name: str, unit: str) -> str:
    """An axis label ``name [unit]`` (``[-]`` for a dimensionless quantity)."""
    return f"{name} [{unit or '-'}]"


def parameter_unit(env) -> str:
    """The unit of an environment's parameters (its action), "" if they have none or several."""
    spec = getattr(env.unwrapped, "iss_spec", None)
    units = set(spec.parameter_units) if spec is not None else set()
    return units.pop() if len(units) == 1 else ""


def cost_curve(costs: np.ndarray, title: str, path: Path, page=None) -> Path:
    """J over learning iterations (iteration k is the k-th trial), log scale."""
    fig, ax = new_figure()
    ax = ax[0, 0]
    k = np.arange(1, len(costs) + 1)
    ax.semilogy(k, np.maximum(costs, 1e-300), lw=1.2, label="J of the trial")
    ax.semilogy(k, np.maximum(np.minimum.accumulate(costs), 1e-300), "--", lw=1.2, label="best so far")
    ax.axhline(0.01 * costs[0], color="0.4", ls=":", lw=1.0, label="1% of the first trial's J")
    ax.legend(fontsize=8)
    ax.set_xlabel("learning iteration (one trial each)")
    ax.set_ylabel("cost J [rad^2 s, weighted]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    return save(fig, path, page, title)


def estimate_curves(estimates: np.ndarray, truth: np.ndarray, title: str, path: Path,
                    actions: np.ndarray | None = None, names: tuple[str, ...] | None = None,
                    unit: str = "1/(kg m^2)", page=None) -> Path:
    """Each estimate over iterations, one panel per parameter, true value dashed; tried actions faint.

    Iteration k's estimate is the learner's after the k-th trial's cost, so the curves start at
    iteration 1 (no estimate before the first observation).
    """
    d = estimates.shape[1]
    names = names or tuple(f"D{i + 1}" for i in range(d))
    fig, axes = new_figure(7.0, 2.2 * d + 0.6, rows=d, cols=1, sharex=True)
    k = np.arange(1, len(estimates) + 1)
    for i in range(d):
        ax = axes[i, 0]
        if actions is not None:
            ax.plot(k, actions[:, i], color="0.75", lw=0.8, label="applied (dithered) estimate")
        ax.plot(k, estimates[:, i], lw=1.5, label=f"estimate {names[i]}_hat")
        ax.axhline(truth[i], color="k", ls="--", lw=1.2, label=f"true {names[i]} = {truth[i]:g}")
        ax.set_ylabel(unit_label(f"{names[i]}_hat", unit))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[-1, 0].set_xlabel("learning iteration (estimate after that trial)")
    axes[0, 0].set_title(title, fontsize=10)
    return save(fig, path, page, title)


def tracking(before: dict, after: dict, labels: tuple[str, str], title: str, path: Path, page=None) -> Path:
    """q1 against q1_ref, the tracking error e1 = q1 - q1_ref, and q1_dot against q1_dot_ref,
    before and after learning."""
    fig, axes = new_figure(7.0, 7.5, rows=3, cols=1, sharex=True)
    ax = axes[0, 0]
    ax.plot(before["t"], before["q_ref"][:, 0], "k--", lw=1.5, label="q1 reference")
    for traj, label in zip((before, after), labels):
        ax.plot(traj["t"], traj["q"][:, 0], lw=1.3, label=label)
    ax.set_ylabel("q1 [rad]")
    ax = axes[1, 0]
    ax.axhline(0.0, color="k", lw=0.8)
    for traj, label in zip((before, after), labels):
        ax.plot(traj["t"], traj["q"][:, 0] - traj["q_ref"][:, 0], lw=1.3, label=label)
    ax.set_ylabel("e1 = q1 - q1_ref [rad]")
    ax = axes[2, 0]
    ax.plot(before["t"], before["q_dot_ref"][:, 0], "k--", lw=1.5, label="q1_dot reference")
    for traj, label in zip((before, after), labels):
        ax.plot(traj["t"], traj["q_dot"][:, 0], lw=1.3, label=label)
    ax.set_ylabel("q1_dot [rad/s]")
    for row in axes[:, 0]:
        row.grid(True, alpha=0.3)
        row.legend(fontsize=8, loc="best")
    axes[2, 0].set_xlabel("t [s]")
    axes[0, 0].set_title(title, fontsize=10)
    return save(fig, path, page, title)
