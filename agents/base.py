"""The ask/tell contract every learner follows, and its checks."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces


def check_box(action_space) -> spaces.Box:
    """The action space must be a 1-D gymnasium Box with finite bounds."""
    if not isinstance(action_space, spaces.Box):
        raise TypeError(f"action_space must be a gymnasium.spaces.Box, got {type(action_space).__name__}")
    if len(action_space.shape) != 1:
        raise ValueError(f"action_space must be 1-D, got shape {action_space.shape}")
    if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
        raise ValueError("action_space must have finite bounds")
    return action_space


class Agent:
    """Base class of the learners: an ask/tell optimiser that never owns the loop.

    ``ask()`` returns the next estimate to try (inside the action space, in its dtype);
    ``tell(action, reward)`` reports the reward the environment gave for it (``-J``);
    ``estimate`` is the current best estimate of the unknown parameters (float64).

    Subclasses implement ``_ask() -> np.ndarray`` (float64, any value: it is clipped to the box)
    and ``_tell(action, reward)`` with the validated float64 action and float reward; they set
    up their learned state (names ending in ``_``) in ``_setup()``, called on the first ``ask``,
    so that constructors only store their arguments (scikit-learn's convention).
    """

    def __init__(self, action_space, seed: int | None = None):
        self.action_space = action_space
        self.seed = seed

    # -- the public contract ------------------------------------------------------------------
    def ask(self) -> np.ndarray:
        """The next action (estimate) to try: an array of the action space's shape and dtype."""
        self._ensure_setup()
        if self.pending_:
            raise RuntimeError("ask() called twice without tell(): report the previous action's reward first")
        box = self.action_space
        action = np.clip(np.asarray(self._ask(), dtype=np.float64), box.low, box.high).astype(box.dtype)
        self.pending_.append(action.copy())
        return action

    def tell(self, action, reward) -> None:
        """Report the reward (``-J``) obtained for an action returned by ``ask()``."""
        self._ensure_setup()
        action = np.asarray(action)
        if not self.pending_:
            raise ValueError("tell() got an action that was not asked: call ask() first")
        asked = self.pending_[0]
        if action.shape != asked.shape or not np.array_equal(action.astype(asked.dtype), asked):
            raise ValueError(f"tell() got an action that was not asked: {action.tolist()} (asked {asked.tolist()})")
        try:
            reward = float(reward)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"reward must be a number, got {reward!r}") from exc
        if not np.isfinite(reward):
            raise ValueError(f"reward must be finite, got {reward!r}")
        self.pending_.pop(0)
        self.n_told_ += 1
        self._tell(asked.astype(np.float64), reward)

    @property
    def estimate(self) -> np.ndarray:
        """Current best estimate of the unknown parameters, float64 of the action's shape."""
        self._ensure_setup()
        return np.asarray(self._estimate(), dtype=np.float64)

    def close(self) -> None:
        """Release resources (threads, models); a no-op for most learners."""

    # -- for subclasses -----------------------------------------------------------------------
    def _ensure_setup(self) -> None:
        if not hasattr(self, "pending_"):
            check_box(self.action_space)
            self.pending_: list[np.ndarray] = []
            self.n_told_ = 0
            self.rng_ = np.random.default_rng(self.seed)
            self._setup()

    def _setup(self) -> None:
        pass

    def _ask(self) -> np.ndarray:
        raise NotImplementedError

    def _tell(self, action: np.ndarray, reward: float) -> None:
        raise NotImplementedError

    def _estimate(self) -> np.ndarray:
        raise NotImplementedError

    @property
    def _low(self) -> np.ndarray:
        return self.action_space.low.astype(np.float64)

    @property
    def _high(self) -> np.ndarray:
        return self.action_space.high.astype(np.float64)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(seed={self.seed!r})"
