"""The learners' one GP layer (``agents.surrogate``) against scikit-learn and finite differences.

Each kernel's posterior is compared with scikit-learn's ``GaussianProcessRegressor`` on the same
data (independent code: scikit-learn's kernels and its own Cholesky solve); each derivative the
learners use (the likelihood's gradient, the posterior mean's and bound's gradients and Hessian,
the gradient's covariance behind QuadGP's query) with finite differences of the quantity it
differentiates, computed through the public posterior only.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import approx_fprime

from agents.surrogate import (
    GaussianProcess,
    Matern52,
    Quadratic,
    QuadraticGP,
    SquaredExponential,
    UnitBox,
    quadratic_prior,
)


def data(seed: int, n: int = 14, d: int = 2):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, 1, (n, d))
    y = 3.0 + np.sum((X - 0.3) ** 2, axis=1) * 4 + np.sin(5 * X[:, 0]) + 0.05 * rng.standard_normal(n)
    return X, y, rng.uniform(0, 1, (9, d))


def sklearn_gp(kernel, noise: float, X, y, normalize_y: bool):
    from sklearn.gaussian_process import GaussianProcessRegressor

    return GaussianProcessRegressor(kernel, alpha=noise, optimizer=None, normalize_y=normalize_y).fit(X, y)


@pytest.mark.parametrize("normalize_y", [False, True])
def test_squared_exponential_posterior_matches_scikit_learn(normalize_y):
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    X, y, V = data(0)
    ell, var, noise = np.array([0.2, 0.35]), 1.7, 1e-3
    gp = GaussianProcess(SquaredExponential(var, ell), noise, normalize_y=normalize_y).fit(X, y)
    reference = sklearn_gp(ConstantKernel(var) * RBF(ell), noise, X, y, normalize_y)
    mu, sd = reference.predict(V, return_std=True)
    np.testing.assert_allclose(gp.mean(V), mu, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(gp.std(V), sd, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(gp.posterior_covariance(V), reference.predict(V, return_cov=True)[1], rtol=1e-6,
                               atol=1e-9)


def test_matern_posterior_matches_scikit_learn():
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern

    X, y, V = data(1)
    ell, var, noise = np.array([0.3, 0.15]), 0.8, 1e-2
    gp = GaussianProcess(Matern52(var, ell), noise).fit(X, y)
    reference = sklearn_gp(ConstantKernel(var) * Matern(ell, nu=2.5), noise, X, y, False)
    mu, sd = reference.predict(V, return_std=True)
    np.testing.assert_allclose(gp.mean(V), mu, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(gp.std(V), sd, rtol=1e-7, atol=1e-9)


KERNELS = {
    "squared-exponential": lambda d: SquaredExponential(0.7, np.linspace(0.2, 0.6, d)),
    "matern": lambda d: Matern52(1.3, np.linspace(0.25, 0.5, d)),
    "quadratic": lambda d: Quadratic(2.0, 0.4),
    "sum": lambda d: SquaredExponential(0.7, np.linspace(0.2, 0.6, d)) + Quadratic(2.0, 0.4),
}


def sklearn_kernel(name: str, kernel):
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, DotProduct, Exponentiation, Matern

    def one(k):
        if isinstance(k, SquaredExponential):
            return ConstantKernel(k.variance) * RBF(k.length_scale)
        if isinstance(k, Matern52):
            return ConstantKernel(k.variance) * Matern(k.length_scale, nu=2.5)
        return ConstantKernel(k.variance) * Exponentiation(DotProduct(k.offset), 2)  # on points centred at 0.5

    return one(kernel.k1) + one(kernel.k2) if name == "sum" else one(kernel)


@pytest.mark.parametrize("name", KERNELS)
def test_likelihood_matches_scikit_learn_and_its_gradient_matches_finite_differences(name):
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import WhiteKernel

    X, y, _ = data(2, n=12, d=3)
    kernel, noise = KERNELS[name](3), 1e-3
    gp = GaussianProcess(kernel, noise)
    z = y - y.mean()
    reference = sklearn_kernel(name, kernel) + WhiteKernel(noise)
    # scikit-learn's DotProduct is about the origin, ours about the cube's centre: shift the points
    # (the stationary kernels do not see a shift)
    Xs = X - 0.5 if name in ("quadratic", "sum") else X
    lml = GaussianProcessRegressor(reference, alpha=0.0, optimizer=None).fit(Xs, z).log_marginal_likelihood_value_
    value, grad = gp.negative_log_likelihood(gp.theta, X, z)
    assert value == pytest.approx(-lml, rel=1e-10)
    numeric = approx_fprime(gp.theta, lambda t: gp.negative_log_likelihood(t, X, z)[0], 1e-7)
    np.testing.assert_allclose(grad, numeric, rtol=1e-4, atol=1e-6)


def test_the_prior_adds_its_log_density_and_its_gradient():
    X, y, _ = data(3, n=10)
    median, spread = quadratic_prior(2)
    model = QuadraticGP()
    model._start(2, None)
    plain = GaussianProcess(model.kernel, model.noise_variance)
    theta = model.theta + 0.3
    z = (y - y.mean()) / y.std()
    value, grad = model.negative_log_likelihood(theta, X, z)
    base, base_grad = plain.negative_log_likelihood(theta, X, z)
    r = (theta - np.log(median)) / spread
    assert value == pytest.approx(base + 0.5 * r @ r, rel=1e-12)
    np.testing.assert_allclose(grad, base_grad + r / spread, rtol=1e-12)


@pytest.mark.parametrize("name", KERNELS)
def test_kernel_derivatives_match_finite_differences(name):
    rng = np.random.default_rng(4)
    kernel = KERNELS[name](2)
    B, c, w = rng.uniform(0, 1, (6, 2)), rng.uniform(0, 1, 2), rng.normal(size=6)
    numeric = np.array([approx_fprime(c, lambda x: kernel(x[None], b[None])[0, 0], 1e-7) for b in B])
    np.testing.assert_allclose(kernel.gradient(c, B), numeric, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(kernel.diag_gradient(c), approx_fprime(c, lambda x: kernel.diag(x[None])[0], 1e-7),
                               rtol=1e-5, atol=1e-7)
    if name == "matern":
        return  # no Hessian: QuadGP's kernels only
    hessian = np.array([approx_fprime(c, lambda x: w @ kernel.gradient(x, B)[:, i], 1e-6) for i in range(2)])
    np.testing.assert_allclose(kernel.hessian(c, B, w), hessian, rtol=1e-4, atol=1e-6)


def test_posterior_derivatives_match_finite_differences():
    X, y, V = data(5)
    gp = QuadraticGP().fit(X, y, random_state=0, restarts=1)
    u = V[0]
    for kappa in (0.0, 1.3):
        value, grad = gp.bound_and_gradient(u, kappa)
        assert value == pytest.approx(gp.mean(u[None])[0] - kappa * gp.std(u[None])[0], rel=1e-9)
        numeric = approx_fprime(u, lambda x: gp.mean(x[None])[0] - kappa * gp.std(x[None])[0], 1e-7)
        np.testing.assert_allclose(grad, numeric, rtol=1e-4, atol=1e-6)
    hessian = np.array([approx_fprime(u, lambda x: gp.bound_and_gradient(x, 0.0)[1][i], 1e-6) for i in range(2)])
    np.testing.assert_allclose(gp.mean_hessian(u), hessian, rtol=1e-4, atol=1e-5)


def test_the_gradient_covariance_is_the_derivative_of_the_posterior_covariance():
    X, y, V = data(6)
    gp = QuadraticGP().fit(X, y, random_state=0)
    u = V[0]
    # d/du Cov(f(u), f(v)) by central differences of the public joint posterior covariance
    h = 1e-5
    numeric = np.empty((len(V) - 1, 2))
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        plus = gp.posterior_covariance(np.vstack([u + e, V[1:]]))[0, 1:]
        minus = gp.posterior_covariance(np.vstack([u - e, V[1:]]))[0, 1:]
        numeric[:, i] = (plus - minus) / (2 * h) / gp.y_scale_**2
    np.testing.assert_allclose(gp.gradient_covariance(u, V[1:]), numeric, rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("noise", [0.3, 0.0])
def test_append_gives_the_posterior_of_a_refit_with_the_hyperparameters_kept(noise):
    rng = np.random.default_rng(7)
    X = rng.uniform(0, 1, (16, 2))
    if noise == 0.0:
        X[-1] = X[3]  # a repeated point of exact observations: the factor is computed anew
    y = 2.0 + np.sum((X - 0.4) ** 2, axis=1) * 5 + noise * rng.standard_normal(16)
    gp = QuadraticGP().fit(X[:12], y[:12], random_state=0, restarts=1)
    for x, v in zip(X[12:], y[12:]):
        gp.append(x, v)
    again = GaussianProcess(gp.kernel, gp.noise_variance)
    again.fit(X, (y - gp.y_mean_) / gp.y_scale_)
    V = rng.uniform(0, 1, (9, 2))
    np.testing.assert_allclose(gp.mean(V), gp.y_mean_ + gp.y_scale_ * again.mean(V), rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(gp.std(V), gp.y_scale_ * again.std(V), rtol=1e-6, atol=1e-8)


def test_unit_box_round_trip_and_a_parameter_without_width():
    box = UnitBox([-2.0, 0.0, 3.0], [2.0, 3.0, 3.0])
    x = np.array([[1.0, 1.5, 3.0], [-2.0, 3.0, 3.0]])
    np.testing.assert_allclose(box.to_unit(x), [[0.75, 0.5, 0.5], [0.0, 1.0, 0.5]])
    np.testing.assert_allclose(box.to_box(box.to_unit(x)), x)
    assert UnitBox.length(0.2) == pytest.approx(0.1)  # a length in [-1, 1] coordinates, in unit widths


def test_the_locating_score_is_the_drop_in_the_minimisers_variance_from_one_more_observation():
    """``locate_scores`` against its definition, computed from the public posterior only: the
    trace of H^-1 Cov(g) H^-1 at the estimate u, with Cov(g) the gradient's posterior covariance by
    central differences of the joint posterior covariance, before and after conditioning on one
    more observation at x (any value: the covariance does not depend on it)."""
    from agents.quadgp import locate_scores

    rng = np.random.default_rng(8)
    X = rng.uniform(0, 1, (25, 2))
    r = X - 0.4
    y = 1.0 + 0.5 * np.einsum("ij,jk,ik->i", r, np.array([[3.0, 0.5], [0.5, 1.0]]), r) + 1e-3 * rng.standard_normal(25)
    gp = QuadraticGP().fit(X, y, random_state=0)
    u = np.array([0.42, 0.38])
    H = gp.mean_hessian(u) / gp.y_scale_
    assert np.all(np.linalg.eigvalsh(H) > 0)
    Hinv = np.linalg.inv(H)

    def gradient_covariance_drop(first, second):
        """H^-1-weighted trace of Cov(g) under ``first`` minus under ``second``, Cov(g) by central
        differences (step h) of the difference of their joint posterior covariances. h = 2e-3
        balances the differences' truncation error (~h^2) against the round-off of subtracting two
        posteriors (~1/h^2): at 1e-3 the round-off alone reaches 2e-4 of the smallest drop here."""
        h, e = 2e-3, np.eye(2)
        C = np.empty((2, 2))
        for i in range(2):
            for j in range(2):
                P = np.array([u + h * e[i], u - h * e[i], u + h * e[j], u - h * e[j]])
                K = (first.posterior_covariance(P) / first.y_scale_**2
                     - second.posterior_covariance(P) / second.y_scale_**2)
                C[i, j] = (K[0, 2] - K[0, 3] - K[1, 2] + K[1, 3]) / (4 * h * h)
        return np.trace(Hinv @ C @ Hinv)

    candidates = rng.uniform(0, 1, (4, 2))
    for x, score in zip(candidates, locate_scores(gp, u, candidates)):
        more = GaussianProcess(gp.kernel, gp.noise_variance)
        more.fit(np.vstack([X, x]), np.r_[(y - gp.y_mean_) / gp.y_scale_, 0.0])
        drop = gradient_covariance_drop(gp, more)
        assert score == pytest.approx(drop, rel=1e-4), (x, score, drop)
