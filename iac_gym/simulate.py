"""One closed-loop trial: plant (true E) + ISS controller (E_hat) + cost, integrated together.

The trial integrates ``[z, J]`` (tracking errors and running cost) over ``[0, t_final]``. The
robust term ``-Bt^T P z ||Q||^2`` makes the error dynamics stiff: for the paper's arm the
fastest mode is about 3e3 1/s while the errors evolve over tenths of a second. Explicit methods
are then limited by stability, and near that limit they also lose accuracy (the stiff mode
tracks a moving slow manifold, as in Prothero-Robinson's problem): classical RK4 at 80% of its
stability limit is 1e-5 off in J. The trial therefore uses Rodas4 (Hairer and Wanner, Solving
ODEs II, Sec. IV.7), an L-stable, stiffly accurate Rosenbrock method of order 4 with an
embedded order-3 error estimate and standard step-size control on ``rtol``/``atol``: the step
follows the accuracy the trial needs, whatever the gains, Q or the system, and no dt is
hard-coded. Its Jacobian comes from the structure of the ISS closed loop (see ``jacobian``),
which needs only finite differences of the system's Q.

Integrating the errors rather than the state is the same ODE (``z' = xi' - xi_ref'``), but it
keeps ``z = 0`` exactly invariant when ``E_hat = E``.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from . import deprecations
from .control import ISSDesign
from .engine import layout
from .engine.cache import is_package_function
from .engine.kernel import compile_failure, entry, system_terms
from .reference import PolynomialReference
from .systems.base import ControlAffineSystem
from .validate import (
    check_array,
    check_finite,
    check_integer,
    check_nonnegative_finite,
    check_positive_finite,
    check_psd_matrix,
    real_array,
    real_number,
)

MAX_STEPS_LIMIT = 10**7
"""Largest step budget of a trial (``max_steps``), and largest ``t_final / max_step``. A trial
makes at most ``max_steps`` accepted steps and ``ATTEMPTS_PER_STEP * max_steps`` attempts. A step
of the paper's arm takes 6 to 11 microseconds (idle to loaded 2-core machine), one of an adapting
or model-error trial 100 to 200: 10^7 steps can be minutes of work, so every trial also stops
after its ``time_limit`` (``DEFAULT_TIME_LIMIT``, 60 s) of wall-clock time."""
ATTEMPTS_PER_STEP = layout.ATTEMPTS_PER_STEP
"""Step attempts (accepted and rejected) a trial may make per step of its ``max_steps`` budget."""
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


class TrialStatus(IntEnum):
    """How a trial ended. The compiled kernel uses the same integers (its ``STATUS_*`` constants).

    OK: reached t_final. DIVERGED: some |z_j| above ``divergence_threshold``, or the state or the
    closed loop's vector field not finite (e.g. a singular A(xi)). MAX_STEPS: ``max_steps``
    accepted steps, or ``ATTEMPTS_PER_STEP * max_steps`` step attempts (accepted and rejected),
    before t_final. RECORD_FULL: internal, never returned (records have room for every step).
    STEP_UNDERFLOW: steps rejected below 1e-12 t_final with finite error estimates (``rtol``/
    ``atol`` out of reach of double precision for the scale of z or J). COST_OVERFLOW: the cost J
    overflowed while z stayed finite (huge ``cost_weight``). MEASUREMENT_OVERFLOW: the measured
    (noisy) cost is not finite (huge ``noise_std``). MODEL_ERROR: the system's compiled
    functions raised an exception. TIME_LIMIT: the trial ran longer than its ``time_limit`` s of
    wall-clock time (a guard against pathological settings; unlike the others it depends on the
    machine).
    """

    OK = 0
    DIVERGED = 1
    MAX_STEPS = 2
    RECORD_FULL = 3
    STEP_UNDERFLOW = 4
    COST_OVERFLOW = 5
    MEASUREMENT_OVERFLOW = 6
    MODEL_ERROR = 7
    TIME_LIMIT = 8


STATUS_NAMES = tuple(s.name.lower() for s in TrialStatus)  # TrialResult.status: STATUS_NAMES[code]
_STATUS_ARRAY = np.array(STATUS_NAMES, dtype=object)  # BatchResult.status: 8 bytes per trial, not 4 per character

# Rodas4 (Hairer & Wanner), in the form (I/(h gamma) - J) k_i = f(t + c_i h, y + sum_j a_ij k_j)
#   + sum_j (C_ij / h) k_j + d_i h f_t;  y_new = y + sum_{j<5} a_5j k_j + k_5 + k_6;  error = k_6.
_GAMMA = 0.25
_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1.544, 0.0, 0.0, 0.0, 0.0],
    [0.9466785280815826, 0.2557011698983284, 0.0, 0.0, 0.0],
    [3.314825187068521, 2.896124015972201, 0.9986419139977817, 0.0, 0.0],
    [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 0.0],
    [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 1.0],
])
_C = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [-5.6688, 0.0, 0.0, 0.0, 0.0],
    [-2.430093356833875, -0.2063599157091915, 0.0, 0.0, 0.0],
    [-0.1073529058151375, -9.594562251023355, -20.47028614809616, 0.0, 0.0],
    [7.496443313967647, -10.24680431464352, -33.99990352819905, 11.7089089320616, 0.0],
    [8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136, -6.058818238834054],
])
_CT = np.array([0.0, 0.386, 0.21, 0.63, 1.0, 1.0])
_D = np.array([0.25, -0.1043, 0.1035, -0.0362, 0.0, 0.0])


@dataclass
class Trajectory:
    """Time series of one trial, T samples at the integrator's steps.

    Attributes:
        t: (T,) s. xi: (T, n) state. xi_ref: (T, n) reference and its derivatives in xi's layout.
        u: (T, m) control. cost: (T,) running cost J(t). z_dot: (T, n) error derivative.
        filtered_lhs: (T, m) ``x - Omega_0`` and filtered_regressor: (T, m, d) ``Omega^T``, the
            X-swapping identifier's filtered signals (adapting trials with filters; else None).
    """

    t: np.ndarray
    xi: np.ndarray
    xi_ref: np.ndarray
    u: np.ndarray
    cost: np.ndarray
    z_dot: np.ndarray
    filtered_lhs: np.ndarray | None = None
    filtered_regressor: np.ndarray | None = None

    @property
    def z(self) -> np.ndarray:
        """Tracking errors xi - xi_ref, (T, n)."""
        return self.xi - self.xi_ref


@dataclass
class TrialResult:
    """Outcome of one trial, or of B trials (``run_batch``, ``run_adaptive_batch``: then every
    field but ``trajectory`` and ``estimates`` is an array with a leading axis B).

    Attributes:
        J: the cost (eq. cost); finite whenever status is "ok". status: a name of
            ``STATUS_NAMES`` (see ``TrialStatus``), "ok" for a completed trial.
        n_steps: integrator steps taken. max_abs_z, final_z: (n,) the largest |z_j| and z at the end.
        J_measured: the cost from noisy samples when noise was requested, else None.
        saturated_fraction: with sampled-data control or input limits, the fraction of the trial
            with some input at its limit, else None.
        trajectory: the time series of a recorded trial, else None.
        theta_final: (d,) an adapting trial's estimate at t_final (on the box). gamma_final:
            (d, d) its least-squares gain Gamma at t_final, else the gain used. Both are their
            initial values if the trial failed with a non-finite state. None for a plain trial.
        estimates: a recorded adapting trial's estimate at every step, ``{"t": (T,) s,
            "theta_hat": (T, d)}`` (one trial, ``record=True``), else None.
    """

    J: float | np.ndarray
    status: str | np.ndarray
    n_steps: int | np.ndarray
    max_abs_z: np.ndarray
    final_z: np.ndarray
    J_measured: float | np.ndarray | None = None
    saturated_fraction: float | np.ndarray | None = None
    trajectory: Trajectory | None = None
    theta_final: np.ndarray | None = None
    gamma_final: np.ndarray | None = None
    estimates: dict | None = None

    max_abs_error = deprecations.old_property("max_abs_error", "max_abs_z")
    final_error = deprecations.old_property("final_error", "final_z")


@dataclass(frozen=True)
class Adaptation:
    """The fixed part of an adapting trial, validated once (``TrialSimulator.adaptation``).

    Attributes:
        basis: (d, m, p) the B_k of ``E_hat = sum_k theta_hat_k B_k``. low, high: (d,) the box.
        law: the kernel's ``LAW_*`` (0: no identifier, the estimate held). gain: (d, d) the
            gradient law's Gamma and least squares' default Gamma(0).
        ident: the kernel's ``Identifier``; plant: its ``Plant`` (with the model error).
        slots: ``adaptive_layout``'s (i_theta, i_omega0, i_omega, i_gamma, N).
    """

    basis: np.ndarray
    low: np.ndarray
    high: np.ndarray
    law: int
    gain: np.ndarray
    ident: layout.Identifier
    plant: layout.Plant
    slots: tuple

    @property
    def d(self) -> int:
        return self.basis.shape[0]


def check_measurement(noise_std, measurement_rate, t_final=None) -> tuple[float, float]:
    """Validate the measurement-noise settings; returns them as floats.

    noise_std >= 0 finite (units of z), measurement_rate > 0 finite (Hz), and, when the trial
    length ``t_final`` (s) is given, at most ``MAX_SAMPLES`` samples ``t_final * measurement_rate``.
    """
    noise_std = check_nonnegative_finite("noise_std", noise_std, "units of the errors")
    rate = real_number("measurement_rate", measurement_rate)
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"measurement_rate must be a positive number of Hz, got {measurement_rate!r}")
    if t_final is not None and check_positive_finite("t_final", t_final, "s") * rate > MAX_SAMPLES:
        raise ValueError(f"measurement_rate * t_final must be at most {MAX_SAMPLES:.0e} samples per trial, "
                         f"got measurement_rate={measurement_rate!r} Hz for t_final={t_final!r} s")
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
        raise ValueError(f"time_limit must be a positive number of s (inf: no limit), got {time_limit!r}")
    return v


def step_budget(max_steps, t_final: float, control_dt: float) -> int:
    """The step budget of a trial of ``t_final`` s held every ``control_dt`` s (``check_realism``'s;
    0: continuous control): ``max_steps``, or by default ``DEFAULT_MAX_STEPS`` plus one step per
    hold interval (at most ``MAX_STEPS_LIMIT``). An explicit ``max_steps`` below the number of
    intervals, which no trial could complete, is refused."""
    hold_intervals = int(round(t_final / control_dt)) if control_dt else 0
    if max_steps is None:
        return min(MAX_STEPS_LIMIT, DEFAULT_MAX_STEPS + hold_intervals)
    if max_steps < hold_intervals:
        raise ValueError(f"max_steps={max_steps} is below the {hold_intervals} hold intervals of control_rate * "
                         f"t_final (each is integrated on its own, in one step at least): raise max_steps or leave it "
                         f"None (the default covers the intervals), or lower control_rate")
    return max_steps


def check_integrator_options(t_final, rtol, atol, first_step, max_step, max_steps, divergence_threshold) -> dict:
    """Validate a trial's length and integrator settings (see ``TrialSimulator``); returns them
    as floats (``max_steps`` as an int, or None for the default budget). ``t_final / max_step``
    may not exceed ``MAX_STEPS_LIMIT``."""
    opts = dict(t_final=check_positive_finite("t_final", t_final, "s"),
                rtol=check_positive_finite("rtol", rtol), atol=check_positive_finite("atol", atol),
                first_step=check_positive_finite("first_step", first_step, "s"),
                max_step=check_positive_finite("max_step", max_step, "s"),
                max_steps=check_max_steps(max_steps),
                divergence_threshold=check_positive_finite("divergence_threshold", divergence_threshold))
    if opts["t_final"] / opts["max_step"] > MAX_STEPS_LIMIT:
        raise ValueError(f"t_final / max_step must be at most {MAX_STEPS_LIMIT:.0e} (steps per trial), got "
                         f"t_final={t_final!r} s, max_step={max_step!r} s")
    return opts


def check_realism(control_rate, noise_in_loop, input_limit, m: int, t_final: float) -> tuple:
    """Validate the sampled-data and input-limit options of ``TrialSimulator``.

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
                             f"got control_rate={control_rate!r} Hz for t_final={t_final!r} s")
        control_dt = t_final / intervals
    if not isinstance(noise_in_loop, (bool, np.bool_)):
        raise ValueError(f"noise_in_loop must be True or False, got {noise_in_loop!r}")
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
        raise ValueError(f"input_limit must be None, a positive number or {m} positive numbers, got {input_limit!r}")
    limit = np.broadcast_to(np.asarray(limit, dtype=np.float64), (m,)).copy()
    if not np.all(limit > 0):  # also refuses NaN
        raise ValueError(f"input_limit must be positive (inf: no limit), got {limit.tolist()}")
    return control_dt, bool(noise_in_loop), limit


