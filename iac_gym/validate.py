"""Validators of user input: each raises ``ValueError`` naming the argument, whatever its type.

Numbers must be real: Python and numpy real numbers (and 0-d numeric arrays) are accepted;
booleans, None, strings, complex numbers, dates and durations, and containers of them are refused
(numpy would otherwise turn ``True`` into 1.0, drop an imaginary part with only a warning, or
parse ``"0.3"``) with a ``ValueError`` that says which argument was wrong and what it must be.
Numbers too large for a float (``10**400``) are refused the same way, never with an
``OverflowError``. Messages show short reprs (an int of 400 digits, a long list are abridged).

Scalars: ``real_number``, ``check_finite``, ``check_positive_finite``,
``check_nonnegative_finite``, ``check_integer``. Arrays: ``real_array`` (any shape),
``check_array`` (a finite array of one shape), ``check_psd_matrix``, ``check_box`` (two bounds).
Labels: ``check_names``.
"""

from __future__ import annotations

import numbers
import reprlib

import numpy as np

_reprs = reprlib.Repr()
_reprs.maxlong, _reprs.maxstring, _reprs.maxother = 40, 40, 60
_repr = _reprs.repr  # short reprs in messages


def is_real(x) -> bool:
    """Whether ``x`` is one real number: not a bool, and not a numpy date or duration (np.timedelta64
    subclasses np.signedinteger, hence numbers.Real, but a duration is not a number here)."""
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_, np.timedelta64, np.datetime64))


def _scalar(value):
    """A 0-d numeric array's item; other values unchanged."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return value.item()
    return value


def real_number(name: str, value, requirement: str = "a real number") -> float:
    """``value`` as a float, if it is a real number (not bool); NaN and inf pass. A value that is
    not a number is refused with "``name`` must be ``requirement``", the caller's whole rule."""
    v = _scalar(value)
    if not is_real(v):
        raise ValueError(f"{name} must be {requirement}, got {_repr(value)}")
    try:
        return float(v)
    except OverflowError:
        raise ValueError(f"{name} must be a finite number, got {_repr(value)} (too large for a float)") from None


def check_finite(name: str, value) -> float:
    """A finite real number, as a float."""
    v = real_number(name, value, "a finite number")
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {_repr(value)}")
    return v


def check_positive_finite(name: str, value, unit: str = "") -> float:
    """A finite real number > 0, as a float; ``unit`` (e.g. "s") goes into the message."""
    requirement = f"a positive finite number{' of ' + unit if unit else ''}"
    v = real_number(name, value, requirement)
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be {requirement}, got {_repr(value)}")
    return v


def check_nonnegative_finite(name: str, value, unit: str = "") -> float:
    """A finite real number >= 0, as a float."""
    requirement = f"a finite number >= 0{' (' + unit + ')' if unit else ''}"
    v = real_number(name, value, requirement)
    if not (np.isfinite(v) and v >= 0):
        raise ValueError(f"{name} must be {requirement}, got {_repr(value)}")
    return v


def check_integer(name: str, value, low: int, high: int) -> int:
    """An integer in [low, high], as an int; integral floats (``1e5``) are accepted."""
    v = _scalar(value)
    if not is_real(v):
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {_repr(value)}")
    if not isinstance(v, numbers.Integral):
        v = float(v)  # a real number that is not too large for a float (else OverflowError below)
        if not (np.isfinite(v) and v == int(v)):
            raise ValueError(f"{name} must be an integer in [{low}, {high}], got {_repr(value)}")
    v = int(v)
    if not low <= v <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {_repr(value)}")
    return v


