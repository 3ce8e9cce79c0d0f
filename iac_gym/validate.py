"""Validators of user input: each raises ``ValueError`` naming the argument, whatever its type.

Numbers must be real: Python and numpy real numbers (and 0-d numeric arrays) are accepted;
booleans, None, strings, complex numbers, dates and durations, and containers of them are refused
(numpy would otherwise turn ``True`` into 1.0, drop an imaginary part with only a warning, or
parse ``"0.3"``) with a ``ValueError`` that says which argument was wrong and what it must be.
Numbers too large for a float (``10**400``) are refused the same way, never with an
``OverflowError``. Messages show short reprs (an int of 400 digits, a long list are abridged).

Scalars: ``real_number``, ``check_finite``, ``check_positive_finite``,
``check_nonnegative_finite``, ``check_integer``, ``check_seed``. Arrays: ``real_array`` (any
shape), ``check_array`` (a finite array of one shape), ``check_batch`` (B finite arrays of one
shape), ``check_psd_matrix``, ``check_box`` (two bounds). Labels: ``check_names``.

A trial's settings: ``check_trial_settings`` (the integrator, sampled-data control, input
limits, the work bounds) gives a ``TrialSettings``, ``check_measurement`` the measured cost's
noise and rate. The bounds below keep the work of every trial bounded up front.

This is the package's one validation layer: the boundaries (``TrialSimulator``'s arguments, an
``ISSBanditSpec``, ``reset`` options, an action) call these, and everything below them takes
the values they return without checking them again.
"""

from __future__ import annotations

import numbers
import reprlib
from dataclasses import dataclass

import numpy as np

MAX_STEPS_LIMIT = 10**7
"""Largest step budget of a trial (``max_steps``), and largest ``t_final / max_step``. A trial
makes at most ``max_steps`` accepted steps and ``ATTEMPTS_PER_STEP`` (4) times as many attempts.
A step of the paper's arm takes 6 to 11 microseconds (idle to loaded 2-core machine), one of an
adapting or model-error trial 100 to 200: 10^7 steps can be minutes of work, so every trial also
stops after its ``time_limit`` (``DEFAULT_TIME_LIMIT``, 60 s) of wall-clock time."""
DEFAULT_MAX_STEPS = 100_000
"""The step budget of a continuous trial when ``max_steps`` is None; a sampled-data trial adds
one step per hold interval (every interval is integrated on its own)."""
DEFAULT_TIME_LIMIT = 60.0
"""The wall-clock budget of a trial, s, when ``time_limit`` is not given: whatever the system,
the state's size or the step budget, a trial stops after this long (status "time_limit")."""
MAX_SAMPLES = 10**7
"""Largest number of measurement samples per trial, ``t_final * measurement_rate`` (about 1 s)."""
MAX_RECORD_BYTES = 2**30
"""Largest size of a recorded trial's time series (room for ``max_steps + 1`` rows of t, the
integrated vector and its derivative, the input): a recorded trial needs
``(max_steps + 1) * 8 * (1 + 2 N + m)`` bytes at most, N the length of its integrated vector."""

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


def check_integer(name: str, value, low: int, high: int | None, integral_floats: bool = True) -> int:
    """An integer in [low, high] (high None: no upper bound), as an int; integral floats (``1e5``)
    are accepted unless ``integral_floats`` is False (counts and seeds: ``2.0`` is refused)."""
    bounds = f"an integer in [{low}, {high}]" if high is not None else f"an integer >= {low}"
    v = _scalar(value)
    if not is_real(v) or (not integral_floats and not isinstance(v, numbers.Integral)):
        raise ValueError(f"{name} must be {bounds}, got {_repr(value)}")
    if not isinstance(v, numbers.Integral):
        v = float(v)  # a real number that is not too large for a float (else OverflowError below)
        if not (np.isfinite(v) and v == int(v)):
            raise ValueError(f"{name} must be {bounds}, got {_repr(value)}")
    v = int(v)
    if v < low or (high is not None and v > high):
        raise ValueError(f"{name} must be {bounds}, got {_repr(value)}")
    return v


def check_rng_seed(name: str, value) -> int | None:
    """None (fresh entropy) or a random generator's seed, an integer >= 0 of any size (no float)."""
    return None if value is None else check_integer(name, value, 0, None, integral_floats=False)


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


def check_seed(name: str, value) -> int:
    """A noise seed: an integer in [0, 2^32), as an int."""
    return check_integer(name, value, 0, 2**32 - 1)


