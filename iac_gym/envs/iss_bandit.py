"""``ISSBanditEnv``: one learning iteration of the paper's ISS adaptive controller, for any spec."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..simulate import BatchResult, TrialResult, Trajectory
from ..validate import check_array, real_array
from .drift import truth_rng
from .spec import ISSBanditSpec


class ISSBanditEnv(gym.Env):
    """One closed-loop trial of a system of the paper's class under the ISS controller, as a bandit.

    ## Description

    Benosman, Farahmand and Xia, "Learning-Based Modular Indirect Adaptive Control for a Class of
    Nonlinear Systems" (ACC 2016), for any system ``y^(r) = b(xi) + A(xi) u + E Q(xi, t)`` of
    their class (``spec.system``). The unknown ``E`` (m x p) is ``E(theta) = sum_k theta_k B_k``
    (``spec.basis``); the plant runs with ``E(spec.true_theta)``. The controller is the paper's
    feedback linearisation plus Lyapunov-reconstruction robust term (eq. case3),
    ``u = A^-1 (v_s - b) - A^-1 (Bt^T P z ||Q||^2 + E_hat Q)``, which keeps the tracking error
    ``z`` input-to-state stable with respect to ``E - E_hat``. Each ``step`` is one learning
    iteration: the action is the estimate theta_hat, ``E_hat = E(theta_hat)``, the system tracks
    ``spec.reference`` for ``spec.t_final`` seconds from ``z = 0``, and the reward is ``-J``.

    ## Action Space

    ``Box(spec.low, spec.high, (d,), float32)``: theta_hat. Actions outside the box are clipped
    (``info["clipped"]``); anything but d finite real numbers raises ``ValueError``
    (``check_action``).

    ## Observation Space

    ``Box(-1, 1, (1,), float32)``, always ``[0.0]``: a bandit has no state.

    ## Rewards

    ``-J``, ``J = int_0^tf z^T W z dt`` (W = ``spec.cost_weight``), or, with
    ``spec.noise_std > 0``, the trapezoid sum of the noisy sampled errors' weighted squares
    (``info["J_noiseless"]`` keeps the exact J). A trial whose error leaves
    ``|z_j| <= divergence_threshold`` (or that exhausts ``max_steps``) stops and returns
    ``-divergence_penalty`` with ``info["diverged"] = True``; rewards are never NaN.

    ## Starting State

    On the reference at rest (z = 0). The measurement noise is the only randomness; each step
    draws its noise seed from ``self.np_random`` (seeded by ``reset(seed=...)``).

    The truth: ``spec.true_theta`` for every trial, unless ``spec.truth_schedule`` changes it
    from trial to trial (trials counted from the last seeded ``reset``; random schedules use
    ``drift.truth_rng(seed)``), or ``reset(options={"true_theta": theta})`` (also spelt
    ``"true_delta"``) replaces it (the schedule's base) from then on.
    With ``spec.adaptation`` (the X-swapping identifier), the least-squares gain Gamma is the
    identifier's memory: it carries from step to step, across ``reset()``, and restarts only at
    ``reset(seed=...)`` with a seed (a new experiment). The estimate itself starts each trial at
    the action (``agents.OnlineIdentifier`` passes ``info["theta_final"]`` back).

    ## Episode End

    ``terminated = True`` after the single step; never truncated.

    ## Info

    With ``spec.input_limit``: ``saturated_fraction``, the fraction of the trial with some input
    at its limit. ``J``, ``theta_hat`` (d,) (the estimate applied, after clipping), ``clipped``, ``diverged``,
    ``status`` ("ok", "diverged" or "max_steps"), ``max_abs_e`` and ``final_e`` (m,): the output
    errors y_i - y_i,d; ``max_abs_z`` and ``final_z`` (n,): all errors z; ``n_steps``; with noise
    ``J_noiseless``; with ``record_trajectory=True`` or ``render_mode="rgb_array"``,
    ``trajectory``: ``t`` (T,) s, ``xi``, ``xi_ref`` (T, n), ``y``, ``y_ref`` (T, m), ``u``
    (T, m), ``cost`` (T,). With ``spec.adaptation`` or ``spec.model_error``: ``theta_final`` (d,)
    and ``estimates`` (``t`` (T,), ``theta_hat`` (T, d)): the identifier's estimate at the end and at
    every step of the trial; a recorded trajectory adds ``filtered_lhs`` and ``filtered_regressor``.

    ## Arguments

    - ``spec``: an ``ISSBanditSpec``.
    - ``render_mode``: None or ``"rgb_array"`` (a plot of the last trial: every output and its
      reference, and its derivative or, for relative degree 1, the control).
    - ``record_trajectory``: put the time series in ``info``.

    ## Public surface for vector envs and reporting

    ``check_action``/``check_actions`` (validation and clipping), ``batch_info`` (the info
    arrays of a batch of trials), ``iss_spec`` and ``simulator``; ``true_parameters`` and
    ``true_E`` are the plant's truth, for the simulator and for reporting (estimate errors),
    never for a learner (``agents.run`` hands learners only the action space and rewards).

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, spec: ISSBanditSpec, render_mode: str | None = None, record_trajectory: bool = False):
        if not isinstance(spec, ISSBanditSpec):
            raise ValueError(f"spec must be an ISSBanditSpec, got {type(spec).__name__}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        if not isinstance(record_trajectory, (bool, np.bool_)):
            raise ValueError(f"record_trajectory must be True or False, got {record_trajectory!r}")
        self.iss_spec = spec
        self._true_E = spec.E(spec.true_theta)  # the spec is frozen: once, not every trial
        self._truth = spec.true_theta.copy()
        self._base_truth = self._truth
        self._trial = 0
        self._truth_rng = None
        self.design = spec.design()
        self.simulator = spec.simulator(self.design)
        self.render_mode = render_mode
        self.record_trajectory = bool(record_trajectory)
        d = spec.n_parameters
        self.action_space = spaces.Box(spec.low.astype(np.float32), spec.high.astype(np.float32), (d,), np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self._last: tuple[TrialResult, np.ndarray] | None = None
        self._gamma: np.ndarray | None = None  # the least-squares identifier's gain, carried step to step

    # -- the spec's options, read where the old flat environment kept them ----------------------
    @property
    def divergence_penalty(self) -> float:
        return self.iss_spec.divergence_penalty

    @property
    def noise_std(self) -> float:
        return self.iss_spec.noise_std

    @property
    def measurement_rate(self) -> float:
        return self.iss_spec.measurement_rate

    @property
    def true_parameters(self) -> np.ndarray:
        """The plant's true theta (d,) (of the last trial, or the next when none ran since the truth
        was set), a copy. For the plant and for reporting only: not for learners."""
        return self._truth.copy()

    @property
    def true_E(self) -> np.ndarray:
        """The plant's E (m, p), a copy, for the simulator and reporting only."""
        return self._true_E.copy()

    # -- Gymnasium API ---------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._last = None
        self.reset_truth(seed, options)
        if seed is not None:  # a new experiment: the identifier's least-squares gain restarts (not between trials)
            self._gamma = None
        return np.zeros(1, dtype=np.float32), {}

    def reset_truth(self, seed: int | None, options: dict | None) -> None:
        """The truth's part of ``reset``: a seed restarts the schedule (trial 0, a new generator);
        ``options["true_theta"]`` (or ``"true_delta"``, d numbers) sets the truth."""
        if seed is not None or self._truth_rng is None:
            self._trial, self._truth_rng = 0, truth_rng(seed)
            self._truth = self._base_truth = self.iss_spec.true_theta.copy()
        if options:
            if not isinstance(options, dict):
                raise ValueError(f"options must be a dict, got {options!r}")
            keys = [k for k in ("true_theta", "true_delta") if k in options]
            if len(keys) > 1:
                raise ValueError("options may set true_theta or true_delta, not both")
            if keys:
                d = self.iss_spec.n_parameters
                theta = check_array(keys[0], options[keys[0]], (d,), " (one per parameter)")
                self._truth = self._base_truth = theta
        self._true_E = self.iss_spec.E(self._truth)

    def next_truth(self) -> None:
        """Advance the schedule (if any) to the coming trial's truth."""
        schedule = self.iss_spec.truth_schedule
        if schedule is not None:
            low, high = self.action_space.low.astype(np.float64), self.action_space.high.astype(np.float64)
            self._truth = np.asarray(schedule.truth(self._trial, self._base_truth, self._truth, self._truth_rng,
                                                    low, high), dtype=np.float64)
            self._true_E = self.iss_spec.E(self._truth)
        self._trial += 1

    def step(self, action):
        self.check_action(action)  # a refused action does not advance the schedule
        if self._truth_rng is None:
            self.reset_truth(None, None)
        self.next_truth()
        info = self.simulate(action, record=self.record_trajectory or self.render_mode == "rgb_array")
        return np.zeros(1, dtype=np.float32), -info["J"], True, False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .rendering import render_trial

        if self._last is None:
            return render_trial(None, self.iss_spec, "no trial yet: call step() first")
        result, theta = self._last
        names = self.iss_spec.parameter_names
        est = ", ".join(f"{k} = {v:.4g}" for k, v in zip(names, theta))
        J = self.divergence_penalty if result.status != "ok" else result.J
        title = f"{est}   J = {J:.4g}" + ("   DIVERGED" if result.status != "ok" else "")
        return render_trial(result.trajectory, self.iss_spec, title)

    # -- trials ----------------------------------------------------------------------------------
    def simulate(self, theta_hat, record: bool = False) -> dict[str, Any]:
        """Run one trial with the estimate ``theta_hat`` (d,) and return the step's ``info``.

        The same validation and clipping as ``step``; counts as no step. ``record=True`` adds the
        ``trajectory`` time series.
        """
        theta, clipped = self.check_action(theta_hat)
        noise_seed = int(self.np_random.integers(2**32)) if self.noise_std > 0 else 0
        if self.iss_spec.adaptation is not None or self.iss_spec.model_error is not None:
            return self._simulate_adaptive(theta, clipped, record, noise_seed)
        result = self.simulator.run(self._true_E, self.iss_spec.E(theta), record=record, noise_std=self.noise_std,
                                    measurement_rate=self.measurement_rate, noise_seed=noise_seed)
        self._last = (result, theta)
        return self._info(result, theta, clipped)

    def _simulate_adaptive(self, theta: np.ndarray, clipped: bool, record: bool, noise_seed: int) -> dict[str, Any]:
        """A trial with the X-swapping identifier and/or model error (``TrialSimulator.run_adaptive``).

        The info gains ``theta_final`` (d,), the identifier's estimate at the end of the trial (the
        next trial's starting point for an online identifier), and ``estimates``: ``t`` (T,) s and
        ``theta_hat`` (T, d) at every step; a recorded ``trajectory`` also carries the filtered
        signals ``filtered_lhs`` (T, m) = x - Omega_0 and ``filtered_regressor`` (T, m, d) = Omega^T.
        """
        spec = self.iss_spec
        out = self.simulator.run_adaptive(self._true_E, spec.basis, spec.low, spec.high, theta, spec.adaptation,
                                          gamma0=self._gamma, model_error=spec.model_error, record=record,
                                          noise_std=self.noise_std, measurement_rate=self.measurement_rate,
                                          noise_seed=noise_seed)
        if spec.adaptation is not None and spec.adaptation.law == "least_squares" and out.trial.status == "ok":
            self._gamma = out.gamma_final
        self._last = (out.trial, theta)
        info = self._info(out.trial, theta, clipped)
        info["theta_final"] = out.theta_final
        info["estimates"] = {"t": out.t, "theta_hat": out.theta_hat}
        if record and out.filtered_lhs is not None:
            info["trajectory"]["filtered_lhs"] = out.filtered_lhs
            info["trajectory"]["filtered_regressor"] = out.filtered_regressor
        return info

    def check_action(self, action) -> tuple[np.ndarray, bool]:
        """``action`` validated and clipped to the box: (theta (d,) float64, whether it was clipped).

        Raises:
            ValueError: not d finite real numbers (bool, complex, strings, dates are refused).
        """
        d = self.iss_spec.n_parameters
        try:
            a = real_array("action", action)
        except ValueError as exc:
            raise ValueError(f"action must be an array of {d} numbers ({exc})") from None
        if a.shape != (d,):
            raise ValueError(f"action must have shape ({d},) = ({', '.join(self.iss_spec.parameter_names)}), "
                             f"got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        clipped = np.clip(a, self.action_space.low, self.action_space.high)
        return clipped, bool(np.any(clipped != a))

    def check_actions(self, actions, num_envs: int) -> tuple[np.ndarray, np.ndarray]:
        """A batch (num_envs, d) validated and clipped: (thetas (B, d), clipped (B,) bool).

        Raises:
            ValueError: the wrong shape, or a row that ``check_action`` refuses (named "env i").
        """
        d = self.iss_spec.n_parameters
        a = real_array("actions", actions)
        if a.shape != (num_envs, d):
            raise ValueError(f"actions must have shape ({num_envs}, {d}), got {a.shape}")
        bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
        if bad.size:
            raise ValueError(f"env {bad[0]}: action must be finite, got {a[bad[0]].tolist()}")
        clipped = np.clip(a, self.action_space.low, self.action_space.high)
        return clipped, np.any(clipped != a, axis=1)

    def batch_info(self, result: BatchResult, thetas: np.ndarray, clipped: np.ndarray) -> tuple[dict, dict]:
        """Step infos of B trials as arrays with a leading axis B, and which envs have each key.

        ``result`` has the fields of ``BatchResult`` (arrays over B); ``thetas`` (B, d) and
        ``clipped`` (B,) come from ``check_action(s)``. Used by the single and the vector env.
        """
        diverged = np.asarray(result.status) != "ok"
        J = result.J if result.J_measured is None else result.J_measured
        err, fin = np.asarray(result.max_abs_error), np.asarray(result.final_error)
        out = self.design.offsets
        info = {
            "J": np.where(diverged, self.divergence_penalty, J).astype(np.float64),
            "theta_hat": np.asarray(thetas, dtype=np.float64),
            "clipped": np.asarray(clipped, dtype=bool),
            "diverged": diverged,
            "status": np.asarray(result.status, dtype=object),
            "max_abs_e": err[:, out],
            "final_e": fin[:, out],
            "max_abs_z": err.copy(),
            "final_z": fin.copy(),
            "n_steps": np.asarray(result.n_steps, dtype=np.int64),
        }
        if result.saturated_fraction is not None:
            info["saturated_fraction"] = np.asarray(result.saturated_fraction, dtype=np.float64)
        present = {key: np.ones(len(diverged), dtype=bool) for key in info}
        if result.J_measured is not None:
            info["J_noiseless"] = np.where(diverged, 0.0, result.J).astype(np.float64)
            present["J_noiseless"] = ~diverged
        return info, present

    def trajectory_info(self, trajectory: Trajectory) -> dict[str, np.ndarray]:
        """The ``info["trajectory"]`` dict of one recorded trial."""
        out = self.design.offsets
        return {"t": trajectory.t, "xi": trajectory.xi, "xi_ref": trajectory.xi_ref, "y": trajectory.xi[:, out],
                "y_ref": trajectory.xi_ref[:, out], "u": trajectory.u, "cost": trajectory.cost}

    def _info(self, result: TrialResult, theta: np.ndarray, clipped: bool) -> dict[str, Any]:
        batch = BatchResult(J=np.array([result.J]), status=np.array([result.status]),
                            n_steps=np.array([result.n_steps]), max_abs_error=result.max_abs_error[None, :],
                            final_error=result.final_error[None, :],
                            J_measured=None if result.J_measured is None else np.array([result.J_measured]),
                            saturated_fraction=(None if result.saturated_fraction is None
                                                else np.array([result.saturated_fraction])))
        arrays, present = self.batch_info(batch, theta[None, :], np.array([clipped]))
        info: dict[str, Any] = {key: (v[0].copy() if v.ndim > 1 else v[0] if v.dtype == object else v[0].item())
                                for key, v in arrays.items() if present[key][0]}
        if result.trajectory is not None:
            info["trajectory"] = self.trajectory_info(result.trajectory)
        return info
