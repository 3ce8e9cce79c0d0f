"""``TrialCore``: the trials of one spec, shared by the single and the vector environment.

Estimates go in (validated and clipped here, once, at the environment's boundary), the trials
run (one, recorded or not, or B in one compiled parallel pass), and the step infos come out as
arrays: with no leading axis for one trial, with a leading axis B for a batch. Neither
environment reaches into the other: each holds a core and its own state (truth, noise
generators, the identifier's gain).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from .. import deprecations
from ..engine.results import Trajectory, TrialResult
from ..validate import real_array
from .spec import ISSBanditSpec

MAX_NUM_ENVS = 4096
"""The most envs a vector environment holds (``gym.make_vec(..., num_envs=N)`` for every id, the
episodic vector env, the SB3 vector env): a step's work and memory are bounded up front, at
N trials of a single env's bounds each."""

Views = dict[str, tuple[str, slice]]
"""Extra info (or trajectory) keys, each a copy of a generic key's entries along its last axis:
``{"max_abs_e_dot": ("max_abs_z", slice(1, None, 2))}``. A preset's own names for generic quantities."""


class TrialCore:
    """The trials of ``spec`` and their step infos.

    Args:
        spec: an ``ISSBanditSpec``.
        info_views, trajectory_views: a preset's extra names (see ``Views``) in the info and in
            ``info["trajectory"]``.

    Attributes:
        spec, design (``ISSDesign``), trials (the spec's ``Trials``, which run the kernel),
        action_space (the box of theta_hat, float32), adaptation (the ``Adaptation`` of
        ``spec.adaptation`` or ``spec.model_error``, else None).
    """

    def __init__(self, spec: ISSBanditSpec, info_views: Views | None = None, trajectory_views: Views | None = None):
        if not isinstance(spec, ISSBanditSpec):
            raise ValueError(f"spec must be an ISSBanditSpec, got {type(spec).__name__}")
        self.spec = spec
        self.design = spec.design()
        self.trials = spec.trials()
        d = spec.n_parameters
        self.action_space = spaces.Box(spec.low.astype(np.float32), spec.high.astype(np.float32), (d,), np.float32)
        self._low, self._high = self.action_space.low.astype(np.float64), self.action_space.high.astype(np.float64)
        self.info_views, self.trajectory_views = dict(info_views or {}), dict(trajectory_views or {})
        self.adaptation = None
        if spec.adaptation is not None or spec.model_error is not None:
            self.adaptation = self.trials.adaptation(spec.basis, spec.low, spec.high, spec.adaptation,
                                                     spec.model_error)
        self.carries_gain = spec.adaptation is not None and spec.adaptation.law == "least_squares"
        """Whether the identifier's gain Gamma is memory that carries from trial to trial."""
        self._simulator = None

    @property
    def simulator(self):
        """A ``TrialSimulator`` of the spec's trial, for running or inspecting trials directly
        (``error_derivative``, ``run_adaptive``, ...); made on first use. The environments run
        their trials through ``trials``."""
        if self._simulator is None:
            self._simulator = self.spec.simulator(self.design)
        return self._simulator

    # -- the boundary ------------------------------------------------------------------------------
    def action(self, action) -> tuple[np.ndarray, bool]:
        """One action validated and clipped to the box: (theta (d,) float64, whether it was clipped).

        Raises:
            ValueError: not d finite real numbers (bool, complex, strings, dates are refused).
        """
        d = self.spec.n_parameters
        if isinstance(action, np.ndarray) and action.dtype.kind == "f" and action.shape == (d,):
            a = action.astype(np.float64)  # the common case, a new array
        else:
            try:
                a = real_array("action", action)
            except ValueError as exc:
                raise ValueError(f"action must be an array of {d} numbers ({exc})") from None
            if a.shape != (d,):
                raise ValueError(f"action must have shape ({d},) = ({', '.join(self.spec.parameter_names)}), "
                                 f"got shape {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action must be finite, got {a.tolist()}")
        clipped = np.minimum(np.maximum(a, self._low), self._high)  # the box's clip
        return clipped, bool((clipped != a).any())

    def actions(self, actions, num_envs: int) -> tuple[np.ndarray, np.ndarray]:
        """A batch (num_envs, d) validated and clipped: (thetas (B, d), clipped (B,) bool).

        Raises:
            ValueError: the wrong shape, or a row that is not finite (named "env i").
        """
        d = self.spec.n_parameters
        a = real_array("actions", actions)
        if a.shape != (num_envs, d):
            raise ValueError(f"actions must have shape ({num_envs}, {d}), got {a.shape}")
        bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
        if bad.size:
            raise ValueError(f"env {bad[0]}: action must be finite, got {a[bad[0]].tolist()}")
        clipped = np.clip(a, self._low, self._high)
        return clipped, np.any(clipped != a, axis=1)

    # -- trials ------------------------------------------------------------------------------------
    def run(self, thetas: np.ndarray, true_E: np.ndarray, noise_seeds, gammas=None,
            record: bool = False) -> TrialResult:
        """The trials of checked estimates: one for ``thetas`` (d,) (``noise_seeds`` an int,
        ``gammas`` (d, d) or None, ``record`` for the time series), or B for ``thetas`` (B, d)
        (``noise_seeds`` (B,), ``gammas`` (B, d, d) or None; no time series), at the plant's
        ``true_E`` (m, p). ``gammas`` is the least-squares identifier's Gamma(0) (None: its gain)."""
        spec, trials = self.spec, self.trials
        if thetas.ndim == 1:
            if self.adaptation is None:
                return trials.run(true_E, spec.E(thetas), record, spec.noise_std, spec.measurement_rate, noise_seeds)
            y0 = trials.initial_states(self.adaptation, thetas[None], None if gammas is None else gammas[None])
            return trials.run_adaptive(true_E, self.adaptation, y0, record, spec.noise_std, spec.measurement_rate,
                                       noise_seeds)
        seeds = np.asarray(noise_seeds, dtype=np.int64)
        if self.adaptation is None:
            return trials.run_batch(true_E, spec.E(thetas), spec.noise_std, spec.measurement_rate, seeds)
        y0s = trials.initial_states(self.adaptation, thetas, gammas)
        return trials.run_adaptive_batch(true_E, self.adaptation, y0s, spec.noise_std, spec.measurement_rate, seeds)

    def noise_seed(self, rng: np.random.Generator) -> int:
        """A trial's noise seed from ``rng`` (0, drawing nothing, without noise)."""
        return int(rng.integers(2**32)) if self.spec.noise_std > 0 else 0

    # -- infos -------------------------------------------------------------------------------------
    def infos(self, result: TrialResult, thetas: np.ndarray, clipped) -> tuple[dict[str, np.ndarray], dict]:
        """The step infos of the trials in ``result`` as arrays (no leading axis for one trial, B
        for a batch), and for each key where it is present (``J_noiseless``: not for a diverged
        trial). ``thetas`` and ``clipped`` are what ``action``/``actions`` returned."""
        diverged = np.asarray(result.status) != "ok"
        J = result.J if result.J_measured is None else result.J_measured
        err, fin = np.asarray(result.max_abs_z), np.asarray(result.final_z)
        out = self.design.offsets
        info = {
            "J": np.where(diverged, self.spec.divergence_penalty, J).astype(np.float64),
            "theta_hat": np.asarray(thetas, dtype=np.float64),
            "clipped": np.asarray(clipped, dtype=bool),
            "diverged": diverged,
            "status": np.asarray(result.status, dtype=object),
            "max_abs_e": err[..., out],
            "final_e": fin[..., out],
            "max_abs_z": err.copy(),
            "final_z": fin.copy(),
            "n_steps": np.asarray(result.n_steps, dtype=np.int64),
        }
        if result.saturated_fraction is not None:
            info["saturated_fraction"] = np.asarray(result.saturated_fraction, dtype=np.float64)
        if result.theta_final is not None:
            info["theta_final"] = np.asarray(result.theta_final, dtype=np.float64)
        for name, (source, index) in self.info_views.items():
            info[name] = info[source][..., index].copy()
        present = dict.fromkeys(info, np.ones(diverged.shape, dtype=bool))
        if result.J_measured is not None:
            info["J_noiseless"] = np.where(diverged, 0.0, result.J).astype(np.float64)
            present["J_noiseless"] = ~diverged
        return info, present

    def info(self, result: TrialResult, theta: np.ndarray, clipped: bool) -> dict[str, Any]:
        """The step info of one trial: ``infos`` with Python scalars, its time series if recorded."""
        arrays, present = self.infos(result, theta, clipped)
        info: dict[str, Any] = deprecations.StepInfo((key, value.item() if value.ndim == 0 else value)
                                                     for key, value in arrays.items() if present[key])
        if result.trajectory is not None:
            info["trajectory"] = self.trajectory(result.trajectory)
        if result.estimates is not None:
            info["estimates"] = result.estimates
        return info

    def trajectory(self, trajectory: Trajectory) -> dict[str, np.ndarray]:
        """The ``info["trajectory"]`` dict of one recorded trial."""
        out = self.design.offsets
        series = {"t": trajectory.t, "xi": trajectory.xi, "xi_ref": trajectory.xi_ref, "y": trajectory.xi[:, out],
                  "y_ref": trajectory.xi_ref[:, out], "u": trajectory.u, "cost": trajectory.cost}
        if trajectory.filtered_lhs is not None:
            series["filtered_lhs"] = trajectory.filtered_lhs
            series["filtered_regressor"] = trajectory.filtered_regressor
        for name, (source, index) in self.trajectory_views.items():
            series[name] = series[source][..., index].copy()
        return series
