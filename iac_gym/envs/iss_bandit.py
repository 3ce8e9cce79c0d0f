"""``ISSBanditEnv``: one learning iteration of the paper's ISS adaptive controller, for any spec."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .. import deprecations
from ..engine.results import TrialResult
from ..validate import check_array
from .core import TrialCore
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
    (``info["clipped"]``); anything but d finite real numbers raises ``ValueError``.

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
    ``drift.truth_rng(seed)``), or ``reset(options={"true_theta": theta})`` replaces it (the
    schedule's base) from then on.
    With ``spec.adaptation`` (the X-swapping identifier), the least-squares gain Gamma is the
    identifier's memory: it carries from step to step, across ``reset()``, and restarts only at
    ``reset(seed=...)`` with a seed (a new experiment). The estimate itself starts each trial at
    the action (``agents.OnlineIdentifier`` passes ``info["theta_final"]`` back).

    ## Episode End

    ``terminated = True`` after the single step; never truncated.

    ## Info

    With ``spec.input_limit``: ``saturated_fraction``, the fraction of the trial with some input
    at its limit. ``J``, ``theta_hat`` (d,) (the estimate applied, after clipping), ``clipped``, ``diverged``,
    ``status`` ("ok" or why the trial stopped: a name of ``iac_gym.simulate.STATUS_NAMES``, e.g.
    "diverged", "max_steps", "time_limit"), ``max_abs_e`` and ``final_e`` (m,): the output
    errors y_i - y_i,d; ``max_abs_z`` and ``final_z`` (n,): all errors z; ``n_steps``; with noise
    ``J_noiseless``; with ``record_trajectory=True`` or ``render_mode="rgb_array"``,
    ``trajectory``: ``t`` (T,) s, ``xi``, ``xi_ref`` (T, n), ``y``, ``y_ref`` (T, m), ``u``
    (T, m), ``cost`` (T,). With ``spec.adaptation`` or ``spec.model_error``: ``theta_final`` (d,),
    the identifier's estimate at the end of the trial, and, when recorded, ``estimates`` (``t``
    (T,), ``theta_hat`` (T, d)), the estimate at every step, with ``filtered_lhs`` and
    ``filtered_regressor`` in the trajectory. An unrecorded trial keeps nothing of its steps.

    ## Arguments

    - ``spec``: an ``ISSBanditSpec``.
    - ``render_mode``: None or ``"rgb_array"`` (a plot of the last trial: every output and its
      reference, and its derivative or, for relative degree 1, the control).
    - ``record_trajectory``: put the time series in ``info``.

    ## Reporting

    ``true_theta`` is the plant's truth, for reporting (estimate errors) only, never for a
    learner (``agents.run`` hands learners only the action space and rewards). ``core`` is the
    ``TrialCore`` that runs the trials and builds the infos (shared with the vector env);
    ``iss_spec`` the spec.

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}
    info_views: dict = {}
    """A preset's extra info keys (see ``core.Views``)."""
    trajectory_views: dict = {}
    """A preset's extra ``info["trajectory"]`` keys."""

    def __init__(self, spec: ISSBanditSpec, render_mode: str | None = None, record_trajectory: bool = False):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        if not isinstance(record_trajectory, (bool, np.bool_)):
            raise ValueError(f"record_trajectory must be True or False, got {record_trajectory!r}")
        self.core = TrialCore(spec, self.info_views, self.trajectory_views)
        if record_trajectory or render_mode is not None:  # every trial records: its room, up front
            self.core.trials.check_record(self.core.trials.vector_size(self.core.adaptation))
        self.iss_spec = spec
        self._true_E = spec.E(spec.true_theta)  # the spec is frozen: once, not every trial
        self._truth = spec.true_theta.copy()
        self._base_truth = self._truth
        self._trial = 0
        self._truth_rng = None
        self.render_mode = render_mode
        self.record_trajectory = bool(record_trajectory)
        self.action_space = self.core.action_space
        self.observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self._last: tuple[TrialResult, np.ndarray] | None = None
        self._gamma: np.ndarray | None = None  # the least-squares identifier's gain, carried step to step

    @classmethod
    def build_spec(cls, spec: ISSBanditSpec) -> ISSBanditSpec:
        """The spec of this environment's arguments (a preset builds it from its own; the vector
        env calls this with the same keyword arguments)."""
        return spec

    @property
    def true_theta(self) -> np.ndarray:
        """The plant's true theta (d,) (of the last trial, or the next when none ran since the truth
        was set), a copy. For the plant and for reporting only: not for learners."""
        return self._truth.copy()

    true_parameters = deprecations.old_property("true_parameters", "true_theta")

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
        ``options["true_theta"]`` (d numbers) sets the truth."""
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict, got {options!r}")
        if seed is not None or self._truth_rng is None:
            self._trial, self._truth_rng = 0, truth_rng(seed)
            self._truth = self._base_truth = self.iss_spec.true_theta.copy()
        if options:
            options = deprecations.renamed(options, deprecations.RESET_OPTIONS, "reset option")
            if "true_theta" in options:
                d = self.iss_spec.n_parameters
                theta = check_array("true_theta", options["true_theta"], (d,), " (one per parameter)")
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
        theta, clipped = self.core.action(action)  # a refused action does not advance the schedule
        if self._truth_rng is None:
            self.reset_truth(None, None)
        self.next_truth()
        info = self._trial_info(theta, clipped, self.record_trajectory or self.render_mode == "rgb_array")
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
        J = self.iss_spec.divergence_penalty if result.status != "ok" else result.J
        title = f"{est}   J = {J:.4g}" + ("   DIVERGED" if result.status != "ok" else "")
        return render_trial(result.trajectory, self.iss_spec, title)

    # -- trials ----------------------------------------------------------------------------------
    def simulate(self, theta_hat, record: bool = False) -> dict[str, Any]:
        """Run one trial with the estimate ``theta_hat`` (d,) and return the step's ``info``.

        The same validation and clipping as ``step``; counts as no step. ``record=True`` adds the
        ``trajectory`` time series.
        """
        theta, clipped = self.core.action(theta_hat)
        return self._trial_info(theta, clipped, bool(record))

    def _trial_info(self, theta: np.ndarray, clipped: bool, record: bool) -> dict[str, Any]:
        """One trial of the checked estimate at the current truth; its info. With an identifier,
        the info has ``theta_final`` (d,) (the next trial's start for an online identifier) and
        when recorded ``estimates`` (``t`` (T,) s, ``theta_hat`` (T, d)); a recorded ``trajectory`` has the
        filtered signals ``filtered_lhs`` (T, m) = x - Omega_0 and ``filtered_regressor``
        (T, m, d) = Omega^T. The least-squares gain carries to the next trial when this one is ok."""
        result = self.core.run(theta, self._true_E, self.core.noise_seed(self.np_random), self._gamma, record)
        if self.core.carries_gain and result.status == "ok":
            self._gamma = result.gamma_final
        self._last = (result, theta)
        return self.core.info(result, theta, clipped)
