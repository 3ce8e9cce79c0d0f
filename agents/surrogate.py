"""The learners' one Gaussian-process layer: the unit cube, the kernels, and the GP.

Every model-based learner here (``QuadGP``, ``GPUCB``, the safety model ``agents.safety.SafeSet``
and ``SafeOpt``) works in one coordinate convention and on one GP class:

- ``UnitBox``: the action box ``[low, high]`` mapped to the unit cube ``[0, 1]^d`` (a parameter
  with ``low == high`` maps to 0.5). Length scales given in the paper's normalised coordinates
  (the box mapped to ``[-1, 1]``, where it is 2 wide) are halved once, by ``UnitBox.length``.
- Kernels on the unit cube, each with its log-parameters ``theta``, their bounds, and the
  derivatives the learners need: ``SquaredExponential`` and ``Matern52`` (ARD, with an
  amplitude), ``Quadratic`` (a degree-2 polynomial kernel centred on the cube, a Gaussian prior
  over every quadratic) and ``Sum``.
- ``GaussianProcess``: conditioning on data (``fit``: hyperparameters kept, or fitted by
  maximising the marginal likelihood, optionally times a log-normal prior, from the current ones
  plus random restarts), one more observation (``append``: one Cholesky row), the posterior of the
  latent function (``mean``, ``var``, ``std``, ``posterior_covariance``, ``sample``) and its
  derivatives (``bound_and_gradient``, ``mean_hessian``), with the observations optionally
  normalised (``normalize_y``: costs divided by their standard deviation about their mean).

``QuadraticGP`` is ``QuadGP``'s surrogate: the squared-exponential plus quadratic kernel with a
fitted noise level. On the unit cube, with ``c = u - 1/2``, its prior covariance is

    k(u, u') = a^2 exp(-|(u - u') / l|^2 / 2)  +  b^2 (s0^2 + c . c')^2,

an ARD squared-exponential term (what the cost is beyond a quadratic) plus the quadratic term, and
observations ``y = f(u) + e`` with white noise ``e ~ N(0, sigma_n^2)``. The hyperparameters
maximise the marginal likelihood (Rasmussen and Williams, Gaussian Processes for Machine Learning,
2006, eqs. 2.30 and 5.9) times a weak log-normal prior (``QUADRATIC_PRIOR``), which keeps the fit
off the degenerate optima that few observations allow (every cost called noise, or a length scale
at its lower bound that interpolates each point as a bump). With no noise the fitted sigma_n goes
to its lower bound and the model interpolates; with noise it smooths.
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_solve, solve_triangular
from scipy.optimize import minimize
from scipy.spatial.distance import cdist

NOISE_BOUNDS = (1e-13, 1.0)
"""Bounds of QuadGP's sigma_n^2 relative to the variance of the observed costs (``normalize_y``).
The lower bound keeps the kernel matrix invertible when the costs are exact; it also limits how
finely exact costs are resolved (a bound of 1e-10 left TwoLinkISS-v0's estimate 1e-3 from the
truth, 1e-13 1e-4). Should the Cholesky factorisation still fail, ``fit`` retries with the bound
raised a hundredfold."""
AMPLITUDE_BOUNDS = (1e-6, 1e6)
"""Bounds of QuadGP's a^2 and b^2 (normalised units)."""
OFFSET_BOUNDS = (1e-2, 1e2)
"""Bounds of QuadGP's s0."""
LENGTH_SCALE_BOUNDS = (0.02, 20.0)
"""Bounds of QuadGP's fitted length scales, unit-cube widths."""
QUADRATIC_PRIOR = {"rbf_variance": (1e-2, 3.0), "length_scale": (0.5, 1.0), "poly_variance": (1.0, 3.0),
                   "poly_offset": (1.0, 2.0), "noise_variance": (1e-6, 4.0)}
