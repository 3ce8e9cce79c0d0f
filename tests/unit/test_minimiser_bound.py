"""The reference bound on locating a minimiser, checked against a simulated oracle.

The oracle knows the Hessian, runs the design on a synthetic noisy quadratic and fits the
minimiser by least squares (written here, from the model's linear form, not from the bound's
formula); its errors over many replicates must have the bound's mean square and median. Any
other design within the radius must do worse, by the Fisher information computed directly.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from minimiser_bound import crb_covariance, hessian, median_norm, optimal_design, quadratic_radius  # noqa: E402

ROTATION = np.array([[np.cos(0.6), -np.sin(0.6)], [np.sin(0.6), np.cos(0.6)]])
H = ROTATION @ np.diag([2.0, 6.0]) @ ROTATION.T  # design shares 3/4 and 1/4: exact at n = 16
THETA = np.array([0.3, -0.2])
SIGMA, RADIUS = 0.01, 0.2


def oracle_errors(offsets: np.ndarray, replicates: int, seed: int) -> np.ndarray:
    """Errors (replicates, d) of the least-squares minimiser with H known: y - x^T H x / 2 is
    linear in x, a + b^T x with b = -H theta*."""
    rng = np.random.default_rng(seed)
    X = THETA + offsets
    mean = 0.1 + 0.5 * np.einsum("ni,ij,nj->n", X - THETA, H, X - THETA)
    Y = mean + SIGMA * rng.standard_normal((replicates, len(X)))
    Z = Y - 0.5 * np.einsum("ni,ij,nj->n", X, H, X)
    A = np.column_stack([np.ones(len(X)), X])
    coef = np.linalg.lstsq(A, Z.T, rcond=None)[0]  # (1 + d, replicates)
    estimates = -np.linalg.solve(H, coef[1:]).T
    return estimates - THETA


def fisher_mse(offsets: np.ndarray) -> float:
    """sigma^2 trace of the theta-block of the inverse Fisher information of (J*, theta*)."""
    G = np.column_stack([np.ones(len(offsets)), -offsets @ H])
    return SIGMA**2 * float(np.trace(np.linalg.inv(G.T @ G)[1:, 1:]))


@pytest.mark.parametrize("n", [16, 64])
def test_the_oracle_on_the_best_design_attains_the_bound(n):
    errors = oracle_errors(optimal_design(H, RADIUS, n), 20_000, seed=n)
    cov = crb_covariance(H, SIGMA, RADIUS, n)
    assert np.mean(np.sum(errors**2, axis=1)) == pytest.approx(np.trace(cov), rel=0.03)
    assert np.median(np.linalg.norm(errors, axis=1)) == pytest.approx(median_norm(cov), rel=0.03)
    assert np.cov(errors.T) == pytest.approx(cov, rel=0.1, abs=0.05 * np.trace(cov))


def test_every_other_design_within_the_radius_does_worse():
    bound = np.trace(crb_covariance(H, SIGMA, RADIUS, 16))
    rng = np.random.default_rng(1)
    for _ in range(200):
        directions = rng.standard_normal((16, 2))
        offsets = directions / np.linalg.norm(directions, axis=1, keepdims=True) * RADIUS * rng.uniform(0.3, 1, (16, 1))
        assert fisher_mse(offsets) >= bound * (1 - 1e-12)
    balanced = np.vstack([RADIUS * s * v for v in ROTATION.T for s in (1, -1, 1, -1, 1, -1, 1, -1)])
    assert fisher_mse(balanced) > bound
    assert fisher_mse(optimal_design(H, RADIUS, 16)) == pytest.approx(bound, rel=1e-9)


def test_the_bound_falls_as_one_over_n_and_one_over_r_squared():
    base = np.trace(crb_covariance(H, SIGMA, RADIUS, 10))
    assert np.trace(crb_covariance(H, SIGMA, RADIUS, 40)) == pytest.approx(base / 4)
    assert np.trace(crb_covariance(H, SIGMA, 2 * RADIUS, 10)) == pytest.approx(base / 4)


def test_the_quadratic_radius_is_where_the_cubic_term_reaches_sigma():
    c = 0.5  # cost along every ray: lambda r^2 / 2 + c r^3, so |J - quadratic| = c r^3 = sigma at (sigma / c)^(1/3)
    def cost(x):
        r = x - THETA
        return 0.5 * r @ H @ r + c * np.linalg.norm(r) ** 3

    expected = (SIGMA / c) ** (1 / 3)
    radius = quadratic_radius(cost, THETA, H, SIGMA, low=-np.ones(2), high=np.ones(2), resolution=0.001)
    assert expected - 0.001 <= radius <= expected
    # box faces 0.1 above the centre end the rays that reach them first: the ray r v hits the
    # face x_i = theta_i + 0.1 at r = 0.1 / v_i for v_i > 0
    rays = np.hstack([ROTATION, -ROTATION]).T
    to_face = min(0.1 / v[v > 0].max() for v in rays if np.any(v > 0))
    radius = quadratic_radius(cost, THETA, H, SIGMA, low=-np.ones(2), high=THETA + 0.1, resolution=0.001)
    assert to_face - 0.001 <= radius <= to_face


def test_the_hessian_by_differences_of_a_quadratic_plus_cubic():
    def cost(x):
        r = x - THETA
        return 0.5 * r @ H @ r + 0.3 * r[0] ** 3
    x = THETA + np.array([0.05, 0.0])
    expected = H + np.array([[1.8 * 0.05, 0.0], [0.0, 0.0]])  # the cubic's second derivative 6 * 0.3 * r0
    assert hessian(cost, x, step=1e-3) == pytest.approx(expected, abs=1e-6)
