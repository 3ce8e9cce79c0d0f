"""One closed-loop trial: plant (true E) + ISS controller (E_hat) + cost, integrated together.

``TrialSimulator`` is the Python face of the engine: it validates its arguments (with
``iac_gym.validate``, the package's one validation layer) and runs the trials through
``iac_gym.engine.trials.Trials``, which marshals them for the compiled kernel (the integrator
and its method are described in ``iac_gym.engine.kernel``). It returns one result type,
``TrialResult`` (scalars for one trial, arrays over B for a batch), whose ``status`` is a name
of ``STATUS_NAMES`` (``TrialStatus``).
"""

from __future__ import annotations

import inspect

import numpy as np

from . import deprecations
from .adaptation import ModelError, XSwapping
from .control import ISSDesign
from .engine.cache import is_package_function
from .engine.layout import STATUS_NAMES, TrialStatus
from .engine.results import Trajectory, TrialResult
from .engine.trials import Adaptation, Trials, writable
from .reference import PolynomialReference
from .systems.base import ControlAffineSystem, compile_failure, system_terms
from .validate import (
    check_array,
    check_batch,
    check_finite,
    check_measurement,
    check_psd_matrix,
    check_seed,
    check_seeds,
    check_trial_settings,
)

__all__ = ["DRY_RUN_TIMES", "STATUS_NAMES", "Adaptation", "TrialResult", "TrialSimulator", "TrialStatus", "Trajectory",
           "checked_terms"]


def _check_gamma0(name: str, value, d: int) -> np.ndarray:
    """A least-squares gain Gamma(0): (d, d) finite, symmetric positive definite."""
    gamma0 = check_array(name, value, (d, d))
    if not (np.allclose(gamma0, gamma0.T) and np.all(np.linalg.eigvalsh(0.5 * (gamma0 + gamma0.T)) > 0)):
        raise ValueError(f"{name} must be symmetric positive definite")
    return gamma0


DRY_RUN_TIMES = (0.0, 0.5, 1.0)
"""The times, as fractions of the trial's length, of the states on the reference at which a system's
own ``affine_terms`` is tried before any trial (``checked_terms``)."""
_UNWRITTEN = (-1.2345678901234567e300, 9.876543210987654e299)  # two fills: an entry equal to both was not written


