"""A reference bound: how well n noisy trials can locate the minimiser of the cost at best.

Near its minimiser theta* the cost is a quadratic bowl, ``J(x) = J* + (x - theta*)^T H (x - theta*) / 2``,
and each trial measures it with Gaussian noise of standard deviation sigma. Take H as known (an
oracle; a learner must also learn it) and n trials within the radius r of theta* where this
quadratic holds to the noise level. The Fisher information of (J*, theta*) from a trial at x has
the score ``g = [1, -H (x - theta*)] / sigma``; after eliminating J* (a Schur complement, which
only removes information), the information on theta* is at most ``H M H / sigma^2`` with
``M = sum_i (x_i - theta*)(x_i - theta*)^T`` and ``trace M <= n r^2``. The Cramér–Rao bound of
any unbiased estimate is then

    E |theta_hat - theta*|^2  >=  sigma^2 trace((H M H)^-1)  >=  sigma^2 (trace H^-1)^2 / (n r^2),

the second step minimising over M (Lagrange: ``M``'s eigenvalues along H's eigenvectors in
proportion to 1/lambda_k). A design attains it: the points ``theta* +- r v_k`` along H's
eigenvectors, with counts in proportion to 1/lambda_k and as many + as - (so that J* decouples),
fitted by least squares; the error is then Gaussian with covariance
``sigma^2 trace(H^-1) H^-1 / (n r^2)``. ``crb_covariance`` is that covariance,
``median_norm`` the median of ``|theta_hat - theta*|`` under it (the curve the learner suite
draws), ``quadratic_radius`` the radius r at which the cost's quadratic model departs from the
cost by sigma, and ``hessian`` the Hessian by central differences.

The bound gives every trial to the best design at the truth; a learner first has to find the
bowl and its shape, so at small n the bound is optimistic.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

MEDIAN_DRAWS = 200_000
"""Gaussian draws behind ``median_norm`` (its relative Monte Carlo error is about 0.3 %)."""


def crb_covariance(hessian, sigma: float, radius: float, n: int) -> np.ndarray:
    """Covariance (d, d) of the minimiser's estimate on the best design of n trials within
    ``radius`` of the minimiser: ``sigma^2 trace(H^-1) H^-1 / (n r^2)`` (H positive definite)."""
    H = np.atleast_2d(np.asarray(hessian, dtype=np.float64))
    inverse = np.linalg.inv(H)
    return sigma**2 * np.trace(inverse) * inverse / (n * radius**2)


def optimal_design(hessian, radius: float, n: int) -> np.ndarray:
    """Offsets (n, d) of the best design from the minimiser: ``+- radius v_k`` along H's
    eigenvectors v_k, about n (1/lambda_k) / sum_j (1/lambda_j) of them on each, signs alternating.
    With n a multiple of 2d and equal eigenvalues it is exactly balanced; otherwise the counts are
    rounded (largest remainders) and the design comes close to the bound."""
    values, vectors = np.linalg.eigh(np.atleast_2d(np.asarray(hessian, dtype=np.float64)))
    share = (1.0 / values) / np.sum(1.0 / values) * n
    counts = np.floor(share).astype(int)
    counts[np.argsort(counts - share)[: n - counts.sum()]] += 1
    offsets = [sign * radius * vectors[:, k] for k, c in enumerate(counts) for sign in np.resize([1.0, -1.0], c)]
    return np.asarray(offsets)


def median_norm(cov, draws: int = MEDIAN_DRAWS, seed: int = 0) -> float:
    """Median of |e| for e ~ N(0, cov), by Monte Carlo (fixed seed: the same figure every call)."""
    cov = np.atleast_2d(np.asarray(cov, dtype=np.float64))
    values, vectors = np.linalg.eigh(cov)
    e = np.random.default_rng(seed).standard_normal((draws, len(cov))) * np.sqrt(np.maximum(values, 0.0))
    return float(np.median(np.linalg.norm(e, axis=1)))


def hessian(cost: Callable[[np.ndarray], float], x, step: float = 1e-2) -> np.ndarray:
    """Hessian (d, d) of ``cost`` at x by central differences of the given step (symmetrised)."""
    x = np.asarray(x, dtype=np.float64)
    d = len(x)
    E = np.eye(d) * step
    f0 = cost(x)
    H = np.empty((d, d))
    for i in range(d):
        H[i, i] = (cost(x + E[i]) - 2 * f0 + cost(x - E[i])) / step**2
        for j in range(i):
            H[i, j] = H[j, i] = (cost(x + E[i] + E[j]) - cost(x + E[i] - E[j]) - cost(x - E[i] + E[j])
                                 + cost(x - E[i] - E[j])) / (4 * step**2)
    return H


def quadratic_radius(cost: Callable[[np.ndarray], float], centre, hessian_at_centre, sigma: float,
                     low, high, resolution: float = 0.005) -> float:
    """The radius within which the quadratic model ``cost(c) + lambda_k r^2 / 2`` of the cost along
    each eigenvector v_k of the Hessian (both signs) is within ``sigma`` of ``cost(c + r v_k)``:
    the smallest, over the 2d rays, of the first r (on a grid of ``resolution``) where it is not,
    or where the ray leaves the box [low, high]."""
    c = np.asarray(centre, dtype=np.float64)
    values, vectors = np.linalg.eigh(np.atleast_2d(np.asarray(hessian_at_centre, dtype=np.float64)))
    f0 = cost(c)
    steps = np.iinfo(np.int64).max  # the radius in steps of ``resolution``
    for lam, v in zip(values, vectors.T):
        for ray in (v, -v):
            k = 0
            while k < steps:
                r = (k + 1) * resolution
                x = c + r * ray
                if np.any(x < low) or np.any(x > high) or abs(cost(x) - f0 - 0.5 * lam * r**2) > sigma:
                    break
                k += 1
            steps = min(steps, k)
    return float(steps * resolution)
