"""Desired output trajectories y_d(t) as polynomials in t, with their derivatives."""

from __future__ import annotations

from math import factorial

import numpy as np

from .validate import check_positive_finite, real_array


def quintic_coefficients(y0: float, yf: float, t_final: float) -> np.ndarray:
    """Coefficients (powers of t, ascending, length 6) of the rest-to-rest quintic.

    ``y(0) = y0``, ``y(t_final) = yf``, zero velocity and acceleration at both ends (the paper's
    reference, Sec. "Two-link Manipulator Example"): ``y = y0 + (yf - y0)(10 s^3 - 15 s^4 + 6 s^5)``
    with ``s = t / t_final``.
    """
    d = yf - y0
    return np.array([y0, 0.0, 0.0, 10.0 * d / t_final**3, -15.0 * d / t_final**4, 6.0 * d / t_final**5])


def rest_to_rest(y_start, y_final, t_final: float) -> "PolynomialReference":
    """One rest-to-rest quintic per output from ``y_start`` to ``y_final`` (each (m,), units of the
    outputs) in ``t_final`` s (``quintic_coefficients``): a preset's reference.

    Raises:
        ValueError: naming ``y_start``, ``y_final`` or ``t_final``, for values that are not finite
            (or, for ``t_final``, not positive), or a ``t_final`` beyond what the quintic's
            coefficients can represent.
    """
    start, final = real_array("y_start", y_start).reshape(-1), real_array("y_final", y_final).reshape(-1)
    for name, value in (("y_start", start), ("y_final", final)):
        if not np.all(np.isfinite(value)):
            raise ValueError(f"{name} must be finite numbers (units of the outputs), got {value.tolist()}")
    if start.size != final.size or not start.size:
        raise ValueError(f"y_start and y_final must have one value per output each, got {start.size} and {final.size}")
    t_final = check_positive_finite("t_final", t_final, "s")
    try:
        coeffs = np.stack([quintic_coefficients(float(a), float(b), t_final) for a, b in zip(start, final)])
    except (OverflowError, ZeroDivisionError):
        coeffs = np.full((start.size, 6), np.inf)
    if not np.all(np.isfinite(coeffs)):
        raise ValueError(f"t_final must be a positive finite number of s within the range of the reference's "
                         f"quintic (its coefficients scale as 1/t_final^5), got {t_final!r}")
    return PolynomialReference(coeffs)


def preset_reference(config: dict, t_final: float | None = None) -> "PolynomialReference":
    """The reference of a system module's configuration (``y_start``, default 0, ``y_final`` and
    ``t_final``; see ``iac_gym.envs.spec_from_config``), over ``t_final`` s if given."""
    final = config["y_final"]
    return rest_to_rest(config.get("y_start", np.zeros(np.size(final))), final,
                        config["t_final"] if t_final is None else t_final)


MAX_COEFFICIENTS = 64
"""Most coefficients per polynomial (degree 63): every evaluation of the closed loop evaluates
each output's polynomial and its derivatives, so their length bounds the work of a trial."""


class PolynomialReference:
    """One polynomial per output: ``y_d,i(t) = sum_k coeffs[i, k] t^k``.

    Args:
        coeffs: (m, K) array of real numbers, powers of t ascending (units of the output per
            s^k), m >= 1 and 1 <= K <= ``MAX_COEFFICIENTS``; a flat sequence is one polynomial.

    Raises:
        ValueError: naming the reference, for anything but a finite (m, K) array of real numbers
            (bools, strings, complex numbers are refused), or one whose derivatives up to the
            order a simulator asks for (``derivative_table``) are not finite.
    """

    def __init__(self, coeffs):
        arr = real_array("reference coefficients", coeffs)
        if arr.ndim == 1:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[0] < 1 or not 1 <= arr.shape[1] <= MAX_COEFFICIENTS:
            raise ValueError(f"reference coefficients must be an (m, K) array with m >= 1 and 1 <= K <= "
                             f"{MAX_COEFFICIENTS}, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"reference coefficients must be finite, got {arr.tolist()}")
        arr.setflags(write=False)
        self.coeffs = arr

    def derivative_table(self, max_order: int) -> np.ndarray:
        """(m, max_order + 1, K) table: ``[i, d, k]`` is the coefficient of t^k in y_d,i^(d).

        Raises:
            ValueError: naming the reference, if a derivative's coefficient is not finite.
        """
        m, K = self.coeffs.shape
        table = np.zeros((m, max_order + 1, K))
        with np.errstate(over="ignore"):  # an overflow is refused below
            for d in range(max_order + 1):
                for k in range(d, K):
                    column = self.coeffs[:, k] * factorial(k) / factorial(k - d)  # K <= 64: finite factors
                    if not np.all(np.isfinite(column)):  # c k! beyond a float, c k! / (k - d)! perhaps not
                        column = self.coeffs[:, k] * float(factorial(k) // factorial(k - d))
                    table[:, d, k - d] = column
        if not np.all(np.isfinite(table)):
            raise ValueError(f"reference coefficients too large: a derivative up to order {max_order} of the "
                             f"reference is not finite")
        return table

    def evaluate(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        """The ``order``-th derivative at times ``t`` (shape (T,)), returned as (T, m)."""
        table = self.derivative_table(order)[:, order, :]
        t = np.asarray(t, dtype=np.float64)
        return np.stack([np.polynomial.polynomial.polyval(t, c) for c in table], axis=-1)