"""QuadGP's log-normal prior of each hyperparameter: (median, standard deviation of its natural
log). Normalised units: the quadratic term carries the costs' spread (b^2 about 1), the
squared-exponential term what is left (a^2 about 1e-2), length scales about half the box, noise
about 1e-6 of the costs' variance; each is wide (a factor e^3 = 20 per standard deviation for the
amplitudes, e^4 = 55 for the noise), so a few observations overrule it. Measured on bowls with
minimisers near edges and corners (20 trials, 30 bowls): the worst error at 20 trials 1.1e-1
without it, 4.9e-3 with it."""


@functools.lru_cache(maxsize=1)
def _threadpools():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def one_blas_thread() -> contextlib.AbstractContextManager:
    """BLAS limited to one thread: the surrogate's matrices are small (n <= a few hundred), and a
    threaded BLAS on them is slower, over ten times on a busy 2-core machine (measured: 60 trials
    of a d = 9 run 140 s threaded, 11 s with one thread)."""
    return _threadpools().limit(limits=1, user_api="blas")


class UnitBox:
    """The box ``[low, high]`` (d,) mapped to the unit cube: ``u = (x - low) / (high - low)``.

    A parameter with ``low == high`` maps to 0.5 (and back to ``low``). ``length`` converts a
    length in the normalised coordinates of the paper (the box mapped to ``[-1, 1]``, 2 wide) to
    unit-cube widths.
    """

    def __init__(self, low, high):
        self.low, self.high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
        self.flat = ~(self.high > self.low)
        self.width = np.where(self.flat, 1.0, self.high - self.low)

    @property
    def d(self) -> int:
        return self.low.size

    def to_unit(self, x) -> np.ndarray:
        """Points of the box (..., d) in the unit cube."""
        u = (np.asarray(x, dtype=np.float64) - self.low) / self.width
        return np.where(self.flat, 0.5, u)

    def to_box(self, u) -> np.ndarray:
        """Unit-cube points (..., d) in the box's units."""
        x = self.low + np.asarray(u, dtype=np.float64) * self.width
        return np.where(self.flat, self.low, x)

    @staticmethod
    def length(normalised) -> np.ndarray:
        """A length in the box mapped to ``[-1, 1]`` (2 wide), in unit-cube widths (half of it)."""
        return 0.5 * np.asarray(normalised, dtype=np.float64)


# -- kernels ---------------------------------------------------------------------------------------
class Kernel:
    """A prior covariance on the unit cube with log-parameters ``theta`` (p,) and their ``bounds``
    (p, 2). ``k(A, B)`` (m, n) for points A (m, d), B (n, d); ``diag(A)`` (m,); ``gradient(c, B)``
    (n, d): d k(c, b_j) / dc; ``diag_gradient(c)`` (d,): d k(c, c) / dc; ``hessian(c, B, w)``
    (d, d): sum_j w_j d^2 k(c, b_j) / dc^2; ``likelihood_gradient(A, M)`` (p,): sum_ij M_ij dK_ij /
    dtheta for K = k(A, A) and a symmetric M."""

    theta: np.ndarray
    bounds: np.ndarray

    def with_theta(self, theta) -> "Kernel":
        raise NotImplementedError

    def __call__(self, A, B) -> np.ndarray:
        raise NotImplementedError

    def hessian(self, c, B, w) -> np.ndarray:
        raise NotImplementedError(f"{type(self).__name__} has no Hessian here")

    def __add__(self, other: "Kernel") -> "Sum":
        return Sum(self, other)


def _scaled_gradient(A: np.ndarray, N: np.ndarray, length_scale: np.ndarray) -> np.ndarray:
    """sum_ij N_ij (a_ik - a_jk)^2 / l_k^2 per k, for symmetric N, without the (n, n, d) tensor."""
    S = A / length_scale
    return 2.0 * (np.sum(S**2 * N.sum(axis=1)[:, None], axis=0) - np.sum(S * (N @ S), axis=0))


