"""``TwoLinkISS-v0``: one learning iteration of the paper's ISS-based adaptive controller."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..control import ISSDesign
from ..reference import PolynomialReference, quintic_coefficients
from ..simulate import BatchResult, TrialResult, TrialSimulator, check_measurement
from ..systems.two_link import TwoLinkArm


def _pair(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (2,):
        raise ValueError(f"{name} must have 2 entries (one per joint), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _weight(name: str, value) -> np.ndarray:
    if value is None:
        return 100.0 * np.eye(2)
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (2, 2):
        raise ValueError(f"{name} must be a 2x2 matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    scale = max(1.0, float(np.abs(arr).max()))
    if not np.allclose(arr, arr.T, rtol=0.0, atol=1e-12 * scale):
        raise ValueError(f"{name} must be symmetric positive semi-definite; it is not symmetric: {arr.tolist()}")
    eig = np.linalg.eigvalsh(arr)
    if eig.min() < -1e-12 * scale:
        raise ValueError(f"{name} must be symmetric positive semi-definite; its eigenvalues are {eig.tolist()}")
    return arr


class TwoLinkISSEnv(gym.Env):
    """One closed-loop trial of the two-link arm under the ISS adaptive controller, as a bandit.

    ## Description

    The environment of Benosman, Farahmand and Xia, "Learning-Based Modular Indirect Adaptive
    Control for a Class of Nonlinear Systems" (ACC 2016). A two-link planar arm,
    ``H(q) q'' + C(q, q') q' + G(q) = tau``, carries an additive uncertainty on the first joint's
    acceleration, ``q'' = H^-1 (tau - C q' - G) - E G(q)`` with ``E = [[D1, D2], [0, 0]]``: two
    linearly dependent gravity coefficients that model-based estimators cannot separate. The
    controller is the paper's feedback linearisation plus Lyapunov-reconstruction robust term
    (eq. case3), ``tau = C q' + G + H (q_ref'' - Kd e' - Kp e) - H (Bt^T P z ||G||^2 - E_hat G)``,
    which keeps the tracking error input-to-state stable with respect to ``E - E_hat``.

    Each ``step`` is one learning iteration: the action is the estimate ``(D_hat1, D_hat2)``, the
    arm tracks the reference for ``t_final`` seconds from rest at ``q = 0``, and the reward is the
    negative tracking cost (eq. cost). The episode then ends: a learner (extremum seeking, GP-UCB,
    an RL agent) improves its estimate across episodes. The controller only ever sees the
    estimate; the true parameters act in the plant alone.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: ``(D_hat1, D_hat2)``, so ``E_hat = [[D_hat1, D_hat2], [0, 0]]``
    (dimensionless: fractions of the gravity vector, in 1/(kg m^2)). Actions outside the box are
    clipped to it (``info["clipped"]``); NaN/inf or a wrong shape raises ``ValueError``.

    ## Observation Space

    ``Box(-1, 1, (1,), float32)``, always ``[0.0]``: a bandit has no state.

    ## Rewards

    ``-J`` with ``J = int_0^tf (q - q_ref)^T Q1 (q - q_ref) + (q' - q_ref')^T Q2 (q' - q_ref') dt``
    (rad^2 s, weighted). With the defaults ``J`` is about 1.25 at ``E_hat = 0`` and 0 at the true
    value. A trial whose state leaves ``|e| <= divergence_threshold`` (or becomes non-finite) stops
    and returns ``-divergence_penalty`` with ``info["diverged"] = True``; rewards are never NaN.

    With ``noise_std > 0`` the cost is computed from noisy measurements: the angle and velocity
    errors are sampled at ``measurement_rate`` Hz (cubic Hermite interpolation between the
    integrator's steps), each sample gets independent Gaussian noise of standard deviation
    ``noise_std`` (rad, rad/s), and J is the trapezoid sum of the noisy samples' weighted
    squares (``info["J_noiseless"]`` keeps the exact J). Each step draws the trial's noise seed
    from ``self.np_random``. The controller's
    feedback is unaffected: it uses the true state (the noise models the learner's measurement
    of performance; noise inside the loop would need a stochastic integrator).

    ## Starting State

    Every trial starts at rest, ``q = q' = 0``, on the reference. The measurement noise is the
    only randomness; it comes from ``self.np_random``, seeded by ``reset(seed=...)``.

    ## Episode End

    ``terminated = True`` after the single step; never truncated.

    ## Info

    ``J`` (float, the cost; the penalty if diverged), ``delta_hat`` (the estimate applied, after
    clipping), ``clipped``, ``diverged``, ``status`` ("ok", "diverged" or "max_steps"),
    ``max_abs_e`` and ``final_e`` (rad, per joint), ``max_abs_e_dot`` and ``final_e_dot``
    (rad/s), ``n_steps`` (integrator steps), and, when ``record_trajectory=True`` or
    ``render_mode="rgb_array"``, ``trajectory``: a dict of arrays ``t`` (T,) s, ``q``,
    ``q_dot``, ``q_ref``, ``q_dot_ref`` (T, 2) rad and rad/s, ``tau`` (T, 2) N m, ``cost`` (T,).

    ## Arguments

    ```python
    gym.make("TwoLinkISS-v0", true_delta=(0.3, 0.6), Kp=(10.0, 10.0), Kd=(5.0, 5.0),
             Q1=100 * np.eye(2), Q2=100 * np.eye(2), t_final=2.0, q_final=1.5)
    ```

    - ``true_delta``: the plant's (D1, D2). Default (0.3, 0.6), the paper's.
    - ``Kp``, ``Kd``: per-joint proportional (1/s^2) and derivative (1/s) gains; both > 0 for
      a Hurwitz ``At``. Defaults (10, 10) and (5, 5) (the paper gives none).
    - ``Q1``, ``Q2``: 2x2 symmetric PSD cost weights on the angle and velocity errors. Default
      ``100 I``, which puts J near 1 at ``E_hat = 0`` so that the paper's MES gains work.
    - ``t_final``: trial length tf, s (> 0). Default 2.0. ``q_final``: both joints' final
      reference angle, rad. Default 1.5. The reference is the rest-to-rest quintic.
    - ``m1``, ``m2`` (kg), ``l1``, ``l2``, ``lc1``, ``lc2`` (m), ``I1``, ``I2`` (kg m^2),
      ``g`` (m/s^2): the arm, default the paper's 10.5, 5.5, 1.1, 1.1, 0.5, 0.5, 11/12, 5.5/12,
      9.8. All must be positive.
    - ``gravity``: ``"paper"`` (G1 as printed, with l2) or ``"textbook"`` (with lc2).
    - ``render_mode``: None or ``"rgb_array"`` (a plot of the last trial).
    - ``record_trajectory``: put the time series in ``info`` (default False: faster steps).
    - ``divergence_threshold``: bound on every |error| (rad, rad/s), default 1e3.
    - ``divergence_penalty``: cost reported for a diverged trial, default 1e6.
    - ``rtol``, ``atol``, ``max_steps``: integrator tolerances and step budget (see
      ``iac_gym.simulate.TrialSimulator``); defaults 1e-6, 1e-8, 100000.
    - ``noise_std``: standard deviation of the measurement noise on q (rad) and q' (rad/s)
      used for the cost; default 0 (exact J). ``measurement_rate``: its sampling rate, Hz,
      default 1000.

    ## Version History

    * v0: initial version (``noise_std`` added, default 0, without changing noiseless results).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, true_delta=(0.3, 0.6), Kp=(10.0, 10.0), Kd=(5.0, 5.0), Q1=None, Q2=None,
                 t_final: float = 2.0, q_final: float = 1.5, m1: float = 10.5, m2: float = 5.5,
                 l1: float = 1.1, l2: float = 1.1, lc1: float = 0.5, lc2: float = 0.5,
                 I1: float = 11.0 / 12.0, I2: float = 5.5 / 12.0, g: float = 9.8, gravity: str = "paper",
                 render_mode: str | None = None, record_trajectory: bool = False,
                 divergence_threshold: float = 1e3, divergence_penalty: float = 1e6,
                 rtol: float = 1e-6, atol: float = 1e-8, max_steps: int = 100_000,
                 noise_std: float = 0.0, measurement_rate: float = 1000.0):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self._true_delta = _pair("true_delta", true_delta)  # plant side only: never handed to the controller
        Kp, Kd = _pair("Kp", Kp), _pair("Kd", Kd)
        Q1, Q2 = _weight("Q1", Q1), _weight("Q2", Q2)
        if not np.isfinite(t_final) or t_final <= 0:
            raise ValueError(f"t_final must be a positive finite number of seconds, got {t_final!r}")
        if not np.isfinite(q_final):
            raise ValueError(f"q_final must be finite, got {q_final!r}")
        check_measurement(noise_std, measurement_rate)
        if not np.isfinite(divergence_penalty) or divergence_penalty <= 0:
            raise ValueError(f"divergence_penalty must be a positive finite number, got {divergence_penalty!r}")
        self.arm = TwoLinkArm(m1=m1, m2=m2, l1=l1, l2=l2, lc1=lc1, lc2=lc2, I1=I1, I2=I2, g=g, gravity=gravity)
        self.design = ISSDesign(self.arm.relative_degrees, [(Kp[0], Kd[0]), (Kp[1], Kd[1])])
        coeffs = quintic_coefficients(0.0, float(q_final), float(t_final))
        W = np.zeros((4, 4))
        W[0::2, 0::2] = Q1  # z = [e1, e1', e2, e2']
        W[1::2, 1::2] = Q2
        self.simulator = TrialSimulator(self.arm, self.design, PolynomialReference(np.stack([coeffs, coeffs])), W,
                                        float(t_final), rtol=rtol, atol=atol, max_steps=max_steps,
                                        divergence_threshold=divergence_threshold)
        self.Kp, self.Kd, self.Q1, self.Q2 = Kp, Kd, Q1, Q2
        self.t_final, self.q_final = float(t_final), float(q_final)
        self.divergence_penalty = float(divergence_penalty)
        self.noise_std, self.measurement_rate = float(noise_std), float(measurement_rate)
        self.record_trajectory = bool(record_trajectory)
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self._last_info: dict[str, Any] | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._last_info = None
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action):
        info = self.simulate(action, record=self.record_trajectory or self.render_mode == "rgb_array")
        self._last_info = info
        return np.zeros(1, dtype=np.float32), -info["J"], True, False, info

    def simulate(self, delta_hat, record: bool = False) -> dict[str, Any]:
        """Run one trial with the estimate ``delta_hat`` and return the step's ``info`` dict.

        The same validation and clipping as ``step``; counts as no step. ``record=True`` adds the
        ``trajectory`` time series.
        """
        delta_hat, clipped = self._check_action(delta_hat)
        E_hat = np.array([[delta_hat[0], delta_hat[1]], [0.0, 0.0]])
        noise_seed = int(self.np_random.integers(2**32)) if self.noise_std > 0 else 0
        result = self.simulator.run(self._E_true(), E_hat, record=record, noise_std=self.noise_std,
                                    measurement_rate=self.measurement_rate, noise_seed=noise_seed)
        return self._info(result, delta_hat, clipped)

    def _E_true(self) -> np.ndarray:
        """The plant's E (for the simulator only; the controller never receives it)."""
        return np.array([[self._true_delta[0], self._true_delta[1]], [0.0, 0.0]])

    def _check_action(self, action) -> tuple[np.ndarray, bool]:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"action must be an array of 2 numbers, got {action!r}") from exc
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,) = (D_hat1, D_hat2), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        clipped_a = np.clip(a, self.action_space.low, self.action_space.high)
        return clipped_a, bool(np.any(clipped_a != a))

    def _batch_info(self, result, deltas: np.ndarray, clipped: np.ndarray) -> tuple[dict, dict]:
        """Step infos of B trials as arrays with a leading axis B, and which envs have each key.

        ``result`` has the fields of ``BatchResult`` (arrays over B).
        """
        diverged = np.asarray(result.status) != "ok"
        J = result.J if result.J_measured is None else result.J_measured
        err, fin = np.asarray(result.max_abs_error), np.asarray(result.final_error)
        info = {
            "J": np.where(diverged, self.divergence_penalty, J).astype(np.float64),
            "delta_hat": np.asarray(deltas, dtype=np.float64),
            "clipped": np.asarray(clipped, dtype=bool),
            "diverged": diverged,
            "status": np.asarray(result.status, dtype=object),
            "max_abs_e": err[:, 0::2].copy(),
            "max_abs_e_dot": err[:, 1::2].copy(),
            "final_e": fin[:, 0::2].copy(),
            "final_e_dot": fin[:, 1::2].copy(),
            "n_steps": np.asarray(result.n_steps, dtype=np.int64),
        }
        present = {key: np.ones(len(diverged), dtype=bool) for key in info}
        if result.J_measured is not None:
            info["J_noiseless"] = np.where(diverged, 0.0, result.J).astype(np.float64)
            present["J_noiseless"] = ~diverged
        return info, present

    def _info(self, result: TrialResult, delta_hat: np.ndarray, clipped: bool) -> dict[str, Any]:
        batch = BatchResult(J=np.array([result.J]), status=np.array([result.status]),
                            n_steps=np.array([result.n_steps]), max_abs_error=result.max_abs_error[None, :],
                            final_error=result.final_error[None, :],
                            J_measured=None if result.J_measured is None else np.array([result.J_measured]))
        arrays, present = self._batch_info(batch, delta_hat[None, :], np.array([clipped]))
        info: dict[str, Any] = {key: (v[0].copy() if v.ndim > 1 else v[0] if v.dtype == object else v[0].item())
                                for key, v in arrays.items() if present[key][0]}
        if result.trajectory is not None:
            tr = result.trajectory
            info["trajectory"] = {
                "t": tr.t, "q": tr.xi[:, 0::2], "q_dot": tr.xi[:, 1::2], "q_ref": tr.xi_ref[:, 0::2],
                "q_dot_ref": tr.xi_ref[:, 1::2], "tau": tr.u, "cost": tr.cost,  # u is tau for the arm
            }
        return info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .rendering import render_trial

        return render_trial(self._last_info)
