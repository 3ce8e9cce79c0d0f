"""GP-UCB on a box other than [-1, 1]^d: its settings are in normalised coordinates, and its
estimate stays where the data support its model."""

import numpy as np
import pytest
from gymnasium import spaces

import agents

X_STAR = np.array([0.5, -0.3, 0.2])  # the bowl's minimiser, normalised coordinates


def bowl(z) -> float:
    """A bowl over normalised coordinates, costs 1.5 to about 8: far above the prior's zero mean."""
    return 1.5 + 3.0 * float(np.sum((np.asarray(z) - X_STAR[: len(z)]) ** 2))


def run(space: spaces.Box, trials: int, seed: int, **kwargs) -> tuple[agents.GPUCB, list, list]:
    """GP-UCB on the bowl over ``space`` (the bowl seen through the box's normalisation)."""
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    learner = agents.GPUCB(space, seed=seed, **kwargs)
    queries, costs = [], []
    for _ in range(trials):
        x = learner.ask()
        queries.append(x)
        costs.append(bowl(2.0 * (x - low) / (high - low) - 1.0))
        learner.tell(x, -costs[-1])
    return learner, queries, costs


@pytest.mark.parametrize("low, high, kwargs", [
    ((-2.0, -2.0), (2.0, 2.0), {}),                                      # the grid
    ((0.0, -1.0, 5.0), (10.0, 3.0, 5.5), {"n_candidates": 2000}),         # a random D'
])
def test_the_same_problem_on_a_stretched_box_gets_the_same_queries(low, high, kwargs):
    d = len(low)
    unit = spaces.Box(-1.0, 1.0, (d,), np.float64)
    other = spaces.Box(np.array(low), np.array(high), dtype=np.float64)
    _, z_queries, _ = run(unit, 15, seed=3, **kwargs)
    _, x_queries, _ = run(other, 15, seed=3, **kwargs)
    width = np.asarray(high) - np.asarray(low)
    mapped = [np.asarray(low) + (z + 1.0) / 2.0 * width for z in z_queries]
    np.testing.assert_allclose(x_queries, mapped, rtol=0, atol=1e-9 * width.max())


@pytest.mark.parametrize("seed", range(4))
def test_the_estimate_is_never_an_unsupported_point_far_below_every_trial(seed):
    """On a bowl far above zero a zero-mean GP's mean away from the data is below every cost seen:
    the posterior-mean minimiser alone lands there (costs 9 to 21 against a best trial of 1.9)."""
    space = spaces.Box(-2.0, 2.0, (3,), np.float64)
    learner, _, costs = run(space, 40, seed=seed)
    estimate_cost = bowl(learner.estimate / 2.0)
    assert estimate_cost <= 1.5 * min(costs), (estimate_cost, min(costs))
    _, sd = learner._posterior(return_std=True, points=learner.estimate[None, :])
    observed = np.any(np.all(np.asarray(learner.X_) == learner.estimate, axis=1))
    assert observed or sd[0] <= agents.gpucb.SUPPORTED_STD


def normalised(x, low, high):
    """The paper's coordinates: the box mapped to [-1, 1] per coordinate."""
    return 2.0 * (np.asarray(x) - low) / (high - low) - 1.0


def test_the_kernels_length_scale_is_the_papers_in_normalised_coordinates():
    """GP-UCB's and the safety model's kernels, on a box other than [-1, 1]^d, against their closed
    forms in normalised coordinates with the length scale as given (0.2): the squared exponential
    exp(-r^2 / 2) and the Matern 5/2 (1 + sqrt5 r + 5 r^2 / 3) exp(-sqrt5 r), r = |z1 - z2| / l."""
    from agents.safety import GPModel

    low, high = np.array([0.0, -3.0]), np.array([4.0, 1.0])
    learner = agents.GPUCB(spaces.Box(low, high, dtype=np.float64), seed=0, length_scale=0.2)
    model = GPModel(np.full(2, 0.2), 1e-4, fit=False, fit_min=10)
    X = np.array([[1.0, -1.0], [1.1, -0.8], [3.0, 0.5]])
    Z = normalised(X, low, high)
    r = np.linalg.norm(Z[:, None, :] - Z[None, :, :], axis=2) / 0.2
    learner.ask()  # the learner sets itself up at its first ask
    U = (X - low) / (high - low)  # the unit cube the kernels live on
    np.testing.assert_allclose(learner.gp_.kernel(U, U), np.exp(-0.5 * r**2), rtol=1e-12)
    matern = (1 + np.sqrt(5) * r + 5 * r**2 / 3) * np.exp(-np.sqrt(5) * r)
    np.testing.assert_allclose(model.gp.kernel(U, U), matern, rtol=1e-12)
