"""The kernel's marshalling: the trials of one closed loop as the compiled kernel runs them.

``Trials`` holds a closed loop's validated parts (system, ISS design, reference, cost weight,
``TrialSettings``, initial state) and builds the kernel's bundles (``iac_gym.engine.layout``)
from them, once where they are constant; each ``run*`` method calls ``kernel.entry.run`` and
turns its ``Output`` into a ``TrialResult``. Nothing here validates its arguments: the callers
(``iac_gym.simulate.TrialSimulator``, the environments' ``TrialCore``) pass values that their
boundary has checked (``iac_gym.validate``).

A batch of B trials runs as slices of one call, in threads (the kernel releases the GIL): up to
``batch_threads()`` at once, each trial exactly the one a single call computes.
"""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..adaptation import ModelError
from ..systems.base import system_terms
from ..validate import MAX_RECORD_BYTES
from . import layout
from .kernel import entry, function_addresses
from .results import Trajectory, TrialResult

_STATUS_ARRAY = np.array(layout.STATUS_NAMES, dtype=object)  # a batch's status: 8 bytes per trial


def writable(a) -> np.ndarray:
    """``a`` as a writable C-contiguous float64 array (a copy only when needed): the one layout the
    kernel is compiled for (a read-only array would be another type, and another compilation)."""
    return np.require(a, np.float64, ["C", "W"])


@functools.cache
def batch_threads() -> int:
    """Threads a batch runs on: ``NUMBA_NUM_THREADS`` if set, else the cores this process may use
    (read once per process)."""
    value = os.environ.get("NUMBA_NUM_THREADS", "")
    if value.isdigit() and int(value) > 0:
        return int(value)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


_POOLS: dict = {}  # threads -> the executor


def _pool(threads: int) -> ThreadPoolExecutor:
    pool = _POOLS.get(threads)
    if pool is None:
        pool = _POOLS[threads] = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="iac_gym-trials")
    return pool


def run_kernel(terms, problem, limits, adapt, options, out, rec) -> None:
    """``kernel.entry.run`` over all B trials of ``problem``: in one call, or in slices on
    ``batch_threads()`` threads (about four slices per thread, so that fast and slow trials even
    out)."""
    B = problem.y0.shape[0]
    native = entry.run.native(terms, problem, limits, adapt, options, out, rec, 0, B)  # compiles if needed
    threads = 1 if B == 1 else min(batch_threads(), B)
    if threads <= 1:
        native(terms, problem, limits, adapt, options, out, rec, 0, B)
        return
    cuts = np.linspace(0, B, min(B, 4 * threads) + 1).round().astype(int)
    futures = [_pool(threads).submit(native, terms, problem, limits, adapt, options, out, rec, int(a), int(b))
               for a, b in zip(cuts[:-1], cuts[1:]) if b > a]
    for future in futures:
        future.result()


@dataclass(frozen=True)
class Adaptation:
    """The fixed part of an adapting trial (``Trials.adaptation``).

    Attributes:
        basis: (d, m, p) the B_k of ``E_hat = sum_k theta_hat_k B_k``. low, high: (d,) the box.
        law: the kernel's ``LAW_*`` (0: no identifier, the estimate held). gain: (d, d) the
            gradient law's Gamma and least squares' default Gamma(0).
        bundle: the kernel's ``Adaptive`` (its ``Identifier`` and ``Plant``, with the model error).
        slots: ``adaptive_layout``'s (i_theta, i_omega0, i_omega, i_gamma, N).
    """

    basis: np.ndarray
    low: np.ndarray
    high: np.ndarray
    law: int
    gain: np.ndarray
    bundle: layout.Adaptive
    slots: tuple

    @property
    def d(self) -> int:
        return self.basis.shape[0]


