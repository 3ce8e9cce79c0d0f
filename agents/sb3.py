"""Stable-Baselines3 algorithms behind the ask/tell interface.

SB3 owns its training loop (``model.learn``), so it runs in a background thread on a proxy
environment whose ``step`` hands the action to ``ask()`` and waits for the reward from
``tell()``. The caller's loop decides how many trials happen: the trial budget is exact, however
SB3 groups its rollouts.

Process-wide state: SB3 seeds, and SB3 and torch draw from, the process's global generators
(Python's ``random``, numpy's global generator, torch's default generator). Each agent keeps its
own copies of their states and swaps them in only while its model computes (construction, an
action, a gradient phase), under one lock shared by every agent in the process, then puts the
previous states back. So agents in one process, in one thread or in several (joblib's threading
backend), each run exactly as they would alone, and the caller's global generators are left as
they were; only code that draws from these global generators in another thread while an agent
computes can break this. ``torch.set_num_threads`` has no per-thread form: ``torch_threads`` sets
torch's intra-op threads for the whole process (the last agent set up decides).
"""

from __future__ import annotations

import queue
import random
import threading
import weakref

import gymnasium as gym
import numpy as np

from .base import Agent
from .rewards import compress

ALGOS = ("PPO", "A2C", "SAC", "TD3")

_COMPUTE_LOCK = threading.Lock()
"""Held by the one SB3 model that computes at a time, with its own generator states swapped in."""


class _Closed(Exception):
    """Raised inside the training thread to end ``learn`` when the agent is closed."""


def _global_states() -> tuple:
    import torch

    return random.getstate(), np.random.get_state(), torch.get_rng_state()


def _set_global_states(states: tuple) -> None:
    import torch

    random.setstate(states[0])
    np.random.set_state(states[1])
    torch.set_rng_state(states[2])


class _Generators:
    """One agent's states of the global generators, in use while it holds ``_COMPUTE_LOCK``."""

    def __init__(self):
        self.own = None  # this agent's states between its compute phases (None: not yet seeded)
        self.outer = None  # the process's states, put back when the compute phase ends
        self.held = False

    def enter(self, timeout: float | None = None) -> None:
        if not _COMPUTE_LOCK.acquire(timeout=-1 if timeout is None else timeout):
            raise TimeoutError(f"another SB3 agent computed for longer than timeout={timeout} s")
        self.held = True
        self.outer = _global_states()
        if self.own is not None:
            _set_global_states(self.own)

    def leave(self) -> None:
        if self.held:
            self.own = _global_states()
            _set_global_states(self.outer)
            self.held = False
            _COMPUTE_LOCK.release()