DRY_RUN_TIMES = (0.0, 0.5, 1.0)
"""The times, as fractions of the trial's length, of the states on the reference at which a system's
own ``affine_terms`` is tried before any trial (``checked_terms``)."""
_UNWRITTEN = (-1.2345678901234567e300, 9.876543210987654e299)  # two fills: an entry equal to both was not written


def checked_terms(system: ControlAffineSystem, reference: PolynomialReference, t_final: float):
    """The compiled ``affine_terms`` of ``system`` (``iac_gym.engine.kernel.system_terms``), tried
    first unless it is one of the package's own systems (trusted, and compiled from the cache).

    The dry run, on the reference's states ``xi_ref(t)`` at ``DRY_RUN_TIMES`` of ``t_final``:
    the function is called in plain Python with ``xi`` and ``params`` read-only and ``b``, ``A``,
    ``Q`` numpy arrays of their shapes (so an undefined name, a wrong signature, a write outside the
    shapes or into ``xi`` raise there, where numba's compiled code would not check), twice with
    different fills (an entry it leaves unwritten is garbage in a trial); every entry must be
    finite and ``A`` non-singular there (the controller inverts A on the reference: with a
    singular A every trial would fail, and be reported as "diverged"). Then it is compiled for
    ``SYSTEM_SIGNATURE`` and called compiled on the same states. Any failure raises one
    ``ValueError`` naming ``affine_terms``, the state, the expected signature and shapes, and
    numba's own message for a function it cannot compile.
    """
    func = type(system).affine_terms
    py_func = getattr(func, "py_func", func)
    if not callable(py_func) or is_package_function(func):
        return system_terms(func)  # refuses what is no function; the package's own, as they are
    m, n, p = system.n_outputs, system.n_states, system.n_regressors
    params = np.array(system.params, dtype=np.float64).reshape(-1)
    where = f"affine_terms of {type(system).__name__} ({getattr(py_func, '__qualname__', py_func)!s})"
    contract = (f"expected a function affine_terms(xi, t, params, b, A, Q) in the subset of Python numba "
                f"compiles, reading xi ({n},), t (s) and params ({params.size},), writing every entry of b ({m},), "
                f"A ({m}, {m}) and Q ({p},) in place, returning nothing")

    def refuse(what: str, cause: BaseException | None = None):
        raise ValueError(f"{where}: {what}; {contract}") from cause

    try:
        inspect.signature(py_func).bind(*range(6))
    except TypeError:
        refuse(f"it takes {inspect.signature(py_func)}, not the 6 arguments (xi, t, params, b, A, Q)")
    except ValueError:  # no signature to inspect (a builtin): the calls below tell
        pass
    states = _reference_states(system, reference, t_final)
    for t, xi in states:
        at = f"called at t = {t:g} s on the reference, xi = {xi.tolist()},"
        outputs = []
        for fill in _UNWRITTEN:
            xi_ro, params_ro = xi.copy(), params.copy()
            xi_ro.flags.writeable = params_ro.flags.writeable = False
            b, A, Q = np.full(m, fill), np.full((m, m), fill), np.full(p, fill)
            try:
                with np.errstate(all="ignore"):
                    result = py_func(xi_ro, t, params_ro, b, A, Q)
            except Exception as exc:  # noqa: BLE001  (whatever the user's function raises, named)
                hint = (" (an index outside the shapes)" if isinstance(exc, IndexError) else
                        " (a write into xi or params)" if "read-only" in str(exc) else "")
                refuse(f"{at} it raised {type(exc).__name__}: {exc}{hint}", exc)
            if result is not None:
                refuse(f"{at} it returned {result!r}")
            outputs.append((b, A, Q))
        for name, first, second in zip("bAQ", *outputs):
            unwritten = np.argwhere((first == _UNWRITTEN[0]) & (second == _UNWRITTEN[1]))
            if unwritten.size:
                entries = ", ".join(f"{name}[{', '.join(map(str, index))}]" for index in unwritten.tolist())
                refuse(f"{at} it left {entries} unwritten")
            if not np.all(np.isfinite(first)):
                refuse(f"{at} it wrote a non-finite {name} = {first.tolist()}")
        A = outputs[0][1]
        singular = np.linalg.svd(A, compute_uv=False)
        if singular[-1] <= singular[0] * m * np.finfo(np.float64).eps:
            refuse(f"{at} it gave a singular A = {A.tolist()}: the controller inverts A(xi) (u = A^-1 (v_s - b) "
                   f"- ...), so A must be non-singular along the reference (every trial would fail)")
    try:
        terms = system_terms(func)  # compiled for the kernel's signature: what numba refuses, named
    except ValueError as exc:
        refuse(compile_failure(exc.__cause__), exc.__cause__)
    for t, xi in states:
        b, A, Q = np.empty(m), np.empty((m, m)), np.empty(p)
        try:
            terms(xi.copy(), t, params.copy(), b, A, Q)
        except Exception as exc:  # noqa: BLE001
            refuse(f"compiled and called at t = {t:g} s, xi = {xi.tolist()}, it raised {type(exc).__name__}: {exc}",
                   exc)
    return terms