class _Stationary(Kernel):
    """An amplitude times a function of ``|(a - b) / l|`` with one length scale per parameter."""

    def __init__(self, variance: float, length_scale, variance_bounds=(1e-6, 1e6), length_scale_bounds=(1e-3, 1e3)):
        self.variance = float(variance)
        self.length_scale = np.atleast_1d(np.asarray(length_scale, dtype=np.float64))
        self.variance_bounds, self.length_scale_bounds = variance_bounds, length_scale_bounds

    @property
    def theta(self) -> np.ndarray:
        return np.log(np.r_[self.variance, self.length_scale])

    @property
    def bounds(self) -> np.ndarray:
        return np.log(np.array([self.variance_bounds] + [self.length_scale_bounds] * self.length_scale.size))

    def with_theta(self, theta) -> "_Stationary":
        e = np.exp(np.asarray(theta, dtype=np.float64))
        return type(self)(e[0], e[1:], self.variance_bounds, self.length_scale_bounds)

    def diag(self, A) -> np.ndarray:
        return np.full(len(A), self.variance)

    def diag_gradient(self, c) -> np.ndarray:
        return np.zeros_like(np.asarray(c, dtype=np.float64))


class SquaredExponential(_Stationary):
    """``variance * exp(-|(a - b) / l|^2 / 2)``."""

    def __call__(self, A, B) -> np.ndarray:
        l = self.length_scale
        return self.variance * np.exp(-0.5 * cdist(np.atleast_2d(A) / l, np.atleast_2d(B) / l, "sqeuclidean"))

    def gradient(self, c, B) -> np.ndarray:
        c = np.asarray(c, dtype=np.float64)
        return -self(c[None, :], B)[0][:, None] * (c - B) / self.length_scale**2

    def hessian(self, c, B, w) -> np.ndarray:
        c = np.asarray(c, dtype=np.float64)
        weights = np.asarray(w) * self(c[None, :], B)[0]
        W = (c - B) / self.length_scale**2
        return (W.T * weights) @ W - np.sum(weights) * np.diag(1.0 / self.length_scale**2)

    def likelihood_gradient(self, A, M) -> np.ndarray:
        N = M * self(A, A)
        return np.r_[np.sum(N), _scaled_gradient(A, N, self.length_scale)]


class Matern52(_Stationary):
    """``variance * (1 + sqrt(5) r + 5 r^2 / 3) exp(-sqrt(5) r)``, ``r = |(a - b) / l|`` (Matern, nu = 5/2)."""

    def _r(self, A, B) -> np.ndarray:
        l = self.length_scale
        return np.sqrt(5.0) * cdist(np.atleast_2d(A) / l, np.atleast_2d(B) / l, "euclidean")

    def __call__(self, A, B) -> np.ndarray:
        K = self._r(A, B)
        return self.variance * (1.0 + K + K**2 / 3.0) * np.exp(-K)

    def _slope(self, K) -> np.ndarray:
        """-(dk/dr) / r, as a function of K = sqrt(5) r: variance (5/3) (1 + K) exp(-K)."""
        return self.variance * (5.0 / 3.0) * (1.0 + K) * np.exp(-K)

    def gradient(self, c, B) -> np.ndarray:
        c = np.asarray(c, dtype=np.float64)
        return -self._slope(self._r(c[None, :], B)[0])[:, None] * (c - B) / self.length_scale**2

    def likelihood_gradient(self, A, M) -> np.ndarray:
        K = self._r(A, A)
        value = self.variance * (1.0 + K + K**2 / 3.0) * np.exp(-K)
        return np.r_[np.sum(M * value), _scaled_gradient(A, M * self._slope(K), self.length_scale)]


