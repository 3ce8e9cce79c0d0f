"""What a trial returns: ``TrialResult`` (one trial, or arrays over a batch) and its ``Trajectory``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import deprecations


@dataclass
class Trajectory:
    """Time series of one trial, T samples at the integrator's steps.

    Attributes:
        t: (T,) s. xi: (T, n) state. xi_ref: (T, n) reference and its derivatives in xi's layout.
        u: (T, m) control. cost: (T,) running cost J(t). z_dot: (T, n) error derivative.
        filtered_lhs: (T, m) ``x - Omega_0`` and filtered_regressor: (T, m, d) ``Omega^T``, the
            X-swapping identifier's filtered signals (adapting trials with filters; else None).
    """

    t: np.ndarray
    xi: np.ndarray
    xi_ref: np.ndarray
    u: np.ndarray
    cost: np.ndarray
    z_dot: np.ndarray
    filtered_lhs: np.ndarray | None = None
    filtered_regressor: np.ndarray | None = None

    @property
    def z(self) -> np.ndarray:
        """Tracking errors xi - xi_ref, (T, n)."""
        return self.xi - self.xi_ref


@dataclass
class TrialResult:
    """Outcome of one trial, or of B trials (``run_batch``, ``run_adaptive_batch``: then every
    field but ``trajectory`` and ``estimates`` is an array with a leading axis B).

    Attributes:
        J: the cost (eq. cost); finite whenever status is "ok". status: a name of
            ``STATUS_NAMES`` (see ``TrialStatus``), "ok" for a completed trial.
        n_steps: integrator steps taken. max_abs_z, final_z: (n,) the largest |z_j| and z at the end.
        J_measured: the cost from noisy samples when noise was requested, else None.
        saturated_fraction: with sampled-data control or input limits, the fraction of the trial
            with some input at its limit, else None.
        trajectory: the time series of a recorded trial, else None.
        theta_final: (d,) an adapting trial's estimate at t_final (on the box). gamma_final:
            (d, d) its least-squares gain Gamma at t_final, else the gain used. Both are their
            initial values if the trial failed with a non-finite state. None for a plain trial.
        estimates: a recorded adapting trial's estimate at every step, ``{"t": (T,) s,
            "theta_hat": (T, d)}`` (one trial, ``record=True``), else None.
    """

    J: float | np.ndarray
    status: str | np.ndarray
    n_steps: int | np.ndarray
    max_abs_z: np.ndarray
    final_z: np.ndarray
    J_measured: float | np.ndarray | None = None
    saturated_fraction: float | np.ndarray | None = None
    trajectory: Trajectory | None = None
    theta_final: np.ndarray | None = None
    gamma_final: np.ndarray | None = None
    estimates: dict | None = None

    max_abs_error = deprecations.old_property("max_abs_error", "max_abs_z")
    final_error = deprecations.old_property("final_error", "final_z")
