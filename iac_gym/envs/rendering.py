"""Pictures of one trial, for any number of outputs (matplotlib: ``pip install iac-gym[plot]``)."""

from __future__ import annotations

import numpy as np

from ..engine.results import Trajectory
from .spec import ISSBanditSpec


def _figure_module():
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("rendering needs matplotlib: pip install 'iac-gym[plot]'") from exc
    return Figure, FigureCanvasAgg


def plot_trial(axes, trajectory: Trajectory, spec: ISSBanditSpec, label: str = "", style: str = "-",
               reference: bool = True) -> None:
    """Draw each output against its reference (row 0) and its derivative against the reference's
    (row 1; the control instead for an output of relative degree 1) onto a 2 x m array of axes."""
    t = trajectory.t
    offsets = np.concatenate([[0], np.cumsum(spec.system.relative_degrees)[:-1]])
    for i, (off, r) in enumerate(zip(offsets, spec.system.relative_degrees)):
        name, unit = spec.output_names[i], spec.output_units[i]
        top, bottom = axes[0, i], axes[1, i]
        if reference:
            top.plot(t, trajectory.xi_ref[:, off], "k--", lw=1.2, label=f"{name}_ref")
        top.plot(t, trajectory.xi[:, off], style, lw=1.5, label=f"{name} {label}".strip())
        top.set_ylabel(f"{name} [{unit}]" if unit else name)
        if r >= 2:
            if reference:
                bottom.plot(t, trajectory.xi_ref[:, off + 1], "k--", lw=1.2, label=f"{name}'_ref")
            bottom.plot(t, trajectory.xi[:, off + 1], style, lw=1.5, label=f"{name}' {label}".strip())
            bottom.set_ylabel(f"{name}' [{unit}/s]" if unit else f"{name}'")
        else:
            bottom.plot(t, trajectory.u[:, i], style, lw=1.5, label=f"u_{i + 1} {label}".strip())
            bottom.set_ylabel(f"u_{i + 1}")
        bottom.set_xlabel("t [s]")
        for ax in (top, bottom):
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, loc="best")


def fit_title(fig, renderer, title: str, fontsize: float = 10.0, margin: float = 0.03):
    """Set ``title`` as the figure's suptitle, wrapped at spaces (and, if a word is still too long,
    in a smaller font) so that it fits inside the figure with ``margin`` (a fraction of the width)
    on each side; returns the Text."""
    import textwrap

    text = fig.suptitle(title, fontsize=fontsize)
    room = fig.bbox.width * (1.0 - 2.0 * margin)
    parts = [p.strip() for p in title.split("   ") if p.strip()]  # the env's titles: "estimate   J = ..."
    candidates = [title, "\n".join(parts)] if len(parts) > 1 else [title]
    candidates += [textwrap.fill(title, chars, break_long_words=False) for chars in range(len(title), 0, -1)]
    for candidate in candidates:
        text.set_text(candidate)
        if text.get_window_extent(renderer).width <= room:
            return text
    while text.get_window_extent(renderer).width > room and text.get_fontsize() > 4:
        text.set_fontsize(text.get_fontsize() * 0.9)
    return text


def render_trial(trajectory: Trajectory | None, spec: ISSBanditSpec, title: str,
                 size_per_output=(4.0, 5.0), dpi: int = 80) -> np.ndarray:
    """An RGB image (H x W x 3 uint8) of one trial (a blank figure with ``title`` if None)."""
    Figure, FigureCanvasAgg = _figure_module()
    m = spec.system.n_outputs
    fig = Figure(figsize=(size_per_output[0] * m, size_per_output[1]), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    axes = fig.subplots(2, m, sharex=True, squeeze=False)
    if trajectory is not None:
        plot_trial(axes, trajectory, spec)
    fit_title(fig, canvas.get_renderer(), title)
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