class Quadratic(Kernel):
    """``variance * (offset^2 + c . c')^2`` with ``c = u - 1/2``: a Gaussian prior over every
    quadratic function on the unit cube (a degree-2 polynomial kernel centred on it)."""

    def __init__(self, variance: float, offset: float, variance_bounds=(1e-6, 1e6), offset_bounds=(1e-2, 1e2)):
        self.variance, self.offset = float(variance), float(offset)
        self.variance_bounds, self.offset_bounds = variance_bounds, offset_bounds

    @property
    def theta(self) -> np.ndarray:
        return np.log(np.r_[self.variance, self.offset])

    @property
    def bounds(self) -> np.ndarray:
        return np.log(np.array([self.variance_bounds, self.offset_bounds]))

    def with_theta(self, theta) -> "Quadratic":
        e = np.exp(np.asarray(theta, dtype=np.float64))
        return Quadratic(e[0], e[1], self.variance_bounds, self.offset_bounds)

    def _inner(self, A, B) -> np.ndarray:
        return self.offset**2 + (np.atleast_2d(A) - 0.5) @ (np.atleast_2d(B) - 0.5).T

    def __call__(self, A, B) -> np.ndarray:
        return self.variance * self._inner(A, B) ** 2

    def diag(self, A) -> np.ndarray:
        return self.variance * (self.offset**2 + np.sum((np.atleast_2d(A) - 0.5) ** 2, axis=1)) ** 2

    def diag_gradient(self, c) -> np.ndarray:
        c = np.asarray(c, dtype=np.float64) - 0.5
        return 4.0 * self.variance * (self.offset**2 + c @ c) * c

    def gradient(self, c, B) -> np.ndarray:
        return 2.0 * self.variance * self._inner(np.asarray(c)[None, :], B)[0][:, None] * (np.atleast_2d(B) - 0.5)

    def hessian(self, c, B, w) -> np.ndarray:
        Bc = np.atleast_2d(B) - 0.5
        return 2.0 * self.variance * (Bc.T * np.asarray(w)) @ Bc

    def likelihood_gradient(self, A, M) -> np.ndarray:
        P = self._inner(A, A)
        return np.r_[self.variance * np.sum(M * P**2), 4.0 * self.variance * self.offset**2 * np.sum(M * P)]


class Sum(Kernel):
    """``k1 + k2``; theta is k1's then k2's."""

    def __init__(self, k1: Kernel, k2: Kernel):
        self.k1, self.k2 = k1, k2

    @property
    def theta(self) -> np.ndarray:
        return np.r_[self.k1.theta, self.k2.theta]

    @property
    def bounds(self) -> np.ndarray:
        return np.vstack([self.k1.bounds, self.k2.bounds])

    def with_theta(self, theta) -> "Sum":
        p = len(self.k1.theta)
        return Sum(self.k1.with_theta(theta[:p]), self.k2.with_theta(theta[p:]))

    def __call__(self, A, B) -> np.ndarray:
        return self.k1(A, B) + self.k2(A, B)

    def diag(self, A) -> np.ndarray:
        return self.k1.diag(A) + self.k2.diag(A)

    def diag_gradient(self, c) -> np.ndarray:
        return self.k1.diag_gradient(c) + self.k2.diag_gradient(c)

    def gradient(self, c, B) -> np.ndarray:
        return self.k1.gradient(c, B) + self.k2.gradient(c, B)

    def hessian(self, c, B, w) -> np.ndarray:
        return self.k1.hessian(c, B, w) + self.k2.hessian(c, B, w)

    def likelihood_gradient(self, A, M) -> np.ndarray:
        return np.r_[self.k1.likelihood_gradient(A, M), self.k2.likelihood_gradient(A, M)]


