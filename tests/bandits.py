"""Cheap synthetic one-step bandits for unit-testing learners."""

import gymnasium as gym
import numpy as np


class FunctionBandit(gym.Env):
    """reward = -f(action) on a Box; counts its steps."""

    metadata = {"render_modes": []}

    def __init__(self, f, dim: int, low: float = -1.0, high: float = 1.0):
        self.f = f
        self.action_space = gym.spaces.Box(low, high, (dim,), np.float32)
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.n_steps = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action):
        assert self.action_space.contains(np.asarray(action, dtype=np.float32)), action
        self.n_steps += 1
        return np.zeros(1, dtype=np.float32), -float(self.f(np.asarray(action, dtype=np.float64))), True, False, {}


def quadratic(center):
    center = np.asarray(center, dtype=np.float64)
    return lambda x: float(np.sum((x - center) ** 2))


def two_basins(x):
    """A shallow basin at (-0.5, -0.5) (value 0.5) and the global one at (0.6, 0.5) (value 0)."""
    shallow = 0.5 * np.exp(-np.sum((x - np.array([-0.5, -0.5])) ** 2) / (2 * 0.2 ** 2))
    deep = 1.0 * np.exp(-np.sum((x - np.array([0.6, 0.5])) ** 2) / (2 * 0.2 ** 2))
    return float(1.0 - shallow - deep)
