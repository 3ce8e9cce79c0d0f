"""Pictures of one trial (matplotlib is an optional dependency: ``pip install iac-gym[plot]``)."""

from __future__ import annotations

from typing import Any

import numpy as np


def _figure_module():
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("rendering needs matplotlib: pip install 'iac-gym[plot]'") from exc
    return Figure, FigureCanvasAgg


def plot_trial(axes, trajectory: dict[str, np.ndarray], label: str = "", style: str = "-",
               reference: bool = True) -> None:
    """Draw q and q' of both joints against their references onto a 2x2 array of axes."""
    t = trajectory["t"]
    for j in range(2):
        ax_q, ax_v = axes[0, j], axes[1, j]
        if reference:
            ax_q.plot(t, trajectory["q_ref"][:, j], "k--", lw=1.2, label=f"q{j + 1}_ref")
            ax_v.plot(t, trajectory["q_dot_ref"][:, j], "k--", lw=1.2, label=f"q{j + 1}_dot_ref")
        ax_q.plot(t, trajectory["q"][:, j], style, lw=1.5, label=f"q{j + 1} {label}".strip())
        ax_v.plot(t, trajectory["q_dot"][:, j], style, lw=1.5, label=f"q{j + 1}_dot {label}".strip())
        ax_q.set_ylabel(f"q{j + 1} [rad]")
        ax_v.set_ylabel(f"q{j + 1}_dot [rad/s]")
        ax_v.set_xlabel("t [s]")
        for ax in (ax_q, ax_v):
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, loc="best")


def render_trial(info: dict[str, Any] | None, size=(8.0, 5.0), dpi: int = 80) -> np.ndarray:
    """An RGB image (H x W x 3 uint8) of the trial described by a step's ``info``."""
    Figure, FigureCanvasAgg = _figure_module()
    fig = Figure(figsize=size, dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2, sharex=True)
    if info is None or "trajectory" not in info:
        fig.suptitle("no trial yet: call step() first")
    else:
        d = info["delta_hat"]
        plot_trial(axes, info["trajectory"])
        fig.suptitle(f"D_hat = ({d[0]:.4f}, {d[1]:.4f})   J = {info['J']:.4g}"
                     + ("   DIVERGED" if info["diverged"] else ""), fontsize=10)
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
