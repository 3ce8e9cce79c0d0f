"""A Stable-Baselines3 ``VecEnv`` over the batched simulator (needs stable-baselines3).

SB3 cannot consume a Gymnasium ``VectorEnv``; this adapter gives it N environments stepped in
one compiled pass, without subprocesses::

    from iac_gym.envs.sb3_vec import TwoLinkISSSB3VecEnv
    model = stable_baselines3.PPO("MlpPolicy", TwoLinkISSSB3VecEnv(num_envs=8), n_steps=16)
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from .vector import TwoLinkISSVectorEnv


class TwoLinkISSSB3VecEnv(VecEnv):
    """``num_envs`` TwoLinkISS-v0 trials per step for SB3; kwargs as for ``TwoLinkISSEnv``.

    Every step ends every episode (one-step bandit): ``dones`` are all True, each info carries
    ``terminal_observation`` and the single environment's step info (J, delta_hat, ...).
    """

    def __init__(self, num_envs: int, seed: int | None = None, **kwargs):
        self.vec = TwoLinkISSVectorEnv(num_envs, **kwargs)
        super().__init__(num_envs, self.vec.single_observation_space, self.vec.single_action_space)
        self._seed = seed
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
        per_env = [{key: final[key][i] for key in final if not key.startswith("_")} for i in range(self.num_envs)]
        for info in per_env:
            info["terminal_observation"] = np.zeros(1, dtype=np.float32)
            info["TimeLimit.truncated"] = False
        return obs, rewards.astype(np.float32), terminated | truncated, per_env

    def seed(self, seed: int | None = None):
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def close(self):
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.vec.env, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        setattr(self.vec.env, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return [getattr(self.vec.env, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]
