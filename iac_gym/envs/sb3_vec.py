"""A Stable-Baselines3 ``VecEnv`` over the batched simulator (needs stable-baselines3).

SB3 cannot consume a Gymnasium ``VectorEnv``; this adapter gives it N environments of any
registered id stepped in one compiled pass, without subprocesses::

    from iac_gym.envs.sb3_vec import ISSBanditSB3VecEnv
    venv = ISSBanditSB3VecEnv(num_envs=8, env_id="TwoLinkISSFull-v0")
    model = stable_baselines3.PPO("MlpPolicy", venv, n_steps=16)
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

import iac_gym

from ..validate import check_rng_seed
from .vector import ISSBanditVectorEnv


class ISSBanditSB3VecEnv(VecEnv):
    """``num_envs`` trials of the registered ``env_id`` per step for SB3; kwargs as for its env.

    Without ``env_id`` and with ``spec=`` among the kwargs, the trials are those of
    ``ISSBanditEnv(spec)`` (a spec of your own).

    Every step ends every episode (one-step bandit): ``dones`` are all True, each info carries
    ``terminal_observation`` and the single environment's step info (J, the estimate, ...). The
    rewards are float32, as SB3 stores them: a reward below float32's range is clipped to its
    lowest finite value (the info's J is exact).
    """

    env_id = "TwoLinkISS-v0"

    def __init__(self, num_envs: int, env_id: str | None = None, seed: int | None = None, **kwargs):
        self._seed = check_rng_seed("seed", seed)
        if env_id is None and "spec" in kwargs:
            self.env_id, self.vec = None, ISSBanditVectorEnv(num_envs, **kwargs)
        else:
            self.env_id = self.env_id if env_id is None else env_id
            if not isinstance(self.env_id, str) or self.env_id not in iac_gym.ENV_IDS:
                raise ValueError(f"env_id must be one of {', '.join(iac_gym.ENV_IDS)}, got {self.env_id!r}")
            self.vec = gym.make_vec(self.env_id, num_envs=num_envs, **kwargs)
        if not isinstance(self.vec, ISSBanditVectorEnv):
            raise ValueError(f"{self.env_id!r} is not an iac_gym environment with a batched vector env")
        super().__init__(self.vec.num_envs, self.vec.single_observation_space, self.vec.single_action_space)
        self._actions = None

    def reset(self):
        obs, _ = self.vec.reset(seed=self._seed)
        self._seed = None  # seed once, like SB3's own VecEnvs
        return obs

    def step_async(self, actions):
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, rewards, terminated, truncated, infos = self.vec.step(self._actions)
        final = infos["final_info"]
        per_env = [{key: final[key][i] for key in final if not key.startswith("_") and final["_" + key][i]}
                   for i in range(self.num_envs)]
        for info in per_env:
            info["terminal_observation"] = np.zeros(1, dtype=np.float32)
            info["TimeLimit.truncated"] = False
        rewards = np.maximum(rewards, np.finfo(np.float32).min).astype(np.float32)
        return obs, rewards, terminated | truncated, per_env

    def seed(self, seed: int | None = None):
        self._seed = check_rng_seed("seed", seed)
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def close(self):
        pass

    def get_attr(self, attr_name, indices=None):
        """The vector env's attribute (its envs share one configuration), once per index."""
        return [getattr(self.vec, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        setattr(self.vec, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return [getattr(self.vec, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]


class TwoLinkISSSB3VecEnv(ISSBanditSB3VecEnv):
    """``ISSBanditSB3VecEnv`` of ``TwoLinkISS-v0`` (kwargs as for ``TwoLinkISSEnv``)."""

    def __init__(self, num_envs: int, seed: int | None = None, **kwargs):
        super().__init__(num_envs, env_id="TwoLinkISS-v0", seed=seed, **kwargs)