def real_array(name: str, value) -> np.ndarray:
    """``value`` as a new float64 array, refusing anything but real numbers (any shape; NaN and
    inf pass).

    Raises:
        ValueError: an entry is not a real number (bool, complex, str, None, datetime64, ...),
            or too large for a float64, or the nesting is ragged.
    """
    if isinstance(value, np.ndarray) and value.dtype.kind in "iuf":
        arr = value
    elif isinstance(value, np.ndarray) and value.dtype.kind in "mM":  # as objects these would become ints
        raise ValueError(f"{name} must hold real numbers (int or float), got an array of dtype {value.dtype}")
    else:
        try:
            arr = np.asarray(value, dtype=object)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be an array of real numbers, got {_repr(value)}") from exc
        for x in arr.flat:
            if not is_real(x):
                raise ValueError(f"{name} must hold real numbers (int or float), got {type(x).__name__} {_repr(x)}")
    try:
        return np.array(arr, dtype=np.float64, order="C")  # a copy (the caller may freeze it), C-contiguous
    except OverflowError as exc:
        raise ValueError(f"{name} must be finite; an entry is too large for a float: {_repr(value)}") from exc


def check_array(name: str, value, shape: tuple[int, ...], what: str = "") -> np.ndarray:
    """A finite float64 array of the given shape, a new C-contiguous one; ``what`` explains the
    entries in the message, e.g. " (one per joint)"."""
    arr = real_array(name, value)
    if arr.shape != tuple(shape):
        if len(shape) == 1:
            raise ValueError(f"{name} must have {shape[0]} entries{what}, got shape {arr.shape}")
        raise ValueError(f"{name} must have shape {tuple(shape)}{what}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {_repr(arr.tolist())}")
    return arr


def check_box(low_name: str, low, high_name: str, high, d: int, float32: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Two bounds (d,) each, finite, ``low < high`` entry by entry, with a finite width
    ``high - low`` (a uniform draw in the box needs it); with ``float32`` also within float32's
    range (the box of a ``gymnasium.spaces.Box`` of float32, which would otherwise be infinite)."""
    lo = check_array(low_name, low, (d,), " (one per parameter)")
    hi = check_array(high_name, high, (d,), " (one per parameter)")
    if float32:
        limit = float(np.finfo(np.float32).max)
        for name, arr in ((low_name, lo), (high_name, hi)):
            if np.any(np.abs(arr) > limit):
                raise ValueError(f"{name} must lie within float32's range (|{name}| <= {limit:.6g}, the action "
                                 f"space is float32), got {_repr(arr.tolist())}")
    if not np.all(lo < hi):
        raise ValueError(f"{low_name} must be below {high_name} in every entry, got {low_name}={_repr(lo.tolist())}, "
                         f"{high_name}={_repr(hi.tolist())}")
    with np.errstate(over="ignore"):
        width = hi - lo
    if not np.all(np.isfinite(width)):
        raise ValueError(f"{high_name} - {low_name} must be finite (the box's width is beyond a float), got "
                         f"{low_name}={_repr(lo.tolist())}, {high_name}={_repr(hi.tolist())}")
    return lo, hi


def check_psd_matrix(name: str, value, shape: tuple[int, int]) -> np.ndarray:
    """A finite symmetric positive semi-definite matrix (relative tolerance 1e-12)."""
    arr = real_array(name, value)
    if arr.shape != tuple(shape):
        raise ValueError(f"{name} must be a {shape[0]}x{shape[1]} matrix, got shape {arr.shape}")
    arr = check_array(name, arr, shape)  # finite
    scale = max(1.0, float(np.abs(arr).max(initial=0.0)))
    if not np.allclose(arr, arr.T, rtol=0.0, atol=1e-12 * scale):
        raise ValueError(f"{name} must be symmetric positive semi-definite; it is not symmetric: {arr.tolist()}")
    eig = np.linalg.eigvalsh(arr)
    if eig.size and eig.min() < -1e-12 * scale:
        raise ValueError(f"{name} must be symmetric positive semi-definite; its eigenvalues are {eig.tolist()}")
    return arr


def check_names(name: str, value, size: int, default: str) -> tuple[str, ...]:
    """``size`` strings (labels or units); None gives ``default.format(i)`` for i = 1..size, and
    one string stands for all ``size``."""
    if value is None:
        return tuple(default.format(i + 1) for i in range(size))
    if isinstance(value, str):
        value = (value,) * size
    try:
        value = tuple(value)
    except TypeError:
        raise ValueError(f"{name} must be {size} strings, got {_repr(value)}") from None
    if len(value) != size or not all(isinstance(v, str) for v in value):
        raise ValueError(f"{name} must be {size} strings, got {_repr(value)}")
    return value
