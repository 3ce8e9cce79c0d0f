"""Uniform random search: the baseline every learner must beat."""

from __future__ import annotations

import numpy as np

from .base import Agent


class RandomSearch(Agent):
    """Samples the action box uniformly; the estimate is the best action seen so far.

    Args:
        action_space: Box of the estimates. seed: seeds the sampler.
    """

    def _setup(self) -> None:
        self.best_action_ = 0.5 * (self._low + self._high)
        self.best_reward_ = -np.inf

    def _ask(self) -> np.ndarray:
        return self.rng_.uniform(self._low, self._high)

    def _ask_batch(self, n: int) -> np.ndarray:
        return self.rng_.uniform(self._low, self._high, (n, self._low.size))

    def _tell(self, action: np.ndarray, reward: float) -> None:
        if reward > self.best_reward_:
            self.best_action_, self.best_reward_ = action.copy(), reward

    def _estimate(self) -> np.ndarray:
        return self.best_action_