# -- the GP ----------------------------------------------------------------------------------------
class GaussianProcess:
    """GP regression on the unit cube: zero prior mean, ``kernel``, white noise ``noise_variance``.

    Args:
        kernel: the prior covariance of the latent function f (``Kernel``).
        noise_variance: sigma_n^2, in the units of the (normalised) observations.
        normalize_y: model ``(y - mean(y)) / std(y)`` (scikit-learn's ``normalize_y``) and report
            the posterior in y's units; otherwise y as it is.
        noise_bounds: bounds of sigma_n^2 when it is fitted (``fit(optimise=True)``).
        jitter: added to the kernel matrix's diagonal besides the noise (not part of the model).
        prior: None (maximum likelihood) or ``(median, log_std)``, arrays (p + 1,) over the
            kernel's parameters and then sigma_n^2: a log-normal prior of each, so that the fit
            maximises the posterior of the hyperparameters.

    ``fit`` conditions on data ``X`` (n, d), ``y`` (n,); then ``mean``, ``var``, ``std`` (of f, the
    noise excluded), ``bound_and_gradient``, ``mean_hessian``, ``posterior_covariance``, ``sample``.
    Work: a fit is one O(n^3) factorisation (times the optimiser's evaluations when the
    hyperparameters are fitted, each O(n^3 + n^2 p)); ``append`` O(n^2); a posterior at m points
    O(m n^2).
    """

    def __init__(self, kernel: Kernel, noise_variance: float, normalize_y: bool = False, noise_bounds=(1e-10, 1.0),
                 jitter: float = 0.0, prior=None):
        self.kernel, self.noise_variance = kernel, float(noise_variance)
        self.normalize_y, self.noise_bounds, self.jitter = normalize_y, tuple(noise_bounds), float(jitter)
        self.prior = prior
        self.n = 0

    # -- hyperparameters --------------------------------------------------------------------------
    @property
    def theta(self) -> np.ndarray:
        """The log-parameters: the kernel's, then log sigma_n^2."""
        return np.r_[self.kernel.theta, np.log(self.noise_variance)]

    @property
    def bounds(self) -> np.ndarray:
        return np.vstack([self.kernel.bounds, np.log(np.asarray([self.noise_bounds], dtype=np.float64))])

    def negative_log_likelihood(self, theta: np.ndarray, X: np.ndarray, z: np.ndarray) -> tuple[float, np.ndarray]:
        """-log p(z | X, theta) (minus the log prior, with one) and its gradient in theta, for
        points X (n, d) and (normalised) observations z (n,); (inf, 0) where the kernel matrix is
        not positive definite."""
        kernel, noise = self.kernel.with_theta(theta[:-1]), float(np.exp(theta[-1]))
        n = len(z)
        K = kernel(X, X) + (noise + self.jitter) * np.eye(n)
        try:
            L = np.linalg.cholesky(K)
        except np.linalg.LinAlgError:
            return np.inf, np.zeros_like(theta)
        alpha = cho_solve((L, True), z)
        value = 0.5 * z @ alpha + np.sum(np.log(np.diag(L))) + 0.5 * n * np.log(2 * np.pi)
        W = np.outer(alpha, alpha) - cho_solve((L, True), np.eye(n))  # d(log p)/dK
        grad = -0.5 * np.r_[kernel.likelihood_gradient(X, W), noise * np.trace(W)]
        if self.prior is not None:
            median, spread = self.prior
            r = (theta - np.log(median)) / spread
            value, grad = value + 0.5 * float(r @ r), grad + r / spread
        return float(value), grad

    # -- data -------------------------------------------------------------------------------------
    def _normalised(self, y: np.ndarray) -> np.ndarray:
        if self.normalize_y:
            self.y_mean_ = float(np.mean(y)) if len(y) else 0.0
            scale = float(np.std(y)) if len(y) else 0.0
            self.y_scale_ = scale if scale > 0 else 1.0
        else:
            self.y_mean_, self.y_scale_ = 0.0, 1.0
        return (y - self.y_mean_) / self.y_scale_

    def fit(self, X, y, optimise: bool = False, restarts: int = 0, random_state=None) -> "GaussianProcess":
        """Condition on observations ``y`` (n,) at unit-cube points ``X`` (n, d), replacing any
        earlier data. With ``optimise`` the hyperparameters (the kernel's and sigma_n^2) first
        maximise the marginal likelihood (times the prior): L-BFGS-B within the bounds from the
        current ones plus ``restarts`` points drawn uniformly in the log-bounds from
        ``random_state``. Should the kernel matrix at the optimum not factorise, the noise's lower
        bound is raised 100x (up to 1e-6) and the fit done again."""
        X, y = np.atleast_2d(np.asarray(X, dtype=np.float64)), np.asarray(y, dtype=np.float64).reshape(-1)
        z = self._normalised(y)
        if optimise and len(z) > 0:
            bounds = self.bounds
            first = np.clip(self.theta, bounds[:, 0], bounds[:, 1])
            rng = np.random.default_rng(random_state)
            starts = [first, *rng.uniform(bounds[:, 0], bounds[:, 1], (int(restarts), len(first)))]
            best_theta, best_value = first, np.inf
            for theta0 in starts:
                res = minimize(self.negative_log_likelihood, theta0, args=(X, z), jac=True, method="L-BFGS-B",
                               bounds=bounds)
                if res.fun < best_value:
                    best_theta, best_value = res.x, res.fun
            self.kernel, self.noise_variance = self.kernel.with_theta(best_theta[:-1]), float(np.exp(best_theta[-1]))
        try:
            self._condition(X, z)
        except np.linalg.LinAlgError:
            if not optimise or self.noise_bounds[0] >= 1e-6:
                raise
            low, high = self.noise_bounds
            self.noise_bounds = (100 * low, max(high, 100 * low))
            self.noise_variance = max(self.noise_variance, self.noise_bounds[0])
            return GaussianProcess.fit(self, X, y, optimise=optimise, restarts=restarts, random_state=random_state)
        return self

    def _condition(self, X: np.ndarray, z: np.ndarray) -> None:
        self.X_, self.z_, self.n = X, z, len(z)
        if self.n == 0:
            self.L_, self.alpha_ = np.zeros((0, 0)), np.zeros(0)
            return
        K = self.kernel(X, X) + (self.noise_variance + self.jitter) * np.eye(self.n)
        self.L_ = np.linalg.cholesky(K)
        self.alpha_ = cho_solve((self.L_, True), z)

    def append(self, x, y: float) -> "GaussianProcess":
        """Condition on one more observation ``y`` at unit-cube point ``x`` (d,) with the
        hyperparameters and the normalisation kept: the Cholesky factor grows by one row (O(n^2)).
        Should the new pivot not be positive (x repeats a point of exact observations), the
        factor is computed anew."""
        c = np.asarray(x, dtype=np.float64).reshape(1, -1)
        z = np.r_[self.z_, (float(y) - self.y_mean_) / self.y_scale_]
        X = np.vstack([self.X_, c])
        diag = float(self.kernel.diag(c)[0]) + self.noise_variance + self.jitter
        row = solve_triangular(self.L_, self.kernel(c, self.X_)[0], lower=True) if self.n else np.zeros(0)
        pivot = diag - row @ row
        if pivot > 1e-12 * diag:
            L = np.zeros((self.n + 1, self.n + 1))
            L[:-1, :-1], L[-1, :-1], L[-1, -1] = self.L_, row, np.sqrt(pivot)
            self.X_, self.z_, self.n, self.L_ = X, z, self.n + 1, L
            self.alpha_ = cho_solve((L, True), z)
        else:
            self._condition(X, z)
        return self

    # -- the posterior ----------------------------------------------------------------------------
    @property
    def noise_std(self) -> float:
        """Fitted observation-noise standard deviation, in y's units."""
        return self.y_scale_ * float(np.sqrt(self.noise_variance))

    def solve(self, X) -> np.ndarray:
        """``v = L^-1 k(X_train, X)`` (n, m) at unit-cube points X (m, d)."""
        return solve_triangular(self.L_, self.kernel(self.X_, np.atleast_2d(X)), lower=True, check_finite=False)

    def mean(self, X) -> np.ndarray:
        """Posterior mean of f at unit-cube points X (m, d): (m,), y's units."""
        X = np.atleast_2d(X)
        if self.n == 0:
            return np.full(len(X), self.y_mean_)
        return self.y_mean_ + self.y_scale_ * (self.kernel(X, self.X_) @ self.alpha_)

    def latent(self, X, return_v: bool = False):
        """Posterior mean and variance of f at X (m, d) in the normalised units, and ``solve(X)``
        if asked."""
        X = np.atleast_2d(X)
        prior = self.kernel.diag(X)
        if self.n == 0:
            out = (np.zeros(len(X)), prior)
            return (*out, np.zeros((0, len(X)))) if return_v else out
        cross = self.kernel(X, self.X_)
        v = solve_triangular(self.L_, cross.T, lower=True, check_finite=False)
        out = (cross @ self.alpha_, np.maximum(prior - np.einsum("ij,ij->j", v, v), 0.0))
        return (*out, v) if return_v else out

    def var(self, X) -> np.ndarray:
        """Posterior variance of f (noise excluded) at X (m, d): (m,), y's units squared."""
        return self.y_scale_**2 * self.latent(X)[1]

    def std(self, X) -> np.ndarray:
        """Posterior standard deviation of f (noise excluded) at X (m, d): (m,), y's units."""
        return np.sqrt(self.var(X))

    def bound_and_gradient(self, u, kappa: float) -> tuple[float, np.ndarray]:
        """mu(u) - kappa sigma(u) at one unit-cube point u (d,) and its gradient (d,), y's units."""
        u = np.asarray(u, dtype=np.float64)
        if self.n == 0:
            sd = np.sqrt(float(self.kernel.diag(u[None])[0]))
            dsd = self.kernel.diag_gradient(u) / (2.0 * max(sd, 1e-300))
            return self.y_mean_ - kappa * self.y_scale_ * sd, -kappa * self.y_scale_ * dsd
        k = self.kernel(u[None, :], self.X_)[0]
        dK = self.kernel.gradient(u, self.X_)  # (n, d)
        value = self.y_mean_ + self.y_scale_ * float(k @ self.alpha_)
        grad = self.y_scale_ * (self.alpha_ @ dK)
        if kappa == 0:
            return value, grad
        w = cho_solve((self.L_, True), k)
        var = float(self.kernel.diag(u[None])[0]) - float(k @ w)
        dvar = self.kernel.diag_gradient(u) - 2.0 * (w @ dK)
        sd = np.sqrt(max(var, 1e-300))
        return value - kappa * self.y_scale_ * sd, grad - kappa * self.y_scale_ * dvar / (2.0 * sd)

    def gradient_covariance(self, u, X, return_var: bool = False):
        """Posterior covariance (m, d) between the gradient of f at one unit-cube point u (d,) and
        f at points X (m, d), in the GP's normalised units (``y_scale_ ** 2`` times it in y's);
        with ``return_var`` also the posterior variance of f at X (m,), normalised units."""
        u, X = np.asarray(u, dtype=np.float64), np.atleast_2d(X)
        prior, diag = self.kernel.gradient(u, X), self.kernel.diag(X)
        if self.n == 0:
            return (prior, diag) if return_var else prior
        cross = self.kernel(self.X_, X)  # (n, m)
        W = cho_solve((self.L_, True), cross)
        covariance = prior - W.T @ self.kernel.gradient(u, self.X_)
        if not return_var:
            return covariance
        return covariance, np.maximum(diag - np.einsum("ij,ij->j", cross, W), 0.0)

    def mean_hessian(self, u) -> np.ndarray:
        """Hessian (d, d) of the posterior mean at one unit-cube point u (d,), y's units."""
        H = self.kernel.hessian(np.asarray(u, dtype=np.float64), self.X_, self.alpha_)
        return self.y_scale_ * 0.5 * (H + H.T)

    def posterior_covariance(self, X) -> np.ndarray:
        """Joint posterior covariance (m, m) of f at unit-cube points X (m, d), y's units squared."""
        X = np.atleast_2d(X)
        prior = self.kernel(X, X)
        if self.n == 0:
            return self.y_scale_**2 * prior
        v = self.solve(X)
        cov = self.y_scale_**2 * (prior - v.T @ v)
        return 0.5 * (cov + cov.T)

    def sample(self, X, n_samples: int, rng: np.random.Generator) -> np.ndarray:
        """Joint posterior draws of f at X (m, d): (n_samples, m)."""
        values, vectors = np.linalg.eigh(self.posterior_covariance(X))
        root = vectors * np.sqrt(np.maximum(values, 0.0))
        return self.mean(X) + rng.standard_normal((n_samples, len(root))) @ root.T