def check_seeds(name: str, value, size: int) -> np.ndarray:
    """None (all 0) or ``size`` noise seeds (see ``check_seed``), as an int64 array (size,)."""
    seeds = np.zeros(size, dtype=np.int64)
    if value is not None:
        try:
            given = np.asarray(value).reshape(-1)
        except ValueError:  # ragged
            raise ValueError(f"{name} must be {size} integers, got {_repr(value)}") from None
        if given.size != size:
            raise ValueError(f"{name} must have one seed per trial ({size}), got {given.size}")
        seeds[:] = [check_seed(name, s) for s in given]
    return seeds


def check_batch(name: str, value, shape: tuple[int, ...], items: str = "rows") -> np.ndarray:
    """B finite real arrays of one ``shape``: a new C float64 array ``(B, *shape)``, B >= 1; the
    ``items`` (e.g. "trials") that are not finite are named by their index."""
    arr = real_array(name, value)
    if arr.ndim != len(shape) + 1 or arr.shape[1:] != tuple(shape) or arr.shape[0] < 1:
        raise ValueError(f"{name} must have shape (B, {', '.join(map(str, shape))}), B >= 1, got {arr.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(arr.reshape(arr.shape[0], -1)), axis=1))
    if bad.size:
        raise ValueError(f"{name} must be finite; {items} {bad.tolist()} are not")
    return arr


def check_measurement(noise_std, measurement_rate, t_final=None) -> tuple[float, float]:
    """Validate the measurement-noise settings; returns them as floats.

    noise_std >= 0 finite (units of z), measurement_rate > 0 finite (Hz), and, when the trial
    length ``t_final`` (s) is given, at most ``MAX_SAMPLES`` samples ``t_final * measurement_rate``.
    """
    noise_std = check_nonnegative_finite("noise_std", noise_std, "units of the errors")
    rate = real_number("measurement_rate", measurement_rate)
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"measurement_rate must be a positive number of Hz, got {_repr(measurement_rate)}")
    if t_final is not None and check_positive_finite("t_final", t_final, "s") * rate > MAX_SAMPLES:
        raise ValueError(f"measurement_rate * t_final must be at most {MAX_SAMPLES:.0e} samples per trial, "
                         f"got measurement_rate={_repr(measurement_rate)} Hz for t_final={_repr(t_final)} s")
    return noise_std, rate


def check_max_steps(max_steps) -> int | None:
    """None (the default budget) or an integer in [1, ``MAX_STEPS_LIMIT``]."""
    return None if max_steps is None else check_integer("max_steps", max_steps, 1, MAX_STEPS_LIMIT)


def check_time_limit(time_limit) -> float:
    """None (``DEFAULT_TIME_LIMIT``) or a positive number of seconds (inf: no limit), as a float."""
    if time_limit is None:
        return DEFAULT_TIME_LIMIT
    v = real_number("time_limit", time_limit, "a positive number of s (inf: no limit)")
    if not v > 0:  # also refuses NaN
        raise ValueError(f"time_limit must be a positive number of s (inf: no limit), got {_repr(time_limit)}")
    return v


def step_budget(max_steps: int | None, t_final: float, control_dt: float) -> int:
    """The step budget of a trial of ``t_final`` s held every ``control_dt`` s (0: continuous
    control): ``max_steps``, or by default ``DEFAULT_MAX_STEPS`` plus one step per hold interval
    (at most ``MAX_STEPS_LIMIT``). An explicit ``max_steps`` below the number of intervals, which
    no trial could complete, is refused."""
    hold_intervals = int(round(t_final / control_dt)) if control_dt else 0
    if max_steps is None:
        return min(MAX_STEPS_LIMIT, DEFAULT_MAX_STEPS + hold_intervals)
    if max_steps < hold_intervals:
        raise ValueError(f"max_steps={max_steps} is below the {hold_intervals} hold intervals of control_rate * "
                         f"t_final (each is integrated on its own, in one step at least): raise max_steps or leave it "
                         f"None (the default covers the intervals), or lower control_rate")
    return max_steps


