"""Natively batched vector environments over a ``TrialCore``, for every spec."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .. import deprecations
from ..validate import check_integer, check_rng_seed
from .core import MAX_NUM_ENVS, TrialCore
from .iss_bandit import ISSBanditEnv


class ISSBanditVectorEnv(VectorEnv):
    """``num_envs`` copies of an ISS bandit env stepped in one compiled, parallel pass.

    ``gym.make_vec(ID, num_envs=N, **kwargs)`` returns the id's subclass of this class (its
    ``env_class`` is the single environment, whose ``build_spec(**kwargs)`` gives the
    configuration and whose views name the infos; both environments run their trials through
    one ``TrialCore``): every step runs the N trials of ``actions`` (N, d) together on all cores.
    It behaves exactly like ``SyncVectorEnv`` with ``autoreset_mode=SAME_STEP`` over N single
    envs (tested trial for trial): rewards -J, all episodes terminate every step and are reset in
    the same step, the per-env step infos are in ``infos["final_info"]`` with their ``_key``
    masks, ``reset(seed=s)`` seeds env i with ``s + i`` (or takes a list of N seeds).

    With ``adaptation=`` (the X-swapping identifier) each env has its own least-squares gain,
    carried from step to step and restarted by ``reset(seed=...)``, as in the single env, and the
    infos have ``theta_final`` (N, d); with ``model_error=`` the plant differs from the model.
    Time series (``trajectory``, ``estimates``) are not recorded (memory is O(N)); rendering is
    not supported: use the single environment. The truth is the spec's for every trial (a
    ``truth_schedule`` orders trials in time: use the single environment).

    Args: ``num_envs`` (an integer in [1, ``MAX_NUM_ENVS``] = [1, 4096]) and the keyword arguments of ``env_class``
    (``ISSBanditVectorEnv(N, spec=...)`` for a spec of your own).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}
    env_class: type = ISSBanditEnv

    def __init__(self, num_envs: int, render_mode: str | None = None, **kwargs):
        num_envs = check_integer("num_envs", num_envs, 1, MAX_NUM_ENVS, integral_floats=False)
        if render_mode is not None:
            raise ValueError("the vector environment does not render; use the single environment with "
                             "render_mode='rgb_array'")
        if kwargs.pop("record_trajectory", False):
            raise ValueError("the vector environment records no time series; use the single environment's "
                             "simulate(theta, record=True)")
        spec = self.env_class.build_spec(**kwargs)
        if spec.truth_schedule is not None:
            raise ValueError("the vector environment runs its trials at one truth; a truth_schedule orders "
                             "trials in time: use the single environment")
        self.core = TrialCore(spec, self.env_class.info_views, self.env_class.trajectory_views)
        self.iss_spec = spec
        self._true_E = spec.E(spec.true_theta)
        self.num_envs = num_envs
        self.render_mode = None
        self.single_action_space = self.core.action_space
        self.single_observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._gammas: np.ndarray | None = None  # (N, d, d): each env's least-squares gain

    @property
    def true_theta(self) -> np.ndarray:
        """The plant's true theta (d,), a copy: for reporting only, never for learners."""
        return self.iss_spec.true_theta.copy()

    true_parameters = deprecations.old_property("true_parameters", "true_theta")

    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        if seed is not None:
            if isinstance(seed, (list, tuple, np.ndarray)):
                seeds = [check_rng_seed("each seed", s) for s in seed]
                if len(seeds) != self.num_envs:
                    raise ValueError(f"reset needs one seed per env ({self.num_envs}), got {len(seeds)} seeds")
            else:
                first = check_rng_seed("seed", seed)
                seeds = [first + i for i in range(self.num_envs)]
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
            self._gammas = None  # a new experiment, as in the single env
        return np.zeros((self.num_envs, 1), dtype=np.float32), {}

    def step(self, actions):
        core = self.core
        thetas, clipped = core.actions(actions, self.num_envs)
        seeds = [core.noise_seed(r) for r in self._rngs]
        result = core.run(thetas, self._true_E, seeds, self._gammas)
        if core.carries_gain:
            ok = result.status == "ok"
            gammas = self._gammas if self._gammas is not None else np.broadcast_to(core.adaptation.gain,
                                                                                   result.gamma_final.shape)
            self._gammas = np.where(ok[:, None, None], result.gamma_final, gammas)
        arrays, present = core.infos(result, thetas, clipped)
        # The layout SyncVectorEnv(SAME_STEP) builds with _add_info, built at once.
        final_info: dict[str, Any] = deprecations.StepInfo()
        for key, value in arrays.items():
            final_info[key] = value
            final_info["_" + key] = present[key]
        final_obs = np.empty(self.num_envs, dtype=object)
        for i in range(self.num_envs):
            final_obs[i] = np.zeros(1, dtype=np.float32)
        everyone = np.ones(self.num_envs, dtype=bool)
        infos = {"final_obs": final_obs, "_final_obs": everyone, "final_info": final_info, "_final_info": everyone}
        return (np.zeros((self.num_envs, 1), dtype=np.float32), -arrays["J"], np.ones(self.num_envs, dtype=bool),
                np.zeros(self.num_envs, dtype=bool), infos)