class Trials:
    """The trials of one closed loop, from validated parts.

    Args:
        system: a ``ControlAffineSystem``. design: its ``ISSDesign``. reference: a
            ``PolynomialReference`` (m polynomials). cost_weight: (n, n) symmetric PSD W.
        settings: a ``TrialSettings`` (``iac_gym.validate.check_trial_settings``).
        xi0: (n,) the initial state.

    Every method takes checked values: estimates as writable C float64 arrays of the right
    shapes, noise settings as floats that ``check_measurement`` accepts, seeds as ints in
    [0, 2^32).
    """

    def __init__(self, system, design, reference, cost_weight: np.ndarray, settings, xi0: np.ndarray):
        self.system, self.design, self.reference, self.settings = system, design, reference, settings
        self.cost_weight, self.xi0 = cost_weight, xi0
        m = system.n_outputs
        self._rdeg = np.asarray(system.relative_degrees, dtype=np.int64)
        self._dref = reference.derivative_table(int(self._rdeg.max()))
        self._function = system_terms(type(system).affine_terms)  # kept alive: the kernel calls its code
        self._terms = function_addresses(self._function)
        self._limits = None
        if settings.limited:
            u_max = np.full(m, np.inf) if settings.input_limit is None else writable(settings.input_limit.copy())
            self._limits = layout.Limits(u_max=u_max, control_dt=float(settings.control_dt),
                                         noise_in_loop=bool(settings.noise_in_loop))
        self._constants = None
        self._last_model = None  # the last trial's Model (rebuilt when true_E changes)
        self._nominal_plant = None
        self._options: dict = {}  # (noise_std, rate, record) -> Options
        self._no_records: dict = {}  # N -> empty Records
        self._y0 = np.append(xi0, 0.0)[None, :]  # [z(0), J(0) = 0] of one trial; the kernel copies it

    @property
    def max_steps(self) -> int:
        """A trial's step budget (``TrialSettings.max_steps``)."""
        return self.settings.max_steps

    # -- the kernel's bundles ----------------------------------------------------------------------
    def options(self, noise_std: float, measurement_rate: float, record: bool = False) -> layout.Options:
        """The kernel's ``Options`` for noise ``noise_std`` sampled at ``measurement_rate`` Hz: samples
        at k / rate, k = 0 .. round(t_final * rate), and at least the two ends."""
        key = (noise_std, measurement_rate, record)
        options = self._options.get(key)
        if options is None:
            s = self.settings
            n_samples = max(int(round(s.t_final * measurement_rate)), 1) + 1
            options = layout.Options(t_final=s.t_final, rtol=s.rtol, atol=s.atol, first_step=s.first_step,
                                     max_step=s.max_step, z_limit=s.divergence_threshold, noise_std=float(noise_std),
                                     sample_dt=s.t_final / (n_samples - 1), n_samples=n_samples,
                                     max_steps=int(s.max_steps), time_limit=float(s.time_limit), record=bool(record))
            if len(self._options) >= 64:
                self._options.clear()
            self._options[key] = options
        return options

    def model(self, true_E: np.ndarray) -> layout.Model:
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

    def plant(self, params=None, viscous=None, coulomb=None, coulomb_speed: float = 1.0) -> layout.Plant:
        """The kernel's ``Plant``: by default the controller's model itself (no model error)."""
        if params is None and viscous is None and coulomb is None:
            if self._nominal_plant is None:
                self._nominal_plant = self.plant(self.system.params, np.zeros(self.system.n_outputs),
                                                 np.zeros(self.system.n_outputs))
            return self._nominal_plant
        params = writable(params)
        return layout.Plant(params=params, viscous=writable(viscous), coulomb=writable(coulomb),
                            coulomb_speed=float(coulomb_speed),
                            distinct=bool(not np.array_equal(params, self.system.params)))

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

    def _records(self, N: int, record: bool) -> layout.Records:
        """Room for every step the budget allows (reserved once: the memory is touched only as steps
        are written), or one empty set shared by every unrecorded trial."""
        m = self.system.n_outputs
        if record:
            self.check_record(N)
            cap = self.max_steps + 1
            return layout.Records(t=np.empty(cap), x=np.empty((cap, N)), f=np.empty((cap, N)), u=np.empty((cap, m)))
        rec = self._no_records.get(N)
        if rec is None:
            rec = self._no_records[N] = layout.Records(t=np.empty(0), x=np.empty((0, N)), f=np.empty((0, N)),
                                                       u=np.empty((0, m)))
        return rec

    def _execute(self, true_E, E_hats, y0s, seeds, options, adapt, rec) -> layout.Output:
        """The kernel on B trials: E_hats (B, m, p), y0s (B, N), seeds (B,) int."""
        B, N = y0s.shape
        out = layout.Output(J=np.empty(B), J_measured=np.empty(B), status=np.empty(B, dtype=np.int64),
                            steps=np.empty(B, dtype=np.int64), saturated=np.empty(B),
                            max_abs_z=np.zeros((B, self.system.n_states)), final=np.empty((B, N)),
                            nrec=np.empty(B, dtype=np.int64))
        problem = layout.Problem(model=self.model(true_E), E_hat=E_hats, y0=y0s, seed=seeds)
        run_kernel(self._terms, problem, self._limits if adapt is None else None, adapt, options, out, rec)
        return out

    def _result(self, out: layout.Output, options, limited: bool, **extra) -> TrialResult:
        """The ``TrialResult`` of B > 1 trials (arrays over B), or of one (scalars) when ``extra`` has
        ``single=True``."""
        n = self.system.n_states
        noisy = options.noise_std > 0
        if extra.pop("single", False):
            # The integrand z^T W z is >= 0: a negative total is round-off of an exact zero (E_hat = E).
            return TrialResult(J=max(float(out.J[0]), 0.0), status=layout.STATUS_NAMES[out.status[0]],
                               n_steps=int(out.steps[0]), max_abs_z=out.max_abs_z[0], final_z=out.final[0, :n],
                               J_measured=float(out.J_measured[0]) if noisy else None,
                               saturated_fraction=float(out.saturated[0]) if limited else None, **extra)
        return TrialResult(J=np.maximum(out.J, 0.0), status=_STATUS_ARRAY[out.status], n_steps=out.steps,
                           max_abs_z=out.max_abs_z, final_z=out.final[:, :n],
                           J_measured=out.J_measured if noisy else None,
                           saturated_fraction=out.saturated if limited else None, **extra)

    # -- plain trials --------------------------------------------------------------------------------
    def run(self, true_E, E_hat, record: bool, noise_std: float, measurement_rate: float, noise_seed: int):
        """One trial at the plant's ``true_E`` (m, p) and the estimate ``E_hat`` (m, p); its time
        series when ``record`` (see ``TrialSimulator.run``)."""
        N = self.system.n_states + 1
        options = self.options(noise_std, measurement_rate, record)
        rec = self._records(N, record)
        out = self._execute(true_E, E_hat[None], self._y0, np.array([noise_seed], dtype=np.int64), options, None,
                            rec)
        trajectory = self._trajectory(rec, int(out.nrec[0])) if record else None
        return self._result(out, options, self.settings.limited, single=True, trajectory=trajectory)

    def run_batch(self, true_E, E_hats, noise_std: float, measurement_rate: float, seeds: np.ndarray):
        """``run`` for B estimates ``E_hats`` (B, m, p) with noise seeds ``seeds`` (B,) int; no records."""
        B = E_hats.shape[0]
        options = self.options(noise_std, measurement_rate)
        y0s = np.ascontiguousarray(np.broadcast_to(self._y0, (B, self._y0.shape[1])))
        out = self._execute(true_E, E_hats, y0s, seeds, options, None, self._records(y0s.shape[1], False))
        return self._result(out, options, self.settings.limited)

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

    # -- inspection ----------------------------------------------------------------------------------
    def vector_field(self, t: float, y, true_E, E_hat, adaptation: Adaptation | None = None):
        """The closed loop's field at time ``t`` (s) and integrated vector ``y`` (N,): ``(dy (N,), u (m,),
        ||Q||^2)``, under continuous control, or adapting with ``adaptation`` (then ``E_hat`` is
        unused: the estimate is y's theta_hat)."""
        bundle = None if adaptation is None else adaptation.bundle
        return entry.field_at(self._terms, t, writable(y), self.model(true_E), E_hat, None, bundle)

    def vector_jacobian(self, t: float, y, true_E, E_hat, adaptation: Adaptation | None = None):
        """The integrator's Jacobian of ``vector_field`` at (t, y): ``(jac (N, N), f_t (N,))``."""
        bundle = None if adaptation is None else adaptation.bundle
        return entry.field_jacobian(self._terms, t, writable(y), self.model(true_E), E_hat, None, bundle)

    def field_at(self, t: float, z, true_E, E_hat):
        """The closed loop's vector field under continuous control at time ``t`` (s) and errors ``z``
        (n,): ``(z_dot (n,), u (m,), ||Q||^2)``."""
        dx, u, q_sq = self.vector_field(t, np.append(z, 0.0), true_E, E_hat)
        return dx[:-1], u, float(q_sq)

    def jacobian_at(self, t: float, z, true_E, E_hat):
        """The integrator's Jacobian at one point: ``(jac (n + 1, n + 1), f_t (n + 1,))``."""
        return self.vector_jacobian(t, np.append(z, 0.0), true_E, E_hat)

    # -- adapting trials: the identifier's states after J --------------------------------------------
    def adaptation(self, basis, low, high, identifier=None, model_error=None) -> Adaptation:
        """The fixed part of adapting trials (see ``TrialSimulator.adaptation``): ``basis`` (d, m, p),
        the box ``low < high`` (d,), an ``XSwapping`` or None, a ``ModelError`` or None."""
        m, n = self.system.n_outputs, self.system.n_states
        d = basis.shape[0]
        law = layout.LAW_OFF if identifier is None else identifier.law_code
        gain = np.eye(d) * (1.0 if identifier is None else identifier.gain)
        pole, nu = (1.0, 0.0) if identifier is None else (float(identifier.filter_pole),
                                                          float(identifier.normalisation))
        ident = layout.Identifier(basis=writable(basis), low=writable(low), high=writable(high), gain=writable(gain),
                                  law=int(law), filter_pole=pole, normalisation=nu)
        error = ModelError() if model_error is None else model_error
        viscous, coulomb = error.friction(m)
        plant = self.plant(error.plant_params(self.system), viscous, coulomb, error.coulomb_speed)
        slots = tuple(int(v) for v in layout.adaptive_layout(n, m, d, law))
        return Adaptation(basis=ident.basis, low=ident.low, high=ident.high, law=int(law), gain=gain,
                          bundle=layout.Adaptive(ident=ident, plant=plant), slots=slots)

    def initial_states(self, adaptation: Adaptation, theta0s, gamma0s=None) -> np.ndarray:
        """The initial vectors (B, N) of adapting trials: z(0), J = 0, theta_hat(0) = ``theta0s`` (B, d)
        put on the box, the filters' Omega_0(0) = x(0) and Omega(0) = 0, least squares' Gamma(0) =
        ``gamma0s`` (B, d, d) (None: the identifier's gain)."""
        d, (i_theta, i_omega0, _, i_gamma, N) = adaptation.d, adaptation.slots
        y0 = np.zeros((theta0s.shape[0], N))
        y0[:, :self.system.n_states] = self.xi0
        y0[:, i_theta:i_theta + d] = np.clip(theta0s, adaptation.low, adaptation.high)
        if adaptation.law >= layout.LAW_FILTERS:
            for i, (off, r) in enumerate(zip(self.design.offsets, self.system.relative_degrees)):
                y0[:, i_omega0 + i] = self._dref[i, r - 1, 0] + self.xi0[off + r - 1]  # y_d^(r-1)(0) + z(0)
        if adaptation.law == layout.LAW_LEAST_SQUARES:
            y0[:, i_gamma:] = (adaptation.gain if gamma0s is None else gamma0s).reshape(-1, d * d)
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

    def run_adaptive(self, true_E, adaptation: Adaptation, y0: np.ndarray, record: bool, noise_std: float,
                     measurement_rate: float, noise_seed: int) -> TrialResult:
        """One adapting trial from the initial vector ``y0`` (1, N) (``initial_states``); recorded, with
        its estimates and the filtered signals (see ``TrialSimulator.run_adaptive``)."""
        m, p = self.system.n_outputs, self.system.n_regressors
        options, rec = self.options(noise_std, measurement_rate, record), self._records(y0.shape[1], record)
        out = self._execute(true_E, np.zeros((1, m, p)), y0, np.array([noise_seed], dtype=np.int64), options,
                            adaptation.bundle, rec)
        d, (i_theta, i_omega0, i_omega, _, _) = adaptation.d, adaptation.slots
        trajectory = estimates = None
        if record:
            nrec = int(out.nrec[0])
            x, t = rec.x[:nrec], rec.t[:nrec]
            estimates = {"t": t.copy(), "theta_hat": x[:, i_theta:i_theta + d].copy()}
            trajectory = self._trajectory(rec, nrec)
            if adaptation.law >= layout.LAW_FILTERS:
                x_top = np.stack([self.reference.evaluate(t, r - 1)[:, i] + x[:, off + r - 1]
                                  for i, (off, r) in enumerate(zip(self.design.offsets, self.system.relative_degrees))],
                                 axis=1)
                trajectory.filtered_lhs = x_top - x[:, i_omega0:i_omega0 + m]
                trajectory.filtered_regressor = x[:, i_omega:i_omega + m * d].reshape(-1, m, d)
        return self._result(out, options, False, single=True, trajectory=trajectory, estimates=estimates,
                            **self._identifier_final(out.final[0], adaptation, y0[0]))

    def run_adaptive_batch(self, true_E, adaptation: Adaptation, y0s: np.ndarray, noise_std: float,
                           measurement_rate: float, seeds: np.ndarray) -> TrialResult:
        """``run_adaptive`` for B initial vectors ``y0s`` (B, N) with seeds (B,) int; no time series."""
        m, p = self.system.n_outputs, self.system.n_regressors
        options = self.options(noise_std, measurement_rate)
        out = self._execute(true_E, np.zeros((y0s.shape[0], m, p)), y0s, seeds, options, adaptation.bundle,
                            self._records(y0s.shape[1], False))
        return self._result(out, options, False, **self._identifier_final(out.final, adaptation, y0s))
