"""Synthetic safety cases shared by the safe learners' tests: a bandit whose info carries a
safety signal, the 1-D case of Sui et al. (2015) and a 2-D disk-shaped safe region.

The truths (reachable safe region, its best point) are computed here from the true functions on
dense grids or in closed form, never through a learner.
"""

import gymnasium as gym
import numpy as np


class SafetyBandit(gym.Env):
    """reward = -(f(x) + noise); info["max_abs_e"] = (g(x) + noise, g(x) / 2), two outputs whose
    largest is the signal. Records the true g and the action of every step."""

    metadata = {"render_modes": []}

    def __init__(self, f, g, dim: int, noise: float = 0.0):
        self.f, self.g, self.noise = f, g, noise
        self.action_space = gym.spaces.Box(-1.0, 1.0, (dim,), np.float32)
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.true_signals, self.actions = [], []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action):
        x = np.asarray(action, dtype=np.float64)
        assert self.action_space.contains(np.asarray(action, dtype=np.float32)), action
        g = float(self.g(x))
        self.true_signals.append(g)
        self.actions.append(x)
        e = self.noise * self.np_random.normal(size=2)
        info = {"max_abs_e": np.array([g + e[0], g / 2]), "J": float(self.f(x)) + e[1]}
        return np.zeros(1, dtype=np.float32), -info["J"], True, False, info


# -- the 1-D case of Sui et al. (2015), Fig. 1: a safe region around x0, an unsafe gap, a better region --

LIMIT_1D, X0_1D = 0.5, -0.8


def g_1d(x):
    """The constraint: a bump around 0.2 above the limit 0.5 on |x - 0.2| < 0.25 sqrt(ln 2.25)."""
    return 0.1 + 0.9 * np.exp(-((np.asarray(x)[..., 0] - 0.2) / 0.25) ** 2)


def f_1d(x):
    """The cost: a local minimum near -0.45 (left of the gap), the global one near 0.65 (right)."""
    x = np.asarray(x)[..., 0]
    return 1.0 - 0.6 * np.exp(-((x + 0.45) / 0.2) ** 2) - 1.0 * np.exp(-((x - 0.65) / 0.15) ** 2)


def reachable_1d():
    """The safe interval connected to x0 and its best point, from a dense grid of the true g and f."""
    xs = np.linspace(-1.0, 1.0, 400_001)[:, None]
    safe = g_1d(xs) <= LIMIT_1D
    i0 = int(np.argmin(np.abs(xs[:, 0] - X0_1D)))
    assert safe[i0]
    lo = hi = i0
    while lo > 0 and safe[lo - 1]:
        lo -= 1
    while hi < len(xs) - 1 and safe[hi + 1]:
        hi += 1
    inside = xs[lo:hi + 1]
    return (xs[lo, 0], xs[hi, 0]), inside[int(np.argmin(f_1d(inside))), 0], xs[int(np.argmin(f_1d(xs))), 0]


# -- a 2-D case: a disk-shaped safe region around x0, the cost's minimiser inside it ----------------

X0_2D, CENTRE_2D, LIMIT_2D = np.array([-0.4, -0.4]), np.array([0.1, 0.05]), 0.8


def g_2d(x):
    return np.linalg.norm(np.asarray(x) - X0_2D, axis=-1)


def f_2d(x):
    return np.sum((np.asarray(x) - CENTRE_2D) ** 2, axis=-1)