class _Trainer:
    """The training thread and what it shares with its agent: queues, generators, the model.

    It holds no reference to the agent, so that an agent nobody refers to any more is
    garbage-collected; the agent's finaliser then stops this thread.
    """

    def __init__(self, algo: str, d: int, n_envs: int, timeout: float):
        self.algo, self.timeout = algo, timeout
        self.actions: queue.Queue = queue.Queue()  # trainer -> agent: the next batch of actions
        self.rewards: queue.Queue = queue.Queue()  # agent -> trainer: their rewards; None stops it
        self.generators = _Generators()
        self.error: BaseException | None = None
        self.stopped = False
        self.proxy = _proxy_vec_env(d, n_envs, self)
        self.model = None
        self.thread: threading.Thread | None = None

    def start(self, cls, seed: int, kwargs: dict, torch_threads: int | None):
        """Build the model with this agent's generators, then start ``learn`` in a thread."""
        import torch

        self.generators.enter(self.timeout)
        try:
            if torch_threads is not None:  # process-wide; under the lock, so that no model computes meanwhile
                torch.set_num_threads(int(torch_threads))
            self.model = cls("MlpPolicy", self.proxy, seed=seed, verbose=0, device="cpu", **kwargs)
        finally:
            self.generators.leave()
        self.thread = threading.Thread(target=self._run, daemon=True, name=f"sb3-{self.algo}")
        self.thread.start()
        return self.model

    def _run(self) -> None:
        try:
            self.generators.enter()
            self.model.learn(total_timesteps=10**12)
        except _Closed:
            pass
        except BaseException as exc:  # surfaced in the caller's thread by next_actions
            self.error = exc
        finally:
            self.generators.leave()
            self.actions.put(None)  # wakes a caller waiting for an action

    def hand_over(self, batch: np.ndarray) -> None:
        """In the training thread (``step_async``): end the compute phase, give ``ask`` the actions."""
        self.generators.leave()
        self.actions.put(np.asarray(batch, dtype=np.float64).copy())

    def wait_for_rewards(self) -> np.ndarray:
        """In the training thread (``step_wait``): wait for ``tell``, start a compute phase."""
        rewards = self.rewards.get()
        if rewards is None:
            raise _Closed
        self.generators.enter()
        return rewards

    def check(self) -> None:
        """Raise if training failed or the agent is closed."""
        if self.error is not None:
            raise RuntimeError(f"{self.algo} training failed: {self.error!r}") from self.error
        if self.stopped:
            raise RuntimeError(f"this {self.algo} agent is closed")

    def next_actions(self) -> np.ndarray:
        """The trainer's next batch (n_envs, d) in [-1, 1]; waits at most ``timeout`` seconds.

        Once it is handed over the trainer waits for its rewards: its model is idle.
        """
        self.check()
        try:
            batch = self.actions.get(timeout=self.timeout)
        except queue.Empty:
            raise TimeoutError(f"{self.algo}'s training thread gave no action within "
                               f"timeout={self.timeout} s") from None
        if batch is None:
            self.check()
            raise RuntimeError(f"{self.algo}'s training thread ended")
        return batch

    def stop(self, join: bool = True) -> None:
        """End ``learn`` at its next step; with ``join``, wait (at most 10 s) for the thread."""
        if not self.stopped:
            self.stopped = True
            self.rewards.put(None)
        if join and self.thread is not None and self.thread is not threading.current_thread():
            self.thread.join(timeout=10)


