"""Desired output trajectories y_d(t) as polynomials in t, with their derivatives."""

from __future__ import annotations

from math import factorial

import numpy as np


def quintic_coefficients(y0: float, yf: float, t_final: float) -> np.ndarray:
    """Coefficients (powers of t, ascending, length 6) of the rest-to-rest quintic.

    ``y(0) = y0``, ``y(t_final) = yf``, zero velocity and acceleration at both ends (the paper's
    reference, Sec. "Two-link Manipulator Example"): ``y = y0 + (yf - y0)(10 s^3 - 15 s^4 + 6 s^5)``
    with ``s = t / t_final``.
    """
    d = yf - y0
    return np.array([y0, 0.0, 0.0, 10.0 * d / t_final**3, -15.0 * d / t_final**4, 6.0 * d / t_final**5])


class PolynomialReference:
    """One polynomial per output: ``y_d,i(t) = sum_k coeffs[i, k] t^k``.

    Args:
        coeffs: (m, K) array, powers of t ascending (units of the output per s^k).
    """

    def __init__(self, coeffs: np.ndarray):
        coeffs = np.atleast_2d(np.asarray(coeffs, dtype=np.float64))
        if coeffs.ndim != 2 or not np.all(np.isfinite(coeffs)):
            raise ValueError(f"reference coefficients must be a finite (m, K) array, got shape {coeffs.shape}")
        self.coeffs = coeffs

    def derivative_table(self, max_order: int) -> np.ndarray:
        """(m, max_order + 1, K) table: ``[i, d, k]`` is the coefficient of t^k in y_d,i^(d)."""
        m, K = self.coeffs.shape
        table = np.zeros((m, max_order + 1, K))
        for d in range(max_order + 1):
            for k in range(d, K):
                table[:, d, k - d] = self.coeffs[:, k] * factorial(k) / factorial(k - d)
        return table

    def evaluate(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        """The ``order``-th derivative at times ``t`` (shape (T,)), returned as (T, m)."""
        table = self.derivative_table(order)[:, order, :]
        t = np.asarray(t, dtype=np.float64)
        return np.stack([np.polynomial.polynomial.polyval(t, c) for c in table], axis=-1)
