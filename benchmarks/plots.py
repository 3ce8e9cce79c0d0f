"""Figures shared by the benchmark scripts (matplotlib, Agg backend, no global pyplot state)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def new_figure(width: float = 7.0, height: float = 4.0, rows: int = 1, cols: int = 1, **kw):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, **kw)
    return fig, axes


def save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path)
    return path


def cost_curve(costs: np.ndarray, title: str, path: Path) -> Path:
    """J over learning iterations, log scale."""
    fig, ax = new_figure()
    ax = ax[0, 0]
    k = np.arange(len(costs))
    ax.semilogy(k, np.maximum(costs, 1e-300), lw=1.2, label="J of the trial")
    ax.semilogy(k, np.maximum(np.minimum.accumulate(costs), 1e-300), "--", lw=1.2, label="best so far")
    ax.legend(fontsize=8)
    ax.set_xlabel("learning iteration (one trial each)")
    ax.set_ylabel("cost J [rad^2 s, weighted]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    return save(fig, path)


def estimate_curves(estimates: np.ndarray, truth: np.ndarray, title: str, path: Path,
                    actions: np.ndarray | None = None) -> Path:
    """D_hat_i over iterations, one panel per parameter, true value dashed; tried actions faint."""
    d = estimates.shape[1]
    fig, axes = new_figure(7.0, 2.2 * d + 0.6, rows=d, cols=1, sharex=True)
    k = np.arange(len(estimates))
    for i in range(d):
        ax = axes[i, 0]
        if actions is not None:
            ax.plot(k, actions[:, i], color="0.75", lw=0.8, label="applied (dithered) estimate")
        ax.plot(k, estimates[:, i], lw=1.5, label=f"estimate D_hat{i + 1}")
        ax.axhline(truth[i], color="k", ls="--", lw=1.2, label=f"true D{i + 1} = {truth[i]:g}")
        ax.set_ylabel(f"D_hat{i + 1} [-]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[-1, 0].set_xlabel("learning iteration")
    axes[0, 0].set_title(title)
    return save(fig, path)


def tracking(before: dict, after: dict, labels: tuple[str, str], title: str, path: Path) -> Path:
    """q1 against q1_ref and q1_dot against q1_dot_ref, before and after learning."""
    fig, axes = new_figure(7.0, 5.5, rows=2, cols=1, sharex=True)
    for row, (key, ref_key, unit) in enumerate((("q", "q_ref", "rad"), ("q_dot", "q_dot_ref", "rad/s"))):
        ax = axes[row, 0]
        ax.plot(before["t"], before[ref_key][:, 0], "k--", lw=1.5, label=f"{ref_key.replace('_ref', '')}1 reference")
        ax.plot(before["t"], before[key][:, 0], lw=1.3, label=labels[0])
        ax.plot(after["t"], after[key][:, 0], lw=1.3, label=labels[1])
        ax.set_ylabel(f"{key}1 [{unit}]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[1, 0].set_xlabel("t [s]")
    axes[0, 0].set_title(title)
    return save(fig, path)
