"""Natively batched vector environments over ``TrialSimulator.run_batch``."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .two_link_iss import TwoLinkISSEnv


class TwoLinkISSVectorEnv(VectorEnv):
    """``num_envs`` copies of ``TwoLinkISS-v0`` stepped in one compiled, parallel pass.

    ``gym.make_vec("TwoLinkISS-v0", num_envs=N, **kwargs)`` returns this class: every step runs
    the N trials of ``actions`` (N, 2) together on all cores. It behaves exactly like
    ``SyncVectorEnv`` with ``autoreset_mode=SAME_STEP`` over N ``TwoLinkISS-v0`` (tested
    trial for trial): rewards -J, all episodes terminate every step and are reset in the same
    step, the per-env step infos (J, delta_hat, diverged, ...) are in ``infos["final_info"]``
    with their ``_key`` masks, ``reset(seed=s)`` seeds env i with ``s + i``. Time series are not
    recorded (memory is O(N)); rendering is not supported: use the single environment.

    Args: ``num_envs`` and the keyword arguments of ``TwoLinkISSEnv``.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int, render_mode: str | None = None, **kwargs):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError("the vector environment does not render; use TwoLinkISS-v0 with render_mode='rgb_array'")
        if kwargs.get("record_trajectory"):
            raise ValueError("the vector environment records no time series; use TwoLinkISSEnv.simulate(record=True)")
        self.env = TwoLinkISSEnv(**kwargs)  # configuration, validation and info layout of one env
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.single_action_space = self.env.action_space
        self.single_observation_space = self.env.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]

    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, (int, np.integer)) else list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset needs one seed per env ({self.num_envs}), got {len(seeds)}")
            self._rngs = [seeding.np_random(None if s is None else int(s))[0] for s in seeds]
        return np.zeros((self.num_envs, 1), dtype=np.float32), {}

    def step(self, actions):
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {actions.shape}")
        checked = []
        for i, a in enumerate(actions):
            try:
                checked.append(self.env._check_action(a))
            except ValueError as exc:
                raise ValueError(f"env {i}: {exc}") from None
        deltas = np.array([d for d, _ in checked])
        E_hats = np.zeros((self.num_envs, 2, 2))
        E_hats[:, 0, :] = deltas
        env = self.env
        seeds = ([int(r.integers(2**32)) for r in self._rngs] if env.noise_std > 0 else None)
        batch = env.simulator.run_batch(env._E_true(), E_hats, noise_std=env.noise_std,
                                        measurement_rate=env.measurement_rate, noise_seeds=seeds)
        arrays, present = env._batch_info(batch, deltas, np.array([c for _, c in checked]))
        # The layout SyncVectorEnv(SAME_STEP) builds with _add_info, built at once.
        final_info: dict[str, Any] = {}
        for key, value in arrays.items():
            final_info[key] = value
            final_info["_" + key] = present[key]
        final_obs = np.empty(self.num_envs, dtype=object)
        for i in range(self.num_envs):
            final_obs[i] = np.zeros(1, dtype=np.float32)
        everyone = np.ones(self.num_envs, dtype=bool)
        infos = {"final_obs": final_obs, "_final_obs": everyone, "final_info": final_info, "_final_info": everyone}
        rewards = -arrays["J"]
        return (np.zeros((self.num_envs, 1), dtype=np.float32), rewards, np.ones(self.num_envs, dtype=bool),
                np.zeros(self.num_envs, dtype=bool), infos)