def checked_terms(system: ControlAffineSystem, reference: PolynomialReference, t_final: float):
    """The compiled ``affine_terms`` of ``system`` (``iac_gym.systems.base.system_terms``), tried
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

    The bounds (``MAX_STEPS_LIMIT``, ``DEFAULT_MAX_STEPS``, ``DEFAULT_TIME_LIMIT``,
    ``MAX_SAMPLES``, ``MAX_RECORD_BYTES``) are ``iac_gym.validate``'s, ``ATTEMPTS_PER_STEP``
    ``iac_gym.engine.layout``'s.

    Attributes:
        trials: the ``Trials`` that run the kernel (validated parts, no checks of its own).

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
        settings = check_trial_settings(m, t_final, rtol, atol, first_step, max_step, max_steps, divergence_threshold,
                                        control_rate, noise_in_loop, input_limit, time_limit)
        cost_weight = check_psd_matrix("cost_weight", cost_weight, (n, n))
        xi0 = np.zeros(n) if xi0 is None else check_array("xi0", xi0, (n,))
        checked_terms(system, reference, settings.t_final)  # a system of the user's own: a dry run
        self.trials = Trials(system, design, reference, cost_weight, settings, xi0)
        self.system, self.design, self.reference = system, design, reference
        self.cost_weight, self.xi0 = cost_weight, xi0
        self.t_final, self.rtol, self.atol = settings.t_final, settings.rtol, settings.atol
        self.first_step, self.max_step, self.max_steps = settings.first_step, settings.max_step, settings.max_steps
        self.divergence_threshold, self.time_limit = settings.divergence_threshold, settings.time_limit
        self.control_rate, self.noise_in_loop, self.input_limit = control_rate, noise_in_loop, input_limit

    # -- the run's own arguments -------------------------------------------------------------------
    def _E(self, name: str, value) -> np.ndarray:
        return check_array(name, value, (self.system.n_outputs, self.system.n_regressors))

    def _noise(self, noise_std, measurement_rate) -> tuple[float, float]:
        return check_measurement(noise_std, measurement_rate, self.t_final)

    @staticmethod
    def _adaptation(adaptation) -> Adaptation:
        if not isinstance(adaptation, Adaptation):
            raise ValueError(f"adaptation must be an Adaptation (TrialSimulator.adaptation), got {adaptation!r}")
        return adaptation

    # -- plain trials ------------------------------------------------------------------------------
    @deprecations.old_keywords(deprecations.SIMULATOR_ARGUMENTS)
    def run(self, true_E: np.ndarray, E_hat: np.ndarray, record: bool = False, noise_std: float = 0.0,
            measurement_rate: float = 1000.0, noise_seed: int = 0) -> TrialResult:
        """One trial with the plant's true ``true_E`` and the controller's ``E_hat`` (both m x p).

        With ``noise_std > 0`` the result's ``J_measured`` is the cost computed from the errors
        sampled at ``measurement_rate`` Hz (at least at 0 and t_final; at most ``MAX_SAMPLES``)
        with independent N(0, noise_std^2) noise on every sample (seeded by ``noise_seed``,
        0 <= seed < 2^32); ``J`` stays the exact cost. ``record``: keep the time series
        (``TrialResult.trajectory``).
        """
        true_E, E_hat = self._E("true_E", true_E), self._E("E_hat", E_hat)
        noise_std, rate = self._noise(noise_std, measurement_rate)
        return self.trials.run(true_E, E_hat, bool(record), noise_std, rate, check_seed("noise_seed", noise_seed))

    @deprecations.old_keywords(deprecations.SIMULATOR_ARGUMENTS)
    def run_batch(self, true_E: np.ndarray, E_hats: np.ndarray, noise_std: float = 0.0,
                  measurement_rate: float = 1000.0, noise_seeds=None) -> TrialResult:
        """``run`` for a batch of estimates ``E_hats`` (B, m, p) on all cores.

        Each trial is exactly the one ``run`` computes for the same estimate and noise seed
        (``noise_seeds``, shape (B,)); memory is O(B) (no time series).
        """
        true_E = self._E("true_E", true_E)
        E_hats = check_batch("E_hats", E_hats, (self.system.n_outputs, self.system.n_regressors), "trials")
        noise_std, rate = self._noise(noise_std, measurement_rate)
        seeds = check_seeds("noise_seeds", noise_seeds, E_hats.shape[0])
        return self.trials.run_batch(true_E, E_hats, noise_std, rate, seeds)

    # -- inspection --------------------------------------------------------------------------------
    def _point(self, t, z, true_E, E_hat):
        return (check_finite("t", t), check_array("z", z, (self.system.n_states,)), self._E("true_E", true_E),
                writable(self._E("E_hat", E_hat)))

    @deprecations.old_keywords(deprecations.SIMULATOR_ARGUMENTS)
    def error_derivative(self, t: float, z: np.ndarray, true_E: np.ndarray, E_hat: np.ndarray):
        """The closed loop's vector field at one point, for inspection and tests (not the hot path).

        Returns ``(z_dot, u, q_sq)``: the error derivative (n,), the control (m,) and ||Q||^2 at
        time ``t`` (s) and tracking error ``z`` (n,).
        """
        return self.trials.field_at(*self._point(t, z, true_E, E_hat))

    @deprecations.old_keywords(deprecations.SIMULATOR_ARGUMENTS)
    def error_jacobian(self, t: float, z: np.ndarray, true_E: np.ndarray, E_hat: np.ndarray):
        """The Jacobian the integrator uses at one point (for tests): ``(jac, f_t)``.

        ``jac`` (n + 1, n + 1) is d[z', J']/d[z, J] and ``f_t`` (n + 1,) is d[z', J']/dt, both
        built from the ISS structure of the closed loop (see ``iss_jacobian`` in
        ``iac_gym/engine/kernel.py``).
        """
        return self.trials.jacobian_at(*self._point(t, z, true_E, E_hat))

    def vector_size(self, adaptation: Adaptation | None = None) -> int:
        """N, the length of the integrated vector: the error states and J, or the slots of a trial
        adapting with ``adaptation``."""
        return self.trials.vector_size(adaptation)

    def record_bytes(self, N: int) -> int:
        """The room a recorded trial of N integrated values reserves, bytes (``max_steps + 1`` rows
        of t, the vector and its derivative, the input)."""
        return self.trials.record_bytes(N)

    def check_record(self, N: int) -> None:
        """Raise ValueError, naming max_steps, if ``record_bytes(N)`` exceeds ``MAX_RECORD_BYTES``."""
        self.trials.check_record(N)

    # -- adapting trials ---------------------------------------------------------------------------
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
        m, p = self.system.n_outputs, self.system.n_regressors
        basis = check_batch("basis", basis, (m, p))
        d = basis.shape[0]
        low, high = check_array("low", low, (d,)), check_array("high", high, (d,))
        if not np.all(low < high):
            raise ValueError("low must be below high in every entry")
        if identifier is not None and not isinstance(identifier, XSwapping):
            raise ValueError(f"identifier must be an XSwapping or None, got {identifier!r}")
        if model_error is not None and not isinstance(model_error, ModelError):
            raise ValueError(f"model_error must be a ModelError or None, got {model_error!r}")
        if model_error is not None:
            model_error.friction(m)
            model_error.plant_params(self.system)
        return self.trials.adaptation(basis, low, high, identifier, model_error)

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
        adaptation = self._adaptation(adaptation)
        true_E = self._E("true_E", true_E)
        theta0 = check_array("theta0", theta0, (adaptation.d,))
        gamma0 = None if gamma0 is None else _check_gamma0("gamma0", gamma0, adaptation.d)[None]
        noise_std, rate = self._noise(noise_std, measurement_rate)
        seed = check_seed("noise_seed", noise_seed)
        y0 = self.trials.initial_states(adaptation, theta0[None], gamma0)
        return self.trials.run_adaptive(true_E, adaptation, y0, bool(record), noise_std, rate, seed)

    @deprecations.old_keywords(deprecations.SIMULATOR_ARGUMENTS)
    def run_adaptive_batch(self, true_E: np.ndarray, adaptation: Adaptation, theta0s: np.ndarray,
                           gamma0s: np.ndarray | None = None, noise_std: float = 0.0,
                           measurement_rate: float = 1000.0, noise_seeds=None) -> TrialResult:
        """``run_adaptive`` for B trials on all cores: ``theta0s`` (B, d), ``gamma0s`` (B, d, d) or
        None, ``noise_seeds`` (B,). Each trial is exactly the one ``run_adaptive`` computes; no
        time series (``estimates`` and ``trajectory`` are None)."""
        adaptation = self._adaptation(adaptation)
        true_E = self._E("true_E", true_E)
        theta0s = check_batch("theta0s", theta0s, (adaptation.d,), "trials")
        B = theta0s.shape[0]
        if gamma0s is not None:
            gamma0s = check_batch("gamma0s", gamma0s, (adaptation.d, adaptation.d), "trials")
            if gamma0s.shape[0] != B:
                raise ValueError(f"gamma0s must have shape ({B}, {adaptation.d}, {adaptation.d}), got {gamma0s.shape}")
            for k in range(B):
                _check_gamma0(f"gamma0s[{k}]", gamma0s[k], adaptation.d)
        noise_std, rate = self._noise(noise_std, measurement_rate)
        seeds = check_seeds("noise_seeds", noise_seeds, B)
        y0s = self.trials.initial_states(adaptation, theta0s, gamma0s)
        return self.trials.run_adaptive_batch(true_E, adaptation, y0s, noise_std, rate, seeds)