def check_realism(control_rate, noise_in_loop, input_limit, m: int, t_final: float) -> tuple:
    """Validate the sampled-data and input-limit options of a trial of ``t_final`` s, m inputs.

    control_rate: None (continuous control) or a rate in Hz with ``t_final * control_rate`` a
    whole number of hold intervals in [1, ``MAX_SAMPLES``] (rounded to the nearest, as the cost
    samples are). noise_in_loop: a bool, True only with a control rate. input_limit: None or
    positive limits on |u_i| (a number for every output, or (m,); inf means none). Returns
    (control_dt in s or 0.0, noise_in_loop, input_limit (m,) or None).
    """
    control_dt = 0.0
    if control_rate is not None:
        rate = check_positive_finite("control_rate", control_rate, "Hz")
        product = t_final * rate  # inf when beyond a float: refused below, never rounded to an int
        intervals = int(round(product)) if product <= MAX_SAMPLES else MAX_SAMPLES + 1
        if not 1 <= intervals <= MAX_SAMPLES:
            raise ValueError(f"control_rate * t_final must be between 1 and {MAX_SAMPLES:.0e} hold intervals, "
                             f"got control_rate={_repr(control_rate)} Hz for t_final={_repr(t_final)} s")
        control_dt = t_final / intervals
    if not isinstance(noise_in_loop, (bool, np.bool_)):
        raise ValueError(f"noise_in_loop must be True or False, got {_repr(noise_in_loop)}")
    if noise_in_loop and control_rate is None:
        raise ValueError("noise_in_loop needs a control_rate (a noisy continuous feedback would need a "
                         "stochastic integrator)")
    if input_limit is None:
        return control_dt, bool(noise_in_loop), None
    try:
        limit = np.asarray(input_limit)
    except (TypeError, ValueError):
        limit = np.asarray(None)
    if limit.dtype.kind not in "iuf" or limit.shape not in ((), (m,)):
        raise ValueError(f"input_limit must be None, a positive number or {m} positive numbers, got "
                         f"{_repr(input_limit)}")
    limit = np.broadcast_to(np.asarray(limit, dtype=np.float64), (m,)).copy()
    if not np.all(limit > 0):  # also refuses NaN
        raise ValueError(f"input_limit must be positive (inf: no limit), got {limit.tolist()}")
    return control_dt, bool(noise_in_loop), limit


@dataclass(frozen=True)
class TrialSettings:
    """A trial's validated settings (``check_trial_settings``): floats unless marked.

    Attributes:
        t_final: s. rtol, atol: the error control's tolerances (atol in the units of z and J).
        first_step, max_step: s. max_steps (int): the step budget, resolved (``step_budget``).
        divergence_threshold: units of z. time_limit: s (inf: none).
        control_rate: Hz or None (continuous control), as given. control_dt: its hold interval,
            s (0.0: continuous). noise_in_loop (bool). input_limit: (m,) read-only, or None.
    """

    t_final: float
    rtol: float
    atol: float
    first_step: float
    max_step: float
    max_steps: int
    divergence_threshold: float
    time_limit: float
    control_rate: float | None
    control_dt: float
    noise_in_loop: bool
    input_limit: np.ndarray | None

    @property
    def limited(self) -> bool:
        """Whether trials have sampled-data control or input limits."""
        return self.control_rate is not None or self.input_limit is not None


def check_trial_settings(m: int, t_final, rtol=1e-6, atol=1e-8, first_step=1e-4, max_step=0.1, max_steps=None,
                         divergence_threshold=1e3, control_rate=None, noise_in_loop=False, input_limit=None,
                         time_limit=None) -> TrialSettings:
    """Validate a trial's length, integrator settings, sampled-data control and input limits for a
    system of m inputs (see ``iac_gym.simulate.TrialSimulator`` for each); ``t_final / max_step``
    may not exceed ``MAX_STEPS_LIMIT``.

    Raises:
        ValueError: naming the argument.
    """
    t_final = check_positive_finite("t_final", t_final, "s")
    max_step = check_positive_finite("max_step", max_step, "s")
    values = dict(rtol=check_positive_finite("rtol", rtol), atol=check_positive_finite("atol", atol),
                  first_step=check_positive_finite("first_step", first_step, "s"),
                  divergence_threshold=check_positive_finite("divergence_threshold", divergence_threshold))
    if t_final / max_step > MAX_STEPS_LIMIT:
        raise ValueError(f"t_final / max_step must be at most {MAX_STEPS_LIMIT:.0e} (steps per trial), got "
                         f"t_final={_repr(t_final)} s, max_step={_repr(max_step)} s")
    budget = check_max_steps(max_steps)
    limit_time = check_time_limit(time_limit)
    control_dt, in_loop, limit = check_realism(control_rate, noise_in_loop, input_limit, m, t_final)
    if limit is not None:
        limit.setflags(write=False)
    return TrialSettings(t_final=t_final, max_step=max_step, max_steps=step_budget(budget, t_final, control_dt),
                         time_limit=limit_time, control_rate=None if control_rate is None else float(control_rate),
                         control_dt=control_dt, noise_in_loop=in_loop, input_limit=limit, **values)
