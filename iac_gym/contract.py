"""The system contract: what a system of the paper's class hands the controller and the engine.

A system of the class ``y^(r) = b(xi) + A(xi) u + E Q(xi, t)`` with vector relative degree
``r = (r_1, ..., r_m)`` (each >= 1) has n = sum(r_i) states ``xi = [y_1, ..., y_1^(r_1 - 1),
y_2, ...]``, m outputs and inputs, and a regressor Q of length p. It is evaluated by one
function ``affine_terms(xi, t, params, b, A, Q)`` of the signature ``SYSTEM_SIGNATURE``, which
writes b (m,), A (m, m) and Q (p,) in place. This module imports nothing of the package: the
systems, the control law and the engine all build on it.
"""

from __future__ import annotations

import numbers

import numba

SYSTEM_SIGNATURE = numba.types.void(numba.float64[::1], numba.float64, numba.float64[::1], numba.float64[::1],
                                    numba.float64[:, ::1], numba.float64[::1])
"""The signature of a system's ``affine_terms(xi, t, params, b, A, Q)``: xi (>= n,) the state,
t (s), params the system's constants, and the outputs b (m,), A (m, m), Q (p,)."""

TERMS = numba.types.FunctionType(SYSTEM_SIGNATURE)
"""The type the compiled engine gives ``affine_terms``: a first-class function of
``SYSTEM_SIGNATURE`` (so one compiled engine serves every system)."""


def check_relative_degrees(relative_degrees) -> tuple[int, ...]:
    """A vector relative degree: a non-empty sequence of integers >= 1, as a tuple of ints.

    Raises:
        ValueError: anything else (booleans and non-integral numbers included).
    """
    try:
        rd = tuple(relative_degrees)
    except TypeError:
        rd = ()
    if not rd or any(isinstance(r, bool) or not isinstance(r, numbers.Integral) or r < 1 for r in rd):
        raise ValueError(f"relative_degrees must be a non-empty tuple of integers >= 1, got {relative_degrees!r}")
    return tuple(int(r) for r in rd)