def _proxy_vec_env(d: int, n_envs: int, trainer: _Trainer):
    """SB3 VecEnv of n_envs one-step bandits in SB3's normalised box [-1, 1]^d, stepped by the
    agent's caller: ``step_async`` hands the actions to ``ask``, ``step_wait`` waits for ``tell``.

    Rewards reach SB3 through ``compress`` (identity up to 1e6 in magnitude, logarithmic
    beyond), so that any finite float64 reward fits SB3's float32 losses."""
    from stable_baselines3.common.vec_env import VecEnv

    class ProxyVecEnv(VecEnv):
        def __init__(self):
            space = gym.spaces.Box(-1.0, 1.0, (d,), np.float32)
            super().__init__(n_envs, gym.spaces.Box(-1.0, 1.0, (1,), np.float32), space)

        def reset(self):
            return np.zeros((n_envs, 1), dtype=np.float32)

        def step_async(self, batch):
            trainer.hand_over(batch)

        def step_wait(self):
            r = compress(trainer.wait_for_rewards()).astype(np.float32)
            infos = [{"terminal_observation": np.zeros(1, dtype=np.float32), "TimeLimit.truncated": False}
                     for _ in range(n_envs)]
            return np.zeros((n_envs, 1), dtype=np.float32), r, np.ones(n_envs, dtype=bool), infos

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
        seed: SB3's seed (runs are identical for the same seed on CPU, also with other agents
            in the process: see the module docstring). None: a fresh seed from the OS.
        algo: "PPO", "A2C", "SAC" or "TD3".
        hyperparameters: keyword arguments for the SB3 constructor, overriding
            ``default_hyperparameters(algo)``. Defaults for one-step episodes: ``gamma = 0``
            (nothing to bootstrap), short rollouts for PPO/A2C (64 and 8 steps) with an initial
            policy std of e^-1 (std 1 would put many actions on the box bounds), and 50 random
            warm-up trials with a small fixed entropy coefficient (0.01) for SAC (``"auto"``
            keeps it near the box centre) and TD3.
        torch_threads: torch intra-op threads (1: the networks are tiny, more threads only cost).
            Process-wide (``torch.set_num_threads``); None leaves the setting alone.
        n_envs: trials per SB3 step. With n_envs > 1 the agent is asked for batches,
            ``ask(n_envs)``, to run on a vector environment (e.g. ``gym.make_vec``, whose trials
            run together in one compiled pass); PPO/A2C rollouts then hold n_steps * n_envs trials.
        timeout: longest wait, s, of ``ask`` and ``estimate`` for the training thread (whose
            steps take milliseconds with the defaults); beyond it they raise ``TimeoutError``.

    The ``estimate`` is the deterministic policy's action; it can be read at any time, between
    ``ask`` and ``tell`` too (the model is idle then) and after ``close``. SB3 is told
    ``compress(reward)`` (``agents.rewards``: identity up to 1e6 in magnitude, logarithmic
    beyond, order-preserving), so that rewards beyond float32 (e.g. -1e200) cannot turn its
    losses into NaN. Call ``close()`` (or use the agent as a context manager) to stop the
    training thread; it is also stopped when the agent is garbage-collected. Once set up (first
    ``ask``, ``tell`` or ``estimate``) the agent cannot be pickled: its training is paused
    mid-rollout in a thread (save ``agent.model_`` with SB3's ``save`` instead).
    """

    def __init__(self, action_space, seed: int | None = None, algo: str = "PPO",
                 hyperparameters: dict | None = None, torch_threads: int | None = 1, n_envs: int = 1,
                 timeout: float = 60.0):
        super().__init__(action_space, seed)
        self.algo, self.hyperparameters, self.torch_threads = algo, hyperparameters, torch_threads
        self.n_envs, self.timeout = n_envs, timeout

    def _setup(self) -> None:
        import stable_baselines3

        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        if int(self.n_envs) < 1:
            raise ValueError(f"n_envs must be >= 1, got {self.n_envs!r}")
        if not (isinstance(self.timeout, (int, float)) and 0 < self.timeout < np.inf):
            raise ValueError(f"timeout must be a positive number of seconds, got {self.timeout!r}")
        kwargs = default_hyperparameters(self.algo)
        kwargs.update(self.hyperparameters or {})
        seed = self.seed if self.seed is not None else int(self.rng_.integers(2**31))
        trainer = _Trainer(self.algo, self._low.size, int(self.n_envs), float(self.timeout))
        self.model_ = trainer.start(getattr(stable_baselines3, self.algo), seed, kwargs, self.torch_threads)
        self.trainer_ = trainer
        self.next_ = None  # the trainer's next batch, fetched but not yet asked
        self.finalizer_ = weakref.finalize(self, trainer.stop, False)

    def _next(self) -> np.ndarray:
        if self.next_ is None:
            self.next_ = self.trainer_.next_actions()
        return self.next_

    def _to_box(self, normalised: np.ndarray) -> np.ndarray:
        return self._low + (np.clip(normalised, -1, 1) + 1) * 0.5 * (self._high - self._low)

    def _ask(self) -> np.ndarray:
        if self.n_envs != 1:
            raise RuntimeError(f"this agent trains on {self.n_envs} envs at once: use ask({self.n_envs})")
        return self._ask_batch(1)[0]

    def _ask_batch(self, n: int) -> np.ndarray:
        if n != self.n_envs:
            raise ValueError(f"this agent trains on {self.n_envs} envs at once: ask({self.n_envs}), not ask({n})")
        self.trainer_.check()
        actions = self._to_box(self._next())
        self.next_ = None
        return actions

    def _tell(self, action: np.ndarray, reward: float) -> None:
        self._tell_batch(action[None, :], np.array([reward]))

    def _tell_batch(self, actions: np.ndarray, rewards: np.ndarray) -> None:
        self.trainer_.check()
        self.trainer_.rewards.put(rewards)

    def _estimate(self) -> np.ndarray:
        trainer = self.trainer_
        if trainer.error is not None:
            trainer.check()
        if not self.pending_ and trainer.thread.is_alive():
            self._next()  # the model may be in a gradient step: wait until the trainer waits for rewards
        a, _ = self.model_.predict(np.zeros(1, dtype=np.float32), deterministic=True)
        return self._to_box(np.asarray(a, dtype=np.float64).reshape(-1)[: self._low.size])

    def close(self) -> None:
        if "trainer_" in self.__dict__:
            self.trainer_.stop(join=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __getstate__(self):
        if "trainer_" in self.__dict__:
            raise TypeError(f"an SB3Agent cannot be pickled once set up (by its first ask, tell or estimate): "
                            f"its {self.algo} training is paused mid-rollout in a thread. Pickle it before, or "
                            "save its model with agent.model_.save(path)")
        return self.__dict__.copy()