@dataclass(frozen=True)
class Hyperparameters:
    """QuadGP's fitted prior: amplitudes a^2 and b^2, length scales l (d,), offset s0, noise
    sigma_n^2, all in the GP's normalised units (costs divided by their standard deviation)."""

    rbf_variance: float
    length_scale: np.ndarray
    poly_variance: float
    poly_offset: float
    noise_variance: float


def quadratic_prior(d: int) -> tuple[np.ndarray, np.ndarray]:
    """``QUADRATIC_PRIOR`` as the (median, log standard deviation) arrays over QuadraticGP's theta."""
    p = QUADRATIC_PRIOR
    names = ["rbf_variance", *["length_scale"] * d, "poly_variance", "poly_offset", "noise_variance"]
    return np.array([p[k][0] for k in names]), np.array([p[k][1] for k in names])


class QuadraticGP(GaussianProcess):
    """QuadGP's surrogate: the squared-exponential plus quadratic kernel, fitted noise, normalised
    costs, MAP hyperparameters under ``QUADRATIC_PRIOR`` (``prior=False``: maximum likelihood).

    ``fit(U, y, random_state, previous=None, restarts=0)``: the optimisation starts from
    ``previous``'s hyperparameters (or a = 1, l = 0.5, b = 1, s0 = 1, sigma_n^2 = 1e-4) plus
    ``restarts`` random starts.
    """

    def __init__(self, length_scale_bounds=LENGTH_SCALE_BOUNDS, noise_bounds=NOISE_BOUNDS, prior: bool = True):
        self.length_scale_bounds, self.use_prior = tuple(length_scale_bounds), prior
        super().__init__(None, 1e-4, normalize_y=True, noise_bounds=noise_bounds)

    def _start(self, d: int, previous: "QuadraticGP | None") -> None:
        if previous is not None:
            self.kernel, self.noise_variance = previous.kernel, previous.noise_variance
        else:
            self.kernel = (SquaredExponential(1.0, np.full(d, 0.5), AMPLITUDE_BOUNDS, self.length_scale_bounds)
                           + Quadratic(1.0, 1.0, AMPLITUDE_BOUNDS, OFFSET_BOUNDS))
            self.noise_variance = 1e-4
        self.prior = quadratic_prior(d) if self.use_prior else None

    def fit(self, U, y, random_state=None, previous: "QuadraticGP | None" = None, restarts: int = 0,
            optimise: bool = True) -> "QuadraticGP":
        U = np.atleast_2d(np.asarray(U, dtype=np.float64))
        self._start(U.shape[1], previous)
        return super().fit(U, y, optimise=optimise, restarts=restarts, random_state=random_state)

    @property
    def hyper_(self) -> Hyperparameters:
        se, quad = self.kernel.k1, self.kernel.k2
        return Hyperparameters(rbf_variance=se.variance, length_scale=se.length_scale, poly_variance=quad.variance,
                               poly_offset=quad.offset, noise_variance=self.noise_variance)