def _reference_states(system: ControlAffineSystem, reference: PolynomialReference,
                      t_final: float) -> list[tuple[float, np.ndarray]]:
    """(t, xi_ref(t)) at ``DRY_RUN_TIMES`` of ``t_final``: each output's reference and its first
    r_i - 1 derivatives, in xi's layout."""
    rdeg = system.relative_degrees
    offsets = np.cumsum([0, *rdeg[:-1]])
    states = []
    for fraction in DRY_RUN_TIMES:
        t = float(fraction * t_final)
        xi = np.empty(system.n_states)
        for i, (off, r) in enumerate(zip(offsets, rdeg)):
            for d in range(r):
                xi[off + d] = reference.evaluate(np.array([t]), d)[0, i]
        states.append((t, xi))
    return states


def _writable(a) -> np.ndarray:
    """``a`` as a writable C-contiguous float64 array (a copy only when needed): the one layout the
    kernel is compiled for (a read-only array would be another type, and another compilation)."""
    return np.require(a, np.float64, ["C", "W"])


def _seed(value, name: str = "noise_seed") -> int:
    return check_integer(name, value, 0, 2**32 - 1)


class TrialSimulator:
    """Simulates closed-loop trials of one system under the ISS controller.

    Args:
        system: a ``ControlAffineSystem``.
        design: the ``ISSDesign`` (gains, At, Bt, P) for the system's relative degrees.
        reference: ``PolynomialReference`` with one polynomial per output.
        cost_weight: (n, n) symmetric PSD W; the cost is ``J = int_0^tf z^T W z dt``.
        t_final: trial length, s.
        xi0: initial state (n,); default zeros.
        rtol, atol: error-control tolerances of the integrator (relative; absolute, in the units of
            z and J). With the defaults J stays within about 3e-7 relative of a
            tight Radau solution on the paper's arm.
        first_step: initial step, s (the controller adapts it from there).
        max_step: largest step, s; ``t_final / max_step`` at most ``MAX_STEPS_LIMIT``.
        max_steps: a trial needing more steps (or more than ``ATTEMPTS_PER_STEP`` times as many
            attempts, rejected ones included) stops with status "max_steps"; an integer in
            [1, ``MAX_STEPS_LIMIT``], or None (the default): ``DEFAULT_MAX_STEPS`` plus one step per
            hold interval of ``control_rate``. An explicit budget below the number of hold
            intervals is refused.
        divergence_threshold: a trial with any |z_j| above it (or a non-finite state) stops
            with status "diverged".
        control_rate: None (the default: continuous control, the paper's), or the rate, Hz, of
            a sampled-data controller: at t_k = k / control_rate it measures z, and its input is
            held (zero-order hold) until the next sample while the plant stays continuous. Each
            hold interval is integrated on its own (the integrator restarts at every sample).
        noise_in_loop: with a control rate, the controller's samples carry the measurement
            noise of ``run``'s ``noise_std`` too (fresh draws; the cost's own samples as before).
        input_limit: None (default) or the plant's limits on |u_i| (units of u: N m for the
            arm's torques), a number or (m,): the input is clipped to them; results report the
            fraction of time some input is at its limit.
        time_limit: the wall-clock budget of each trial, s (None: ``DEFAULT_TIME_LIMIT``; inf:
            none): a trial running longer stops with status "time_limit".

    Raises:
        ValueError: naming the argument, for any invalid value or type. The work of a trial is
        bounded up front: at most ``max_steps`` accepted steps and ``ATTEMPTS_PER_STEP`` times
        as many attempts, ``MAX_SAMPLES`` measurement samples, ``MAX_RECORD_BYTES`` of records,
        and ``time_limit`` seconds.
    """

    def __init__(self, system: ControlAffineSystem, design: ISSDesign, reference: PolynomialReference,
                 cost_weight: np.ndarray, t_final: float, xi0: np.ndarray | None = None,
                 rtol: float = 1e-6, atol: float = 1e-8, first_step: float = 1e-4,
                 max_step: float = 0.1, max_steps: int | None = None,
                 divergence_threshold: float = 1e3, control_rate: float | None = None,
                 noise_in_loop: bool = False, input_limit=None, time_limit: float | None = None):
        for name, value, cls in (("system", system, ControlAffineSystem), ("design", design, ISSDesign),
                                 ("reference", reference, PolynomialReference)):
            if not isinstance(value, cls):
                raise ValueError(f"{name} must be a {cls.__name__}, got {value!r}")
        n, m = system.n_states, system.n_outputs
        if tuple(design.relative_degrees) != tuple(system.relative_degrees):
            raise ValueError("design and system have different relative degrees")
        if reference.coeffs.shape[0] != m:
            raise ValueError(f"reference must have {m} polynomials, got {reference.coeffs.shape[0]}")
        opts = check_integrator_options(t_final, rtol, atol, first_step, max_step, max_steps, divergence_threshold)
        self.system, self.design, self.reference = system, design, reference
        self.cost_weight = check_psd_matrix("cost_weight", cost_weight, (n, n))
        self.t_final = opts["t_final"]
        self.xi0 = np.zeros(n) if xi0 is None else check_array("xi0", xi0, (n,))
        self.rtol, self.atol = opts["rtol"], opts["atol"]
        self.first_step, self.max_step = opts["first_step"], opts["max_step"]
        self.divergence_threshold = opts["divergence_threshold"]
        self.time_limit = check_time_limit(time_limit)
        self._rdeg = np.asarray(system.relative_degrees, dtype=np.int64)
        self._dref = reference.derivative_table(int(self._rdeg.max()))
        self._terms = checked_terms(system, reference, self.t_final)
        self._constants = None
        self._tableau = layout.Tableau(a=_A, C=_C, c=_CT, d=_D, gamma=_GAMMA)
        self.control_rate, self.noise_in_loop, self.input_limit = control_rate, noise_in_loop, input_limit
        control_dt, in_loop, limit = check_realism(control_rate, noise_in_loop, input_limit, m, self.t_final)
        self.max_steps = step_budget(opts["max_steps"], self.t_final, control_dt)
        self._limited = control_rate is not None or input_limit is not None
        self._sopts = np.zeros(layout.N_SOPTS)
        self._sopts[layout.CONTROL_DT], self._sopts[layout.NOISE_IN_LOOP] = control_dt, float(in_loop)
        self._u_max = np.full(m, np.inf) if limit is None else _writable(limit)
        self._no_limit, self._continuous = np.full(m, np.inf), np.zeros(layout.N_SOPTS)  # for inspection, adapting
        p = system.n_regressors
        self._no_identifier = layout.Identifier(basis=np.zeros((0, m, p)), low=np.zeros(0), high=np.zeros(0),
                                                gain=np.zeros((0, 0)), law=layout.LAW_OFF, filter_pole=1.0,
                                                normalisation=0.0)
        self._nominal_plant = None  # the controller's model as the plant, built with the model's constants
        self._last_model = None  # the last trial's Model (rebuilt when true_E changes)
        self._option_arrays: dict = {}  # (noise_std, measurement_rate) -> (opts, iopts)
        self._no_records: dict = {}  # N -> empty Records
        self._y0 = np.append(self.xi0, 0.0)  # [z(0), J(0) = 0]; the kernel copies it

    def _options(self, noise_std, measurement_rate) -> tuple[np.ndarray, np.ndarray]:
        """The kernel's ``opts`` and ``iopts`` arrays (record off, noise seed 0), fresh copies."""
        cached = self._option_arrays.get((noise_std, measurement_rate)) if (
            type(noise_std) is float and type(measurement_rate) is float) else None  # validated when stored
        if cached is None:
            noise_std, rate = check_measurement(noise_std, measurement_rate, self.t_final)
            # Samples at k / rate, k = 0 .. round(t_final * rate), and at least the two ends.
            n_samples = max(int(round(self.t_final * rate)), 1) + 1
            opts = np.empty(layout.N_OPTS)
            opts[layout.T_FINAL], opts[layout.RTOL], opts[layout.ATOL] = self.t_final, self.rtol, self.atol
            opts[layout.FIRST_STEP], opts[layout.MAX_STEP] = self.first_step, self.max_step
            opts[layout.Z_LIMIT] = self.divergence_threshold
            opts[layout.NOISE_STD], opts[layout.SAMPLE_DT] = noise_std, self.t_final / (n_samples - 1)
            opts[layout.TIME_LIMIT] = self.time_limit
            iopts = np.zeros(layout.N_IOPTS, dtype=np.int64)
            iopts[layout.MAX_STEPS], iopts[layout.N_SAMPLES] = self.max_steps, n_samples
            if len(self._option_arrays) >= 64:
                self._option_arrays.clear()
            self._option_arrays[(noise_std, rate)] = cached = (opts, iopts)
        return cached[0].copy(), cached[1].copy()

    def _model(self, true_E: np.ndarray):
        """The kernel's ``Model``: every constant of the closed loop but the estimate."""
        if self._last_model is not None and np.array_equal(self._last_model.true_E, true_E):
            return self._last_model
        if self._constants is None:  # writable C arrays: the one layout the kernel is compiled for
            d = self.design
            fields = dict(params=self.system.params, dref=self._dref, rdeg=self._rdeg, offs=d.offsets,
                          K=d.gains_flat, P=d.P, W=self.cost_weight)
            self._constants = {k: np.require(v, v.dtype if v.dtype == np.int64 else np.float64, ["C", "W"])
                               for k, v in fields.items()}
        self._last_model = layout.Model(**self._constants, true_E=np.array(true_E, dtype=np.float64, order="C"))
        return self._last_model

    def _plant(self, params=None, viscous=None, coulomb=None, coulomb_speed: float = 1.0):
        """The kernel's ``Plant``: by default the controller's model itself (no model error)."""
        if params is None and viscous is None and coulomb is None:
            if self._nominal_plant is None:
                self._nominal_plant = self._plant(self.system.params, np.zeros(self.system.n_outputs),
                                                  np.zeros(self.system.n_outputs))
            return self._nominal_plant
        params = _writable(params)
        return layout.Plant(params=params, viscous=_writable(viscous),
                            coulomb=_writable(coulomb), coulomb_speed=float(coulomb_speed),
                            distinct=bool(not np.array_equal(params, self.system.params)))

    def _E(self, name: str, value) -> np.ndarray:
        return check_array(name, value, (self.system.n_outputs, self.system.n_regressors))

    def _E_batch(self, name: str, value) -> np.ndarray:
        """``value`` checked as B estimates of E, (B, m, p) finite real: a writable C float64 array."""
        m, p = self.system.n_outputs, self.system.n_regressors
        E = np.asarray(value)
        if E.ndim != 3 or E.shape[1:] != (m, p):
            raise ValueError(f"{name} must have shape (B, {m}, {p}), got {E.shape}")
        if E.dtype.kind not in "iuf":
            raise ValueError(f"{name} must be a real array, got dtype {E.dtype}")
        E = _writable(E)
        if not np.all(np.isfinite(E)):
            bad = np.flatnonzero(~np.all(np.isfinite(E.reshape(len(E), -1)), axis=1))
            raise ValueError(f"{name} must be finite; trials {bad.tolist()} are not")
        return E

    # -- one trial, recorded or not ----------------------------------------------------------------
    @deprecations.old_keywords(deprecations.SIMULATOR_ARGUMENTS)
    def run(self, true_E: np.ndarray, E_hat: np.ndarray, record: bool = False, noise_std: float = 0.0,
            measurement_rate: float = 1000.0, noise_seed: int = 0) -> TrialResult:
        """One trial with the plant's true ``true_E`` and the controller's ``E_hat`` (both m x p).

        With ``noise_std > 0`` the result's ``J_measured`` is the cost computed from the errors
        sampled at ``measurement_rate`` Hz (at least at 0 and t_final; at most ``MAX_SAMPLES``)
        with independent N(0, noise_std^2) noise on every sample (seeded by ``noise_seed``,
        0 <= seed < 2^32); ``J`` stays the exact cost.
        """
        return self._run(self._E("true_E", true_E), _writable(self._E("E_hat", E_hat)), bool(record), noise_std,
                         measurement_rate, _seed(noise_seed))

    def _run(self, true_E, E_hat, record, noise_std, measurement_rate, noise_seed) -> TrialResult:
        """``run`` for arguments already checked (E_hat a writable C float64 (m, p) array)."""
        opts, iopts = self._options(noise_std, measurement_rate)
        iopts[layout.NOISE_SEED] = noise_seed
        out, rec, max_abs_z = self._integrate(self._y0, opts, iopts, self._sopts, self._u_max, self._model(true_E),
                                              E_hat, self._no_identifier, self._plant(), record)
        J, status, steps, y, nrec, J_meas, saturated = out
        n = self.system.n_states
        trajectory = self._trajectory(rec, nrec) if record else None
        return self._result(J, STATUS_NAMES[status], steps, max_abs_z, y[:n], J_meas, saturated, opts,
                            trajectory=trajectory)

    def vector_size(self, adaptation: Adaptation | None = None) -> int:
        """N, the length of the integrated vector: the error states and J, or the slots of a trial
        adapting with ``adaptation``."""
        return self.system.n_states + 1 if adaptation is None else adaptation.slots[-1]

    def record_bytes(self, N: int) -> int:
        """The room a recorded trial of N integrated values reserves, bytes: ``max_steps + 1`` rows
        (one per accepted step and the start) of t, the vector and its derivative, the input."""
        return (self.max_steps + 1) * 8 * (1 + 2 * N + self.system.n_outputs)

    def check_record(self, N: int) -> None:
        """Raise ValueError, naming max_steps, if ``record_bytes(N)`` exceeds ``MAX_RECORD_BYTES``."""
        size = self.record_bytes(N)
        if size > MAX_RECORD_BYTES:
            raise ValueError(f"a recorded trial keeps every step: with max_steps={self.max_steps} it needs up to "
                             f"{size / 2**30:.3g} GiB, more than the {MAX_RECORD_BYTES / 2**30:g} GiB allowed; "
                             f"lower max_steps or do not record")

    def _integrate(self, y0, opts, iopts, sopts, u_max, model, E_hat, ident, plant, record: bool):
        """One kernel trial from y0, with records if asked (room for every step the budget allows,
        reserved once: the memory is touched only as steps are written): returns the kernel's
        outputs, the ``Records`` and max |z| (n,)."""
        m, N = self.system.n_outputs, y0.shape[0]
        iopts[layout.RECORD] = int(record)
        if record:
            self.check_record(N)
            cap = self.max_steps + 1
            rec = layout.Records(t=np.empty(cap), x=np.empty((cap, N)), f=np.empty((cap, N)), u=np.empty((cap, m)))
        else:  # never written: one empty set serves every unrecorded trial
            rec = self._no_records.get(N)
            if rec is None:
                rec = self._no_records[N] = layout.Records(t=np.empty(0), x=np.empty((0, N)), f=np.empty((0, N)),
                                                           u=np.empty((0, m)))
        max_abs_z = np.zeros(self.system.n_states)
        out = entry.trial(self._terms, y0, opts, iopts, sopts, u_max, model, E_hat, ident, plant, self._tableau,
                          rec, max_abs_z)
        return out, rec, max_abs_z

    def _result(self, J, status, steps, max_abs_z, final_z, J_meas, saturated, opts, **extra) -> TrialResult:
        """A ``TrialResult`` of one trial (kernel scalars) or of a batch (arrays over B)."""
        batch = isinstance(J, np.ndarray)
        noisy, limited = opts[layout.NOISE_STD] > 0, self._limited and saturated is not None
        # The integrand z^T W z is >= 0: a negative total is round-off of an exact zero (E_hat = E).
        return TrialResult(J=np.maximum(J, 0.0) if batch else max(float(J), 0.0), status=status,
                           n_steps=steps if batch else int(steps), max_abs_z=max_abs_z, final_z=final_z,
                           J_measured=(J_meas if batch else float(J_meas)) if noisy else None,
                           saturated_fraction=(saturated if batch else float(saturated)) if limited else None,
                           **extra)

    # -- a batch of trials -------------------------------------------------------------------------
    @deprecations.old_keywords(deprecations.SIMULATOR_ARGUMENTS)
    def run_batch(self, true_E: np.ndarray, E_hats: np.ndarray, noise_std: float = 0.0,
                  measurement_rate: float = 1000.0, noise_seeds=None) -> TrialResult:
        """``run`` for a batch of estimates ``E_hats`` (B, m, p) in one compiled pass over all cores.

        Each trial is exactly the one ``run`` computes for the same estimate and noise seed
        (``noise_seeds``, shape (B,)); memory is O(B) (no time series).
        """
        E_hats = self._E_batch("E_hats", E_hats)
        seeds = self._seeds(noise_seeds, E_hats.shape[0])
        return self._run_batch(self._E("true_E", true_E), E_hats, noise_std, measurement_rate, seeds)

    def _seeds(self, noise_seeds, B: int) -> np.ndarray:
        seeds = np.zeros(B, dtype=np.int64)
        if noise_seeds is not None:
            try:
                given = np.asarray(noise_seeds).reshape(-1)
            except ValueError:  # ragged
                raise ValueError(f"noise_seeds must be {B} integers, got {noise_seeds!r}") from None
            if given.size != B:
                raise ValueError(f"noise_seeds must have one seed per trial ({B}), got {given.size}")
            seeds[:] = [_seed(s, "noise_seeds") for s in given]
        return seeds

    def _run_batch(self, true_E, E_hats, noise_std, measurement_rate, seeds, adaptation=None, y0s=None):
        """B trials in parallel, arguments already checked; adapting with ``adaptation`` and the
        initial states ``y0s`` (B, N)."""
        B, n = E_hats.shape[0], self.system.n_states
        opts, iopts = self._options(noise_std, measurement_rate)
        if y0s is None:
            y0s = np.ascontiguousarray(np.broadcast_to(self._y0, (B, n + 1)))
        N = y0s.shape[1]
        out = layout.Output(J=np.empty(B), J_measured=np.empty(B), status=np.empty(B, dtype=np.int64),
                            steps=np.empty(B, dtype=np.int64), saturated=np.empty(B), max_abs_z=np.zeros((B, n)),
                            final=np.empty((B, N)))
        ident, plant = (self._no_identifier, self._plant()) if adaptation is None else (adaptation.ident,
                                                                                          adaptation.plant)
        sopts, u_max = (self._sopts, self._u_max) if adaptation is None else (self._continuous, self._no_limit)
        entry.trial_batch(self._terms, y0s, opts, iopts, sopts, u_max, seeds, self._model(true_E), E_hats, ident,
                          plant, self._tableau, out)
        extra = {} if adaptation is None else self._identifier_final(out.final, adaptation, y0s)
        return self._result(out.J, _STATUS_ARRAY[out.status], out.steps, out.max_abs_z, out.final[:, :n],
                            out.J_measured, out.saturated if adaptation is None else None, opts, **extra)

    # -- inspection --------------------------------------------------------------------------------
    def _point(self, t, z, true_E, E_hat):
        n = self.system.n_states
        x = np.zeros(n + 1)
        x[:n] = check_array("z", z, (n,))
        return check_finite("t", t), x, self._model(self._E("true_E", true_E)), _writable(self._E("E_hat", E_hat))

    @deprecations.old_keywords(deprecations.SIMULATOR_ARGUMENTS)
    def error_derivative(self, t: float, z: np.ndarray, true_E: np.ndarray, E_hat: np.ndarray):
        """The closed loop's vector field at one point, for inspection and tests (not the hot path).

        Returns ``(z_dot, u, q_sq)``: the error derivative (n,), the control (m,) and ||Q||^2 at
        time ``t`` (s) and tracking error ``z`` (n,).
        """
        t, x, model, E_hat = self._point(t, z, true_E, E_hat)
        dx, u, q_sq = entry.field_at(self._terms, t, x, self._continuous, self._no_limit, model, E_hat,
                                     self._no_identifier, self._plant())
        return dx[:-1], u, float(q_sq)

    @deprecations.old_keywords(deprecations.SIMULATOR_ARGUMENTS)
    def error_jacobian(self, t: float, z: np.ndarray, true_E: np.ndarray, E_hat: np.ndarray):
        """The Jacobian the integrator uses at one point (for tests): ``(jac, f_t)``.

        ``jac`` (n + 1, n + 1) is d[z', J']/d[z, J] and ``f_t`` (n + 1,) is d[z', J']/dt, both
        built from the ISS structure of the closed loop (see ``jacobian`` in ``iac_gym/engine/kernel.py``).
        """
        t, x, model, E_hat = self._point(t, z, true_E, E_hat)
        return entry.field_jacobian(self._terms, t, x, self._continuous, self._no_limit, model, E_hat,
                                    self._no_identifier, self._plant())

    def _trajectory(self, rec, nrec: int) -> Trajectory:
        """The time series of the first ``nrec`` records (their z and J columns)."""
        n = self.system.n_states
        t, x, f, u = rec.t[:nrec], rec.x[:nrec], rec.f[:nrec], rec.u[:nrec]
        xi_ref = np.empty((t.size, n))
        for i, (off, r) in enumerate(zip(self.design.offsets, self.system.relative_degrees)):
            for d in range(r):
                xi_ref[:, off + d] = self.reference.evaluate(t, d)[:, i]
        return Trajectory(t=t.copy(), xi=xi_ref + x[:, :n], xi_ref=xi_ref, u=u.copy(), cost=x[:, n].copy(),
                          z_dot=f[:, :n].copy())

    # -- adapting trials: the identifier's states after J ------------------------------------------
    def adaptation(self, basis: np.ndarray, low: np.ndarray, high: np.ndarray, identifier=None,
                   model_error=None) -> Adaptation:
        """The fixed part of adapting trials: the X-swapping identifier adapting
        ``E_hat(t) = sum_k theta_hat_k(t) B_k`` and/or a plant with model error (see
        ``iac_gym.adaptation``).

        Args:
            basis: (d, m, p) the B_k. low, high: (d,) the box of theta_hat, low < high.
            identifier: an ``XSwapping`` or None (no identifier: theta_hat held, for a plant with
                model error).
            model_error: a ``ModelError`` or None.
        """
        from .adaptation import ModelError, XSwapping

        m, n, p = self.system.n_outputs, self.system.n_states, self.system.n_regressors
        basis = np.ascontiguousarray(basis, dtype=np.float64)
        if basis.ndim != 3 or basis.shape[1:] != (m, p) or not np.all(np.isfinite(basis)):
            raise ValueError(f"basis must be a finite array of shape (d, {m}, {p}), got shape {basis.shape}")
        d = basis.shape[0]
        low, high = check_array("low", low, (d,)), check_array("high", high, (d,))
        if not np.all(low < high):
            raise ValueError("low must be below high in every entry")
        if identifier is not None and not isinstance(identifier, XSwapping):
            raise ValueError(f"identifier must be an XSwapping or None, got {identifier!r}")
        if model_error is not None and not isinstance(model_error, ModelError):
            raise ValueError(f"model_error must be a ModelError or None, got {model_error!r}")
        law = layout.LAW_OFF if identifier is None else identifier.law_code
        gain = np.eye(d) * (1.0 if identifier is None else identifier.gain)
        ident = layout.Identifier(basis=_writable(basis), low=_writable(low), high=_writable(high),
                                  gain=_writable(gain), law=int(law),
                                  filter_pole=1.0 if identifier is None else float(identifier.filter_pole),
                                  normalisation=0.0 if identifier is None else float(identifier.normalisation))
        error = ModelError() if model_error is None else model_error
        viscous, coulomb = error.friction(m)
        plant = self._plant(error.plant_params(self.system), viscous, coulomb, error.coulomb_speed)
        slots = tuple(int(v) for v in layout.adaptive_layout(n, m, d, law))
        return Adaptation(basis=basis, low=low, high=high, law=int(law), gain=gain, ident=ident, plant=plant,
                          slots=slots)

    def _adaptive_y0(self, adaptation: Adaptation, theta0, gamma0) -> np.ndarray:
        """The initial state of an adapting trial: z(0), J = 0, theta_hat(0) = ``theta0`` put on the
        box, the filters' Omega_0(0) = x(0) and Omega(0) = 0, least squares' Gamma(0) = ``gamma0``
        (symmetric positive definite; None: the identifier's gain)."""
        d, (i_theta, i_omega0, _, i_gamma, N) = adaptation.d, adaptation.slots
        theta0 = np.clip(check_array("theta0", theta0, (d,)), adaptation.low, adaptation.high)
        gamma0 = adaptation.gain if gamma0 is None else check_array("gamma0", gamma0, (d, d))
        if gamma0 is not adaptation.gain and not (np.allclose(gamma0, gamma0.T) and
                                                  np.all(np.linalg.eigvalsh(0.5 * (gamma0 + gamma0.T)) > 0)):
            raise ValueError("gamma0 must be symmetric positive definite")
        y0 = np.zeros(N)
        y0[:self.system.n_states] = self.xi0
        y0[i_theta:i_theta + d] = theta0
        if adaptation.law >= layout.LAW_FILTERS:
            for i, (off, r) in enumerate(zip(self.design.offsets, self.system.relative_degrees)):
                y0[i_omega0 + i] = self._dref[i, r - 1, 0] + self.xi0[off + r - 1]  # y_d^(r-1)(0) + z(0)
        if adaptation.law == layout.LAW_LEAST_SQUARES:
            y0[i_gamma:] = gamma0.reshape(-1)
        return y0

    def _identifier_final(self, final: np.ndarray, adaptation: Adaptation, y0: np.ndarray) -> dict:
        """``theta_final`` and ``gamma_final`` from the final states (N,) or (B, N) and the initial
        ones ``y0`` (the initial values where a trial ended with non-finite states)."""
        d, (i_theta, _, _, i_gamma, _) = adaptation.d, adaptation.slots
        theta = np.clip(final[..., i_theta:i_theta + d], adaptation.low, adaptation.high)
        theta0 = y0[..., i_theta:i_theta + d]
        if adaptation.law == layout.LAW_LEAST_SQUARES:
            gamma, gamma0 = final[..., i_gamma:].reshape(*final.shape[:-1], d, d), y0[..., i_gamma:].reshape(
                *y0.shape[:-1], d, d)
        else:
            gamma = gamma0 = np.broadcast_to(adaptation.gain, (*final.shape[:-1], d, d))
        ok = np.all(np.isfinite(theta), axis=-1) & np.all(np.isfinite(gamma), axis=(-2, -1))
        return dict(theta_final=np.where(ok[..., None], theta, theta0),
                    gamma_final=np.where(ok[..., None, None], gamma, gamma0))

    @deprecations.old_keywords(deprecations.SIMULATOR_ARGUMENTS)
    def run_adaptive(self, true_E: np.ndarray, adaptation: Adaptation, theta0: np.ndarray,
                     gamma0: np.ndarray | None = None, record: bool = False, noise_std: float = 0.0,
                     measurement_rate: float = 1000.0, noise_seed: int = 0) -> TrialResult:
        """One adapting trial (see ``adaptation``) from ``theta_hat(0) = theta0`` (d,) (put on the
        box) and, for least squares, ``Gamma(0) = gamma0`` (d, d) symmetric positive definite
        (default the identifier's gain times I).

        Returns a ``TrialResult`` with ``theta_final`` and ``gamma_final``; recorded
        (``record=True``), also ``estimates`` and a ``trajectory`` with the filtered signals
        (nothing is kept of the steps otherwise). ``record``, ``noise_std``,
        ``measurement_rate``, ``noise_seed``: as for ``run``.
        """
        if not isinstance(adaptation, Adaptation):
            raise ValueError(f"adaptation must be an Adaptation (TrialSimulator.adaptation), got {adaptation!r}")
        return self._run_adaptive(self._E("true_E", true_E), adaptation, self._adaptive_y0(adaptation, theta0, gamma0),
                                  bool(record), noise_std, measurement_rate, _seed(noise_seed))

    def _run_adaptive(self, true_E, adaptation: Adaptation, y0, record, noise_std, measurement_rate, noise_seed):
        m, n, p = self.system.n_outputs, self.system.n_states, self.system.n_regressors
        opts, iopts = self._options(noise_std, measurement_rate)
        iopts[layout.NOISE_SEED] = noise_seed
        out, rec, max_abs_z = self._integrate(y0, opts, iopts, self._continuous, self._no_limit, self._model(true_E),
                                              np.zeros((m, p)), adaptation.ident, adaptation.plant, record)
        J, status, steps, y, nrec, J_meas, _ = out
        d, (i_theta, i_omega0, i_omega, _, _) = adaptation.d, adaptation.slots
        x, t = rec.x[:nrec], rec.t[:nrec]
        trajectory = estimates = None
        if record:
            estimates = {"t": t.copy(), "theta_hat": x[:, i_theta:i_theta + d].copy()}
            trajectory = self._trajectory(rec, nrec)
            if adaptation.law >= layout.LAW_FILTERS:
                x_top = np.stack([self.reference.evaluate(t, r - 1)[:, i] + x[:, off + r - 1]
                                  for i, (off, r) in enumerate(zip(self.design.offsets, self.system.relative_degrees))],
                                 axis=1)
                trajectory.filtered_lhs = x_top - x[:, i_omega0:i_omega0 + m]
                trajectory.filtered_regressor = x[:, i_omega:i_omega + m * d].reshape(-1, m, d)
        return self._result(J, STATUS_NAMES[status], steps, max_abs_z, y[:n].copy(), J_meas, None, opts,
                            trajectory=trajectory, estimates=estimates, **self._identifier_final(y, adaptation, y0))

    @deprecations.old_keywords(deprecations.SIMULATOR_ARGUMENTS)
    def run_adaptive_batch(self, true_E: np.ndarray, adaptation: Adaptation, theta0s: np.ndarray,
                           gamma0s: np.ndarray | None = None, noise_std: float = 0.0,
                           measurement_rate: float = 1000.0, noise_seeds=None) -> TrialResult:
        """``run_adaptive`` for B trials in one compiled pass over all cores: ``theta0s`` (B, d),
        ``gamma0s`` (B, d, d) or None, ``noise_seeds`` (B,). Each trial is exactly the one
        ``run_adaptive`` computes; no time series (``estimates`` and ``trajectory`` are None)."""
        if not isinstance(adaptation, Adaptation):
            raise ValueError(f"adaptation must be an Adaptation (TrialSimulator.adaptation), got {adaptation!r}")
        theta0s = real_array("theta0s", theta0s)
        if theta0s.ndim != 2 or theta0s.shape[1] != adaptation.d:
            raise ValueError(f"theta0s must have shape (B, {adaptation.d}), got {theta0s.shape}")
        B = theta0s.shape[0]
        if gamma0s is not None:
            gamma0s = real_array("gamma0s", gamma0s)
            if gamma0s.shape != (B, adaptation.d, adaptation.d):
                raise ValueError(f"gamma0s must have shape ({B}, {adaptation.d}, {adaptation.d}), got {gamma0s.shape}")
        y0s = np.stack([self._adaptive_y0(adaptation, theta0s[k], None if gamma0s is None else gamma0s[k])
                        for k in range(B)])
        m, p = self.system.n_outputs, self.system.n_regressors
        return self._run_batch(self._E("true_E", true_E), np.zeros((B, m, p)), noise_std, measurement_rate,
                               self._seeds(noise_seeds, B), adaptation, y0s)
