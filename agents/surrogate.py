"""QuadGP's surrogate of the cost: a Gaussian process whose prior holds every quadratic, plus noise.

On the unit cube, with ``c = u - 1/2``, the prior covariance of the latent cost f is

    k(u, u') = a^2 exp(-|(u - u') / l|^2 / 2)  +  b^2 (s0^2 + c . c')^2,

an ARD squared-exponential term (what the cost is beyond a quadratic) plus a degree-2
polynomial term (a Gaussian prior over all quadratics, so the bowl around the truth is in the
model without a least-squares fit of its (d + 1)(d + 2) / 2 coefficients), and observations
``y = f(u) + e`` with white noise ``e ~ N(0, sigma_n^2)``. All hyperparameters, the noise level
included, are fitted by maximising the marginal likelihood (Rasmussen and Williams, Gaussian
Processes for Machine Learning, 2006, eqs. 2.30 and 5.9), each fit starting from the previous one. With no noise the
fitted sigma_n goes to its lower bound and the model interpolates; with noise it smooths,
instead of modelling noise as structure as an interpolating fit would.

The posterior mean and standard deviation of f (not of y) are computed here with their
gradients, for the learner's continuous inner minimisations; ``sample`` draws f jointly on a
set of points, for the credible region of the minimiser.
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_solve, solve_triangular
from scipy.optimize import minimize

NOISE_BOUNDS = (1e-13, 1.0)
"""Bounds of sigma_n^2 relative to the variance of the observed costs (scikit-learn's
``normalize_y``). The lower bound keeps the kernel matrix invertible when the costs are exact; it
also limits how finely exact costs are resolved (a bound of 1e-10 left TwoLinkISS-v0's estimate
1e-3 from the truth, 1e-13 1e-4). Should the Cholesky factorisation still fail, ``fit`` retries
with the bound raised a hundredfold."""


@functools.lru_cache(maxsize=1)
def _threadpools():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def one_blas_thread() -> contextlib.AbstractContextManager:
    """BLAS limited to one thread: the surrogate's matrices are small (n <= a few hundred), and a
    threaded BLAS on them is slower, over ten times on a busy 2-core machine (measured: 60 trials
    of a d = 9 run 140 s threaded, 11 s with one thread)."""
    return _threadpools().limit(limits=1, user_api="blas")


@dataclass(frozen=True)
class Hyperparameters:
    """The fitted prior: amplitudes a^2 and b^2, length scales l (d,), offset s0, noise sigma_n^2,
    all in the GP's normalised units (costs divided by their standard deviation)."""

    rbf_variance: float
    length_scale: np.ndarray
    poly_variance: float
    poly_offset: float
    noise_variance: float


