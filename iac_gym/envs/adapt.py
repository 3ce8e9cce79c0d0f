"""``ISSAdaptEnv``: an episodic adaptation task, K trials on one system whose truth is drawn at reset.

The bandit envs ask a learner to find one system's parameters over many episodes; here an episode
is K trials (``n_trials``) of one plant whose true theta is drawn uniformly from a box at every
``reset``, so a policy that remembers (a recurrent one, or one fed a stack of past observations)
can learn to adapt within a few trials across the distribution of truths, as in RL^2-style
meta-learning. Each step is one trial of the bandit env's simulation.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from .. import deprecations
from ..validate import check_integer, check_positive_finite
from .core import MAX_NUM_ENVS
from .drift import RandomDraw
from .iss_bandit import ISSBanditEnv
from .spec import ISSBanditSpec


def summary_size(m: int, d: int) -> int:
    """Length of the observation: J, max |e_i| and final e_i per output, theta_hat, diverged, k / K."""
    return 1 + 2 * m + d + 2


class ISSAdaptEnv(gym.Env):
    """K trials of one ISS closed loop whose true theta is drawn at ``reset``; reward -J per trial.

    ## Description

    The trial of ``ISSBanditEnv(spec)`` (the paper's ISS controller with the estimate
    ``E_hat = E(theta_hat)``), repeated ``n_trials`` times on one plant. At ``reset`` the plant's
    theta is drawn uniformly from ``truth_draw``'s box (default: the action box) with
    ``self.np_random``, or set with ``reset(options={"true_theta": ...})``. The policy sees only
    a summary of its last trial, so it must infer the truth from the costs and errors its
    estimates produce.

    ## Action Space

    The bandit env's: ``Box(spec.low, spec.high, (d,), float32)``, theta_hat (clipped to it).

    ## Observation Space

    ``Box(-1, 1, (1 + 2m + d + 2,), float32)``: a fixed-size summary of the last trial,
    ``[log10(J) / 6, tanh(max_abs_e / error_scale) (m), tanh(final_e / error_scale) (m),
    theta_hat (d) rescaled to [-1, 1], diverged (0 or 1), k / K]`` (k trials done; every entry
    clipped to [-1, 1], so J is resolved from 1e-6 to 1e6). At ``reset`` all zeros (no trial yet).

    ## Rewards

    ``-J`` of each trial (the bandit env's reward, ``-divergence_penalty`` for a diverged trial).

    ## Starting State

    z = 0 at every trial; the truth as above. Randomness: the truth draw and the measurement
    noise, both from ``reset(seed=...)``.

    ## Episode End

    ``terminated = True`` after ``n_trials`` steps; never truncated.

    ## Info

    The bandit env's step info, plus ``trial`` (0-based index within the episode). The truth is
    not in it (``true_theta`` is, for reporting only).

    ## Arguments

    - ``spec``: an ``ISSBanditSpec`` without ``truth_schedule``; or, for a preset (whose
      ``preset`` is a ``ConfiguredISSEnv``), None and the preset's keyword arguments instead.
    - ``n_trials``: K, trials per episode (integer >= 1, default 10).
    - ``truth_draw``: None (uniform over the action box) or an ``iac_gym.envs.drift.RandomDraw``
      whose ``low``, ``high`` (d,) bound the truth's uniform draw.
    - ``error_scale``: the output error (units of y) that maps to tanh(1) in the observation
      (> 0, default 0.1).

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": []}

    preset: type | None = None
    """A ``ConfiguredISSEnv`` whose keyword arguments configure the trial (a preset sets it)."""

    def __init__(self, spec: ISSBanditSpec | None = None, n_trials: int = 10, truth_draw: RandomDraw | None = None,
                 error_scale: float = 0.1, **arguments):
        arguments = deprecations.truth_draw_arguments(arguments, type(self).__name__, RandomDraw)
        truth_draw = arguments.pop("truth_draw", truth_draw)
        if spec is None and self.preset is not None:
            for name in ("render_mode", "record_trajectory", "truth_schedule"):
                if arguments.pop(name, None):
                    raise ValueError(f"{name} is not supported by the episodic env")
            spec = self.preset.build_spec(**arguments)
        elif arguments:
            raise ValueError(f"unknown arguments {sorted(arguments)}: the spec configures the trial")
        if not isinstance(spec, ISSBanditSpec):
            raise ValueError(f"spec must be an ISSBanditSpec, got {type(spec).__name__}")
        if spec.truth_schedule is not None:
            raise ValueError("the episodic env draws the truth at reset; a truth_schedule is not supported")
        if truth_draw is not None and not isinstance(truth_draw, RandomDraw):
            raise ValueError(f"truth_draw must be None or a RandomDraw(low, high), got {truth_draw!r}")
        self.iss_spec = spec
        self.trials = ISSBanditEnv(spec)
        self.n_trials = check_integer("n_trials", n_trials, 1, 10**6)
        self.error_scale = check_positive_finite("error_scale", error_scale)
        d, m = spec.n_parameters, spec.system.n_outputs
        self.truth_draw = RandomDraw() if truth_draw is None else truth_draw
        self.truth_draw.check(d, spec.low, spec.high)
        self.action_space = self.trials.action_space
        self.observation_space = spaces.Box(-1.0, 1.0, (summary_size(m, d),), np.float32)
        self.render_mode = None
        self._k = 0

    @property
    def true_theta(self) -> np.ndarray:
        """This episode's true theta (d,), for reporting only: never for the policy."""
        return self.trials.true_theta

    true_parameters = deprecations.old_property("true_parameters", "true_theta")

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict, got {options!r}")
        options = deprecations.renamed(options or {}, deprecations.RESET_OPTIONS, "reset option")
        if "true_theta" not in options:
            low, high = self.truth_draw.bounds(self.iss_spec.low, self.iss_spec.high)
            options["true_theta"] = self.np_random.uniform(low, high)
        self.trials.reset(seed=int(self.np_random.integers(2**32)), options=options)
        self._k = 0
        return np.zeros(self.observation_space.shape, dtype=np.float32), {}

    def step(self, action):
        info = self.trials.simulate(action)
        info["trial"] = self._k
        self._k += 1
        return self.summary(info), -float(info["J"]), self._k >= self.n_trials, False, info

    def summary(self, info: dict[str, Any]) -> np.ndarray:
        """The observation after a trial with step info ``info``."""
        spec = self.iss_spec
        theta = np.asarray(info["theta_hat"], dtype=np.float64)
        max_e, fin_e = np.atleast_1d(info["max_abs_e"]), np.atleast_1d(info["final_e"])
        scaled = 2.0 * (theta - spec.low) / (spec.high - spec.low) - 1.0
        log_J = np.log10(max(float(info["J"]), 1e-300)) / 6.0
        obs = np.concatenate([[log_J], np.tanh(max_e / self.error_scale), np.tanh(fin_e / self.error_scale), scaled,
                              [float(info["diverged"])], [self._k / self.n_trials]])
        return np.clip(obs, -1.0, 1.0).astype(np.float32)


class ISSAdaptVectorEnv(SyncVectorEnv):
    """``num_envs`` episodic envs stepped in turn, autoreset in the same step (SAME_STEP).

    The trials of an episode depend on each other (the policy's next estimate needs the last
    trial's summary) and the N envs have different truths, so the native batch of the bandit
    envs (one truth, N estimates) does not apply: this is ``SyncVectorEnv`` over N envs with
    ``reset(seed=s)`` seeding env i with ``s + i``; ``final_obs``/``final_info`` hold the ended
    episodes' last step.
    """

    env_class: type
    """The episodic env (a preset sets it)."""

    def __init__(self, num_envs: int, render_mode: str | None = None, **kwargs):
        if render_mode is not None:
            raise ValueError("the episodic env does not render")
        num_envs = check_integer("num_envs", num_envs, 1, MAX_NUM_ENVS, integral_floats=False)
        super().__init__([partial(self.env_class, **kwargs) for _ in range(num_envs)],
                         autoreset_mode=AutoresetMode.SAME_STEP)
