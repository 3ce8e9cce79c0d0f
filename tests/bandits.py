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


class EdgeBowl:
    """A synthetic cost on [-1, 1]^d shaped like the registered ids' (within 0.6 to 1.4 of its
    quadratic model at the minimiser over the box), with its minimiser near edges and corners.

    ``J(x) = q (1 + b tanh(w . e) + a |e|^2 / (4 d))``, ``q = e^T H e / 2``, ``e = x - minimiser``:
    each coordinate of the minimiser is, with probability 0.6, within 0.01 to 0.15 of a face
    (else in [-0.8, 0.8]); H has eigenvalues log-uniform in [0.03, 10] (condition numbers up to
    300, as the arms' and the actuator's) along random axes; b in [-0.25, 0.25] (odd terms, w a
    random unit vector), a in [-0.3, 0.4]. ``noise``: Gaussian noise of that fraction of J(0),
    from ``seed``. All drawn from ``1000 + seed``.
    """

    def __init__(self, d: int, seed: int, noise: float = 0.0):
        rng = np.random.default_rng(1000 + seed)
        edge = rng.uniform(0, 1, d) < 0.6
        self.minimiser = np.where(edge, rng.choice([-1, 1], d) * rng.uniform(0.85, 0.99, d), rng.uniform(-0.8, 0.8, d))
        Q, _ = np.linalg.qr(rng.standard_normal((d, d)))
        self.H = Q @ np.diag(np.exp(rng.uniform(np.log(0.03), np.log(10), d))) @ Q.T
        self.b = rng.uniform(-0.25, 0.25)
        w = rng.standard_normal(d)
        self.w = w / np.linalg.norm(w)
        self.a = rng.uniform(-0.3, 0.4)
        self.d = d
        self.noise = noise * self.cost(np.zeros(d))
        self.rng = np.random.default_rng(seed)

    def cost(self, x) -> float:
        e = np.asarray(x, dtype=np.float64) - self.minimiser
        q = 0.5 * e @ self.H @ e
        return float(q * (1 + self.b * np.tanh(self.w @ e) + self.a * (e @ e) / (4 * self.d)))

    def measure(self, x) -> float:
        """The cost with its noise (one draw per call)."""
        return self.cost(x) + (self.noise * self.rng.standard_normal() if self.noise else 0.0)