def covariance(h: Hyperparameters, A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The prior covariance k(A, B) (m, n) of the latent cost between centred points A (m, d) and
    B (n, d), noise excluded, with its squared-exponential part a^2 exp(...) and the polynomial
    part's inner product s0^2 + a . b (both (m, n), for the gradients)."""
    diff = (A[:, None, :] - B[None, :, :]) / h.length_scale
    rbf = h.rbf_variance * np.exp(-0.5 * np.sum(diff**2, axis=-1))
    inner = h.poly_offset**2 + A @ B.T
    return rbf + h.poly_variance * inner**2, rbf, inner


AMPLITUDE_BOUNDS = (1e-6, 1e6)
"""Bounds of a^2 and b^2 (normalised units)."""
OFFSET_BOUNDS = (1e-2, 1e2)
"""Bounds of s0."""


class QuadraticGP:
    """The fitted surrogate on the unit cube. ``fit`` once per data set; then ``mean``, ``std``.

    The hyperparameters theta = log(a^2, l_1..l_d, b^2, s0, sigma_n^2) maximise the log marginal
    likelihood of the normalised costs (its gradient in closed form, L-BFGS-B within the bounds),
    from the previous fit's optimum and ``restarts`` points drawn log-uniformly within the bounds.
    """

    def __init__(self, length_scale_bounds=(0.02, 20.0), noise_bounds=NOISE_BOUNDS):
        self.length_scale_bounds, self.noise_bounds = length_scale_bounds, noise_bounds

    def _log_bounds(self, d: int) -> np.ndarray:
        bounds = [AMPLITUDE_BOUNDS, *[self.length_scale_bounds] * d, AMPLITUDE_BOUNDS, OFFSET_BOUNDS, self.noise_bounds]
        return np.log(np.asarray(bounds, dtype=np.float64))

    @staticmethod
    def _unpack(theta: np.ndarray) -> Hyperparameters:
        e = np.exp(theta)
        return Hyperparameters(rbf_variance=float(e[0]), length_scale=e[1:-3], poly_variance=float(e[-3]),
                               poly_offset=float(e[-2]), noise_variance=float(e[-1]))

    @staticmethod
    def _pack(h: Hyperparameters) -> np.ndarray:
        return np.log(np.r_[h.rbf_variance, h.length_scale, h.poly_variance, h.poly_offset, h.noise_variance])

    @staticmethod
    def negative_log_likelihood(theta: np.ndarray, C: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray]:
        """-log p(y | C, theta) and its gradient in theta, for centred points C (n, d) and
        normalised costs y (n,); (inf, 0) where the kernel matrix is not positive definite."""
        h = QuadraticGP._unpack(theta)
        n = len(y)
        sq = (C[:, None, :] - C[None, :, :]) ** 2 / h.length_scale**2  # (n, n, d)
        R = h.rbf_variance * np.exp(-0.5 * np.sum(sq, axis=-1))
        P = h.poly_offset**2 + C @ C.T
        K = R + h.poly_variance * P**2 + h.noise_variance * np.eye(n)
        try:
            L = np.linalg.cholesky(K)
        except np.linalg.LinAlgError:
            return np.inf, np.zeros_like(theta)
        alpha = cho_solve((L, True), y)
        value = 0.5 * y @ alpha + np.sum(np.log(np.diag(L))) + 0.5 * n * np.log(2 * np.pi)
        W = np.outer(alpha, alpha) - cho_solve((L, True), np.eye(n))  # d(log p)/dK
        grad = np.empty_like(theta)
        grad[0] = np.sum(W * R)
        grad[1:-3] = np.einsum("ij,ijk->k", W * R, sq)
        grad[-3] = h.poly_variance * np.sum(W * P**2)
        grad[-2] = 4.0 * h.poly_variance * h.poly_offset**2 * np.sum(W * P)
        grad[-1] = h.noise_variance * np.trace(W)
        return float(value), -0.5 * grad

    def fit(self, U: np.ndarray, y: np.ndarray, random_state: int, previous: "QuadraticGP | None" = None,
            restarts: int = 0):
        """Fit to costs ``y`` (n,) at unit-cube points ``U`` (n, d): the marginal-likelihood
        optimisation starts from ``previous``'s hyperparameters, plus ``restarts`` random starts.
        Should the kernel matrix at the optimum not factorise, the noise bound is raised 100x."""
        U, y = np.asarray(U, dtype=np.float64), np.asarray(y, dtype=np.float64)
        C, d = U - 0.5, U.shape[1]
        self.y_mean_ = float(np.mean(y))
        scale = float(np.std(y))
        self.y_scale_ = scale if scale > 0 else 1.0
        z = (y - self.y_mean_) / self.y_scale_
        bounds = self._log_bounds(d)
        if previous is not None:
            first = np.clip(self._pack(previous.hyper_), bounds[:, 0], bounds[:, 1])
        else:
            first = np.log(np.r_[1.0, np.full(d, 0.5), 1.0, 1.0, 1e-4]).clip(bounds[:, 0], bounds[:, 1])
        rng = np.random.default_rng(random_state)
        starts = [first, *rng.uniform(bounds[:, 0], bounds[:, 1], (int(restarts), len(first)))]
        best_theta, best_value = first, np.inf
        for theta0 in starts:
            res = minimize(self.negative_log_likelihood, theta0, args=(C, z), jac=True, method="L-BFGS-B",
                           bounds=bounds)
            if res.fun < best_value:
                best_theta, best_value = res.x, res.fun
        self.hyper_ = self._unpack(best_theta)
        K = covariance(self.hyper_, C, C)[0] + self.hyper_.noise_variance * np.eye(len(z))
        try:
            self.L_ = np.linalg.cholesky(K)
        except np.linalg.LinAlgError:
            if self.noise_bounds[0] >= 1e-6:
                raise
            low, high = self.noise_bounds
            self.noise_bounds = (100 * low, max(high, 100 * low))
            return self.fit(U, y, random_state, previous=None, restarts=restarts)
        self.C_, self.z_, self.alpha_ = C, z, cho_solve((self.L_, True), z)
        return self

    def append(self, u: np.ndarray, y: float) -> "QuadraticGP":
        """Condition on one more cost ``y`` at unit-cube point ``u`` (d,) with the hyperparameters
        and the cost normalisation kept: the Cholesky factor grows by one row (O(n^2), not a new
        O(n^3) factorisation). Should the new pivot not be positive (u repeats a point of exact
        costs), the factor is computed anew."""
        c = np.asarray(u, dtype=np.float64)[None, :] - 0.5
        k = covariance(self.hyper_, c, self.C_)[0][0]
        prior = covariance(self.hyper_, c, c)[0][0, 0] + self.hyper_.noise_variance
        row = solve_triangular(self.L_, k, lower=True)
        pivot = prior - row @ row
        C, z = np.vstack([self.C_, c]), np.r_[self.z_, (float(y) - self.y_mean_) / self.y_scale_]
        if pivot > 1e-12 * prior:
            n = len(z)
            L = np.zeros((n, n))
            L[:-1, :-1], L[-1, :-1], L[-1, -1] = self.L_, row, np.sqrt(pivot)
        else:
            L = np.linalg.cholesky(covariance(self.hyper_, C, C)[0] + self.hyper_.noise_variance * np.eye(len(z)))
        self.C_, self.z_, self.L_ = C, z, L
        self.alpha_ = cho_solve((L, True), z)
        return self

    @property
    def noise_std(self) -> float:
        """Fitted observation-noise standard deviation, in units of the cost."""
        return self.y_scale_ * float(np.sqrt(self.hyper_.noise_variance))

    def _cross(self, C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """k(C, C_train) (m, n) and its two parts' factors for the gradients."""
        return covariance(self.hyper_, C, self.C_)

    def mean(self, U: np.ndarray) -> np.ndarray:
        """Posterior mean of the latent cost at unit-cube points U (m, d): (m,)."""
        K, _, _ = self._cross(np.atleast_2d(U) - 0.5)
        return self.y_mean_ + self.y_scale_ * (K @ self.alpha_)

    def std(self, U: np.ndarray) -> np.ndarray:
        """Posterior standard deviation of the latent cost (noise excluded) at U (m, d): (m,)."""
        C = np.atleast_2d(U) - 0.5
        K, _, _ = self._cross(C)
        v = solve_triangular(self.L_, K.T, lower=True)
        prior = self.hyper_.rbf_variance + self.hyper_.poly_variance * (self.hyper_.poly_offset**2
                                                                        + np.sum(C**2, axis=1))**2
        return self.y_scale_ * np.sqrt(np.maximum(prior - np.sum(v**2, axis=0), 0.0))

    def bound_and_gradient(self, u: np.ndarray, kappa: float) -> tuple[float, np.ndarray]:
        """mu(u) - kappa sigma(u) at one unit-cube point u (d,) and its gradient (d,)."""
        h = self.hyper_
        c = np.asarray(u, dtype=np.float64) - 0.5
        K, rbf, inner = self._cross(c[None, :])
        # dk(c, c_j)/dc, (n, d): the squared-exponential and the polynomial parts
        dK = (-rbf[0, :, None] * (c[None, :] - self.C_) / h.length_scale**2
              + 2.0 * h.poly_variance * inner[0, :, None] * self.C_)
        value = self.y_mean_ + self.y_scale_ * float(K[0] @ self.alpha_)
        grad = self.y_scale_ * (self.alpha_ @ dK)
        if kappa == 0:
            return value, grad
        w = cho_solve((self.L_, True), K[0])
        norm = h.poly_offset**2 + c @ c
        var = h.rbf_variance + h.poly_variance * norm**2 - float(K[0] @ w)
        dvar = 4.0 * h.poly_variance * norm * c - 2.0 * (w @ dK)
        sd = np.sqrt(max(var, 1e-300))
        return value - kappa * self.y_scale_ * sd, grad - kappa * self.y_scale_ * dvar / (2.0 * sd)

    def mean_hessian(self, u: np.ndarray) -> np.ndarray:
        """Hessian (d, d) of the posterior mean at one unit-cube point u (d,), in closed form:
        the squared-exponential part a^2 e_j (w_j w_j^T - diag(1/l^2)) with w_j = (c - c_j) / l^2,
        the polynomial part 2 b^2 c_j c_j^T, weighted by alpha_j."""
        h = self.hyper_
        c = np.asarray(u, dtype=np.float64) - 0.5
        _, rbf, _ = self._cross(c[None, :])
        W = (c[None, :] - self.C_) / h.length_scale**2  # (n, d)
        weights = self.alpha_ * rbf[0]
        H = (W.T * weights) @ W - np.sum(weights) * np.diag(1.0 / h.length_scale**2)
        H += 2.0 * h.poly_variance * (self.C_.T * self.alpha_) @ self.C_
        return self.y_scale_ * 0.5 * (H + H.T)

    def posterior_covariance(self, U: np.ndarray) -> np.ndarray:
        """Joint posterior covariance (m, m) of the latent cost at unit-cube points U (m, d)."""
        C = np.atleast_2d(U) - 0.5
        K, _, _ = self._cross(C)
        v = solve_triangular(self.L_, K.T, lower=True)
        cov = self.y_scale_**2 * (covariance(self.hyper_, C, C)[0] - v.T @ v)
        return 0.5 * (cov + cov.T)

    def sample(self, U: np.ndarray, n_samples: int, rng: np.random.Generator) -> np.ndarray:
        """Joint posterior draws of the latent cost at U (m, d): (n_samples, m)."""
        values, vectors = np.linalg.eigh(self.posterior_covariance(U))
        root = vectors * np.sqrt(np.maximum(values, 0.0))
        return self.mean(U) + rng.standard_normal((n_samples, len(root))) @ root.T
