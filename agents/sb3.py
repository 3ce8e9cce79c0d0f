"""Stable-Baselines3 algorithms behind the ask/tell interface.

SB3 owns its training loop (``model.learn``), so it runs in a background thread on a proxy
environment whose ``step`` hands the action to ``ask()`` and waits for the reward from
``tell()``. The caller's loop decides how many trials happen: the trial budget is exact, however
SB3 groups its rollouts.
"""

from __future__ import annotations

import queue
import threading

import gymnasium as gym
import numpy as np

from .base import Agent

ALGOS = ("PPO", "A2C", "SAC", "TD3")


class _Closed(Exception):
    """Raised inside the training thread to end ``learn`` when the agent is closed."""


def _proxy_vec_env(d: int, n_envs: int, actions: queue.Queue, rewards: queue.Queue):
    """SB3 VecEnv of n_envs one-step bandits in SB3's normalised box [-1, 1]^d, stepped by the
    agent's caller: ``step_async`` hands the actions to ``ask``, ``step_wait`` waits for ``tell``."""
    from stable_baselines3.common.vec_env import VecEnv

    class ProxyVecEnv(VecEnv):
        def __init__(self):
            space = gym.spaces.Box(-1.0, 1.0, (d,), np.float32)
            super().__init__(n_envs, gym.spaces.Box(-1.0, 1.0, (1,), np.float32), space)

        def reset(self):
            return np.zeros((n_envs, 1), dtype=np.float32)

        def step_async(self, batch):
            actions.put(np.asarray(batch, dtype=np.float64).copy())

        def step_wait(self):
            r = rewards.get()
            if r is None:
                raise _Closed
            infos = [{"terminal_observation": np.zeros(1, dtype=np.float32), "TimeLimit.truncated": False}
                     for _ in range(n_envs)]
            return (np.zeros((n_envs, 1), dtype=np.float32), np.asarray(r, dtype=np.float32),
                    np.ones(n_envs, dtype=bool), infos)

        def close(self):
            pass

        def get_attr(self, attr_name, indices=None):
            return [None] * len(self._get_indices(indices))

        def set_attr(self, attr_name, value, indices=None):
            pass

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [None] * len(self._get_indices(indices))

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._get_indices(indices))

    return ProxyVecEnv()


def default_hyperparameters(algo: str) -> dict:
    """Settings that suit one-step episodes with a constant observation (see the README)."""
    if algo == "PPO":
        return dict(n_steps=64, batch_size=32, n_epochs=10, learning_rate=3e-3, gamma=0.0,
                    policy_kwargs=dict(log_std_init=-1.0))
    if algo == "A2C":
        return dict(n_steps=8, learning_rate=3e-3, gamma=0.0, policy_kwargs=dict(log_std_init=-1.0))
    if algo == "SAC":
        return dict(learning_starts=50, ent_coef=0.01, gamma=0.0, batch_size=64, train_freq=1)
    if algo == "TD3":
        return dict(learning_starts=50, gamma=0.0, batch_size=64, train_freq=1)
    raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")


