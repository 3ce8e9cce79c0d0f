"""GP-UCB with the paper's settings on TwoLinkISS-v0: every query is the paper's acquisition rule.

The rule (Srinivas et al., as in the paper's Sec. GP-UCB, for minimisation) is recomputed here in
plain numpy, sharing no code with ``agents.gpucb``: a zero-mean GP with the squared-exponential
kernel ``exp(-|x - x'|^2 / (2 l^2))``, ``l = 0.2``, noise ``sigma = 0.1``, on the grid D' of
spacing 0.02 over [-1, 1]^2; round t queries ``argmin mu - sqrt(beta_t) sd`` with
``beta_t = 2 log(|D'| t^2 pi^2 / (6 delta))``, ``delta = 0.05``.
"""

import gymnasium as gym
import numpy as np

import agents
import iac_gym  # noqa: F401

LENGTH, SIGMA, DELTA = 0.2, 0.1, 0.05
AXIS = np.linspace(-1.0, 1.0, 101)
GRID = np.stack(np.meshgrid(AXIS, AXIS, indexing="ij"), axis=-1).reshape(-1, 2)


def posterior(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Posterior mean and standard deviation on GRID given observations X (t, 2), y (t,)."""
    k = lambda a, b: np.exp(-np.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=-1) / (2 * LENGTH**2))  # noqa: E731
    L = np.linalg.cholesky(k(X, X) + SIGMA**2 * np.eye(len(X)))
    Ks = k(GRID, X)
    alpha = np.linalg.solve(L.T, np.linalg.solve(L, y))
    v = np.linalg.solve(L, Ks.T)
    return Ks @ alpha, np.sqrt(np.maximum(1.0 - np.sum(v**2, axis=0), 0.0))


def test_every_query_minimises_the_paper_lower_confidence_bound():
    env = gym.make("TwoLinkISS-v0")
    env.reset(seed=0)
    learner = agents.GPUCB(env.action_space)
    X, y = [], []
    for t in range(1, 21):  # with beta_t in place of sqrt(beta_t), round 14 already differs
        a = learner.ask()
        i = int(np.argmin(np.sum((GRID - a) ** 2, axis=1)))
        assert np.abs(GRID[i] - a).max() < 1e-6  # a point of D'
        if t == 1:
            np.testing.assert_array_equal(a, [0.0, 0.0])  # theta_hat = 0 first, as the paper's MES
        else:
            mu, sd = posterior(np.array(X), np.array(y))
            beta = 2 * np.log(GRID.shape[0] * t**2 * np.pi**2 / (6 * DELTA))
            score = mu - np.sqrt(beta) * sd
            assert score[i] <= score.min() + 1e-9 * np.abs(score).max(), (t, a, GRID[np.argmin(score)])
        reward = env.step(a)[1]
        learner.tell(a, reward)
        X.append(GRID[i])
        y.append(-reward)
    mu, sd = posterior(np.array(X), np.array(y))
    supported = sd <= 0.5  # the estimate: the posterior-mean minimiser where the data explain 3/4 of the prior
    np.testing.assert_allclose(learner.estimate, GRID[np.argmin(np.where(supported, mu, np.inf))], atol=1e-12)
