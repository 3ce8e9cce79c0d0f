"""Figures a control reader can read: titles inside the image, units on the axes, thresholds drawn,
the recommended learner and the paper's two highlighted, no estimate before the first trial."""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import iac_gym  # noqa: F401
from iac_gym.envs.rendering import render_trial

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
import compare_agents  # noqa: E402
import plots  # noqa: E402


def ink_columns(image: np.ndarray, rows: slice) -> np.ndarray:
    """Columns of the image that hold anything darker than the white background, in those rows."""
    return np.flatnonzero((image[rows].min(axis=2) < 200).any(axis=0))


@pytest.mark.parametrize("title", ["short", "stiffness/30% = 0.1234, preload/30% = -0.5678   J = 1.243   DIVERGED",
                                   "x" * 90])
def test_a_rendered_title_fits_in_a_one_output_frame(title):
    spec = gym.make("SoftLandingISS-v0").unwrapped.iss_spec  # one output: the narrowest frame, 320 px
    image = render_trial(None, spec, title)
    assert image.shape[1] == 320
    cols = ink_columns(image, slice(0, 40))
    assert cols.size, "no title drawn"
    assert cols.min() >= 3 and cols.max() <= image.shape[1] - 4, (cols.min(), cols.max())


def test_the_title_test_can_fail():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.0, 5.0), dpi=80)
    canvas = FigureCanvasAgg(fig)
    fig.suptitle("stiffness/30% = 0.1234, preload/30% = -0.5678   J = 1.243   DIVERGED", fontsize=10)
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[:, :, :3]
    cols = ink_columns(image, slice(0, 40))
    assert cols.min() < 3 or cols.max() > image.shape[1] - 4  # matplotlib alone cuts it at both edges


def curves(values):
    return {0: dict(cost=np.array(values), error=np.array(values))}


def test_learning_curves_draw_thresholds_units_and_highlight_the_three():
    runs = {name: curves([1.0, 0.1, 1e-3]) for name in ("random", "best", "mes", "gpucb", "ppo")}
    fig = compare_agents.learning_curves_figure(runs, "t", J0=1.25, unit="1/(kg m^2)")
    cost_ax, error_ax = fig.axes[:2]
    assert "[1/(kg m^2)]" in error_ax.get_ylabel() and "[rad^2 s" in cost_ax.get_ylabel()
    flat = lambda ax, y: [ln for ln in ax.get_lines() if np.allclose(ln.get_ydata(), y)]  # noqa: E731
    assert flat(cost_ax, 0.0125) and flat(error_ax, 0.05)
    widths = {ln.get_label(): ln.get_linewidth() for ln in error_ax.get_lines() if not ln.get_label().startswith("_")}
    assert min(widths[n] for n in ("best", "mes", "gpucb")) > max(widths[n] for n in ("random", "ppo"))
    labels = [t.get_text() for t in error_ax.get_legend().get_texts()]
    assert labels[-1].startswith("threshold")


def test_estimates_start_at_the_first_trial_and_carry_the_unit(tmp_path):
    est = np.array([[0.1, 0.2], [0.2, 0.4], [0.3, 0.6]])
    captured = {}

    class Page:
        def figure(self, fig, path, caption):
            captured["fig"] = fig
            return path

    plots.estimate_curves(est, np.array([0.3, 0.6]), "t", tmp_path / "e.png", page=Page())
    ax = captured["fig"].axes[0]
    line = [ln for ln in ax.get_lines() if ln.get_label().startswith("estimate")][0]
    assert line.get_xdata()[0] == 1  # the estimate after the first trial, none before it
    assert ax.get_ylabel() == "D1_hat [1/(kg m^2)]"


def test_the_paper_tracking_figure_has_an_error_panel(tmp_path):
    env = gym.make("TwoLinkISS-v0").unwrapped
    before = env.simulate(np.zeros(2), record=True)["trajectory"]
    after = env.simulate(np.array([0.3, 0.6]), record=True)["trajectory"]
    captured = {}

    class Page:
        def figure(self, fig, path, caption):
            captured["fig"] = fig
            return path

    plots.tracking(before, after, ("before", "after"), "t", tmp_path / "t.png", page=Page())
    labels = [ax.get_ylabel() for ax in captured["fig"].axes]
    assert any(label.startswith("e1 = q1 - q1_ref [rad]") for label in labels), labels
    error = [ax for ax in captured["fig"].axes if ax.get_ylabel().startswith("e1")][0]
    drawn = [ln.get_ydata() for ln in error.get_lines() if ln.get_label() == "before"][0]
    np.testing.assert_allclose(drawn, before["q"][:, 0] - before["q_ref"][:, 0])