class SB3Agent(Agent):
    """Trains a Stable-Baselines3 algorithm on the trials the caller runs.

    Args:
        action_space: Box of the estimates; SB3 acts in [-1, 1]^d, mapped linearly onto it.
        seed: SB3's seed (runs are identical for the same seed on CPU).
        algo: "PPO", "A2C", "SAC" or "TD3".
        hyperparameters: keyword arguments for the SB3 constructor, overriding
            ``default_hyperparameters(algo)``. Defaults for one-step episodes: ``gamma = 0``
            (nothing to bootstrap), short rollouts for PPO/A2C (64 and 8 steps) with an initial
            policy std of e^-1 (std 1 would put many actions on the box bounds), and 50 random
            warm-up trials with a small fixed entropy coefficient (0.01) for SAC (``"auto"``
            keeps it near the box centre) and TD3.
        torch_threads: torch intra-op threads (1: the networks are tiny, more threads only cost).
        n_envs: trials per SB3 step. With n_envs > 1 the agent is asked for batches,
            ``ask(n_envs)``, to run on a vector environment (e.g. ``gym.make_vec``, whose trials
            run together in one compiled pass); PPO/A2C rollouts then hold n_steps * n_envs trials.

    The ``estimate`` is the deterministic policy's action. Call ``close()`` (or use the agent
    as a context manager) to stop the training thread.
    """

    def __init__(self, action_space, seed: int | None = None, algo: str = "PPO",
                 hyperparameters: dict | None = None, torch_threads: int = 1, n_envs: int = 1):
        super().__init__(action_space, seed)
        self.algo, self.hyperparameters, self.torch_threads = algo, hyperparameters, torch_threads
        self.n_envs = n_envs

    def _setup(self) -> None:
        import stable_baselines3
        import torch

        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        torch.set_num_threads(int(self.torch_threads))
        kwargs = default_hyperparameters(self.algo)
        kwargs.update(self.hyperparameters or {})
        if int(self.n_envs) < 1:
            raise ValueError(f"n_envs must be >= 1, got {self.n_envs!r}")
        self.actions_q_, self.rewards_q_ = queue.Queue(), queue.Queue()
        self.proxy_ = _proxy_vec_env(self._low.size, int(self.n_envs), self.actions_q_, self.rewards_q_)
        cls = getattr(stable_baselines3, self.algo)
        self.model_ = cls("MlpPolicy", self.proxy_, seed=self.seed, verbose=0, device="cpu", **kwargs)
        self.error_ = None
        self.next_ = None
        self.thread_ = threading.Thread(target=self._train, daemon=True, name=f"sb3-{self.algo}")
        self.thread_.start()

    def _train(self) -> None:
        try:
            self.model_.learn(total_timesteps=10**12)
        except _Closed:
            pass
        except BaseException as exc:  # surface SB3 errors in the caller's thread
            self.error_ = exc
            self.actions_q_.put(None)

    def _wait_for_trainer(self) -> np.ndarray:
        """Block until the training thread waits in ``step`` with its next action; return it.

        Only then is the model idle, so that ``predict`` never races with a gradient step.
        """
        if self.next_ is None:
            self.next_ = self.actions_q_.get()
            if self.next_ is None:
                raise RuntimeError(f"{self.algo} training failed: {self.error_!r}") from self.error_
        return self.next_

    def _to_box(self, normalised: np.ndarray) -> np.ndarray:
        return self._low + (np.clip(normalised, -1, 1) + 1) * 0.5 * (self._high - self._low)

    def _ask(self) -> np.ndarray:
        if self.n_envs != 1:
            raise RuntimeError(f"this agent trains on {self.n_envs} envs at once: use ask({self.n_envs})")
        action = self._to_box(self._wait_for_trainer()[0])
        self.next_ = None
        return action

    def _ask_batch(self, n: int) -> np.ndarray:
        if n != self.n_envs:
            raise ValueError(f"this agent trains on {self.n_envs} envs at once: ask({self.n_envs}), not ask({n})")
        actions = self._to_box(self._wait_for_trainer())
        self.next_ = None
        return actions

    def _tell(self, action: np.ndarray, reward: float) -> None:
        self.rewards_q_.put(np.array([reward]))

    def _tell_batch(self, actions: np.ndarray, rewards: np.ndarray) -> None:
        self.rewards_q_.put(rewards)

    def _estimate(self) -> np.ndarray:
        self._wait_for_trainer()
        a, _ = self.model_.predict(np.zeros(1, dtype=np.float32), deterministic=True)
        return self._to_box(np.asarray(a, dtype=np.float64).reshape(-1)[: self._low.size])

    def close(self) -> None:
        if hasattr(self, "thread_") and self.thread_.is_alive():
            self.rewards_q_.put(None)
            self.thread_.join(timeout=10)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
