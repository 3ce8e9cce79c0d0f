"""The compiled closed-loop trial: one Rosenbrock driver for every kind of trial.

Compiled once per installation and shared by every system: the system's ``affine_terms`` is the
first argument of every function that evaluates the model (``terms``, a numba first-class
function of the signature ``iac_gym.contract.SYSTEM_SIGNATURE``), never a global, so no function
here depends on a particular system. The data the kernel reads and writes are the bundles of
``iac_gym.engine.layout``.

One trial integrates y = [z (n), J, extra states] from t = 0 to t_f with Rodas4 (``integrate``;
Hairer and Wanner, Solving ODEs II, Sec. IV.7). The robust term ``-Bt^T P z ||Q||^2`` makes the
error dynamics stiff (for the paper's arm the fastest mode is about 3e3 1/s while the errors
evolve over tenths of a second): explicit methods are limited by stability there, and near that
limit they lose accuracy too (the stiff mode tracks a moving slow manifold, as in
Prothero-Robinson's problem; classical RK4 at 80% of its stability limit is 1e-5 off in J).
Rodas4 is L-stable and stiffly accurate, of order 4 with an embedded order-3 error estimate and
step-size control on ``rtol``/``atol``: the step follows the accuracy the trial needs, whatever
the gains, Q or the system, and no dt is hard-coded. Integrating the errors rather than the
state is the same ODE (``z' = xi' - xi_ref'``), but it keeps ``z = 0`` exactly invariant when
``E_hat = E``.

What differs between trials is read by a few hooks; the kind of trial is decided at compile
time by which optional bundles are None (``limits``, ``adapt``), so each kind compiles only its
own code, on its first use:

- ``field``: the closed loop's vector field. Continuous control (the paper's); with ``limits``
  the input clipped to them, or sampled-data control (the input held between samples); with
  ``adapt`` the adapting loop, whose extra states are the X-swapping identifier's and whose
  plant may differ from the controller's model. The controller (``control``) and the plant
  (``plant_sum``) are each written once.
- ``jacobian``: from the ISS structure (``iss_jacobian``; ``adaptive_jacobian`` adds the
  identifier's rows by the chain rule), or by forward differences where that structure does not
  hold (a held or clipped input, model error).
- ``factor`` / ``solve``: the linear solve of each stage, by the z block's LU (J feeds nothing
  back) or, with the identifier's filters, through their diagonal block (a Schur complement).
- the driver itself: the next hold breakpoint (a sample of the controller) and, after each
  accepted step, the projection of an adapting estimate onto its box.

Interface. Arrays are float64 unless marked int (int64); n states, m outputs, p regressors,
d parameters, N the length of y, S = 6 stages. The entry point ``run`` integrates trials
``first .. last - 1`` of a ``Problem`` with its ``Options`` into an ``Output`` (and the first
one's ``Records`` when recording); it releases the GIL, so threads run slices of one batch in
parallel. Scratch arrays are grouped by their use (``FieldWork``, ``JacobianWork``, ...).

All functions use numpy's error model: a division by zero inside the model gives inf or NaN
(and so a non-ok status) instead of raising from compiled code; an exception the system's
function raises anyway ends that trial with the status MODEL_ERROR (the other trials of the
call are unaffected).

Compilation. Only the entry points are cached (``iac_gym.engine.cache.jit``): their cache entry
holds the machine code of everything they call, so the pieces below are plain numba functions
(``hook``: compiled on their own and linked; ``inline``: inlined where called). Entry points
(``entry``), each called with the system's ``function_addresses`` first: ``run``, and
``field_at`` and ``field_jacobian`` (the vector field and the integrator's Jacobian at one
point, for inspection and tests).
"""

import sys
import time
from collections import namedtuple
from types import SimpleNamespace

import numba
import numpy as np
from llvmlite import ir
from numba.core import cgutils, event
from numba.experimental.function_type import _get_jit_address, _get_wrapper_address
from numba.extending import intrinsic

from iac_gym._linalg import lu_factor, lu_solve, quadratic_form
from iac_gym.contract import SYSTEM_SIGNATURE, TERMS
from iac_gym.control import iss_control
from iac_gym.engine.cache import active_folder, discard_damaged, jit
from iac_gym.engine.layout import (
    ATTEMPTS_PER_STEP,
    LAW_FILTERS,
    LAW_GRADIENT,
    LAW_LEAST_SQUARES,
    LAW_OFF,
    RODAS4,
    STEP_FLOOR,
    TIME_CHECK_EVERY,
    Adaptive,
    Limits,
    TrialStatus,
)
from iac_gym.engine.layout import adaptive_layout as _adaptive_layout

OK, DIVERGED, MAX_STEPS = int(TrialStatus.OK), int(TrialStatus.DIVERGED), int(TrialStatus.MAX_STEPS)
RECORD_FULL, STEP_UNDERFLOW = int(TrialStatus.RECORD_FULL), int(TrialStatus.STEP_UNDERFLOW)
COST_OVERFLOW, MEASUREMENT_OVERFLOW = int(TrialStatus.COST_OVERFLOW), int(TrialStatus.MEASUREMENT_OVERFLOW)
MODEL_ERROR, TIME_LIMIT = int(TrialStatus.MODEL_ERROR), int(TrialStatus.TIME_LIMIT)

# Rodas4's coefficients, compiled in as constants.
TA, TC, TCT, TD, GAMMA = RODAS4.a, RODAS4.C, RODAS4.c, RODAS4.d, RODAS4.gamma
S = TCT.shape[0]

EPS = 1.4901161193847656e-08  # sqrt(machine epsilon): the relative step of every forward difference


def hook(func):
    """A piece of the kernel compiled on its own (no reference counting: it allocates nothing),
    uncached: the entry points that call it hold its code."""
    return numba.njit(_nrt=False, error_model="numpy")(func)


def inline(func):
    """A piece of the kernel inlined where it is called."""
    return numba.njit(_nrt=False, inline="always", error_model="numpy")(func)


Mode = namedtuple("Mode", "held limited nominal")
Mode.__doc__ = """A trial's run-time flags, derived once by ``mode_of``: held (sampled-data control),
limited (some input has a finite limit), nominal (the plant is the controller's model: no model
error). Whether the trial adapts is its type (``adapt`` not None)."""

FieldWork = namedtuple("FieldWork", "xi yd b A Qv vs u work piv tp")
JacobianWork = namedtuple("JacobianWork", "jac ft q0 dQ dQt f1")
StepWork = namedtuple("StepWork", "f0 fp ys yn yo fo ks Wm wpiv cidx Sm spiv dF xc")
HeldWork = namedtuple("HeldWork", "uh zm no_limit")
AdaptiveWork = namedtuple("AdaptiveWork", "E_hat bp Ap Qp fk phi xv th tf g sv ev av mv gp")


_CLOCK_MONOTONIC = time.CLOCK_MONOTONIC  # the platform's constant, baked into the compiled code


@intrinsic
def monotonic(typingctx):
    """Seconds of the monotonic wall clock (C's ``clock_gettime(CLOCK_MONOTONIC)``, about 40 ns a
    call): the time budget of a trial. A call by the symbol's name, so the compiled code caches."""
    def codegen(context, builder, signature, args):
        i32, i64, f64 = ir.IntType(32), ir.IntType(64), ir.DoubleType()
        timespec = ir.LiteralStructType([i64, i64])
        ts = cgutils.alloca_once(builder, timespec)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(i32, [i32, timespec.as_pointer()]),
                                            "clock_gettime")
        builder.call(fn, [ir.Constant(i32, _CLOCK_MONOTONIC), ts])
        sec = builder.sitofp(builder.load(cgutils.gep(builder, ts, 0, 0)), f64)
        nsec = builder.sitofp(builder.load(cgutils.gep(builder, ts, 0, 1)), f64)
        return builder.fadd(sec, builder.fmul(nsec, ir.Constant(f64, 1e-9)))
    return numba.types.float64(), codegen


@intrinsic
def function_at(typingctx, addresses):
    """The system's ``affine_terms`` as a first-class function (type ``TERMS``) from the addresses of
    its compiled code, ``(cfunc wrapper, numba entry)`` (``function_addresses``): the kernel calls
    the numba entry, which passes an exception on (ending the trial with MODEL_ERROR). Handing
    the kernel two integers instead of the function object saves numba's unboxing of a function
    object (two Python calls) on every call."""
    if not (isinstance(addresses, numba.types.UniTuple) and addresses.count == 2
            and isinstance(addresses.dtype, numba.types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        pointer = context.get_value_type(numba.types.voidptr)
        function = cgutils.create_struct_proxy(TERMS)(context, builder)
        function.c_addr = builder.inttoptr(builder.extract_value(args[0], 0), pointer)
        function.py_addr = ir.Constant(pointer, None)  # no Python object: never boxed
        function.jit_addr = builder.inttoptr(builder.extract_value(args[0], 1), pointer)
        return function._getvalue()
    return TERMS(addresses), codegen


def function_addresses(func) -> tuple[int, int]:
    """``(cfunc wrapper, numba entry)`` addresses of a compiled system function of the signature
    ``SYSTEM_SIGNATURE`` (compiling it for that signature if need be), the kernel's handle on it
    (``function_at``). The caller keeps ``func`` alive while the addresses are in use."""
    return _get_wrapper_address(func, SYSTEM_SIGNATURE), _get_jit_address(func, SYSTEM_SIGNATURE)


adaptive_layout = numba.njit(inline="always", error_model="numpy")(_adaptive_layout)


# --- scratch ----------------------------------------------------------------------------------


@numba.njit(inline="always", error_model="numpy")
def work(n, m, p, N, dref, adapt):
    """Every scratch array of one trial on a vector of length N (n + 1 without extra states).

    FieldWork: xi (n,), yd (m, r_max + 1), b (m,), A (m, m), Qv (p,), vs, u (m,), work (m, m),
    piv (m,) int, tp (K,) powers of t. JacobianWork: jac (N, N), ft (N,); q0 (p,), dQ (p, n),
    dQt (p,) of the system's Q; f1 (N,) the field at a perturbed point. StepWork:
    f0, fp, ys, yn, yo, fo (N,), ks (S, N) the stages; Wm (n, n), wpiv (n,) int the z block's LU;
    cidx (nC,) int, Sm (nC, nC), spiv (nC,) int, dF (nF,), xc (nC,) the Schur solve over the nF
    filter states and J (nC = N - nF - 1; empty without an adapting trial's states). HeldWork: uh
    (m,) the held input, zm (N,) the controller's measured state, no_limit (m,) inf. AdaptiveWork:
    see ``adaptive_field`` (tf (m,) the friction, zeros without model error) and
    ``identifier_partials`` (sv, ev, av, mv) and ``identifier_columns`` (gp).
    """
    d = 0
    nF = 0
    if adapt is not None:
        d = adapt.ident.basis.shape[0]
        i_theta, i_omega0, i_omega, i_gamma, _ = adaptive_layout(n, m, d, adapt.ident.law)
        nF = i_gamma - i_omega0
    nC = N - nF - 1 if N > n + 1 else 0  # all but the filters and J
    w = FieldWork(xi=np.empty(n), yd=np.empty((m, dref.shape[1])), b=np.empty(m), A=np.empty((m, m)),
                  Qv=np.empty(p), vs=np.empty(m), u=np.empty(m), work=np.empty((m, m)),
                  piv=np.empty(m, dtype=np.int64), tp=np.empty(dref.shape[2]))
    jw = JacobianWork(jac=np.empty((N, N)), ft=np.empty(N), q0=np.empty(p), dQ=np.empty((p, n)), dQt=np.empty(p),
                      f1=np.empty(N))
    cidx = np.empty(nC, dtype=np.int64)  # every state but the filters and J: z, theta_hat, Gamma
    if nC > 0:
        for a in range(n):
            cidx[a] = a
        for a in range(n + 1, n + 1 + d):
            cidx[a - 1] = a
        for a in range(n + 1 + d + nF, N):
            cidx[a - nF - 1] = a
    sw = StepWork(f0=np.empty(N), fp=np.empty(N), ys=np.empty(N), yn=np.empty(N), yo=np.empty(N), fo=np.empty(N),
                  ks=np.empty((S, N)), Wm=np.empty((n, n)), wpiv=np.empty(n, dtype=np.int64), cidx=cidx,
                  Sm=np.empty((nC, nC)), spiv=np.empty(nC, dtype=np.int64), dF=np.empty(nF), xc=np.empty(nC))
    hw = HeldWork(uh=np.zeros(m), zm=np.zeros(N), no_limit=np.full(m, np.inf))
    aw = AdaptiveWork(E_hat=np.empty((m, p)), bp=np.empty(m), Ap=np.empty((m, m)), Qp=np.empty(p),
                      fk=np.empty(m), phi=np.empty((m, d)), xv=np.empty(m), th=np.empty(d), tf=np.zeros(m),
                      g=np.empty(d), sv=np.empty((m, d)), ev=np.empty(m), av=np.empty(d),
                      mv=np.empty(d), gp=np.empty((d, d)))
    return w, jw, sw, hw, aw


@inline
def mode_of(limits, adapt):
    """The ``Mode`` of a trial."""
    held = False
    limited = False
    if limits is not None:
        held = limits.control_dt > 0
        for i in range(limits.u_max.shape[0]):
            if limits.u_max[i] < np.inf:
                limited = True
    nominal = True
    if adapt is not None:
        plant = adapt.plant
        nominal = not plant.distinct
        for i in range(plant.viscous.shape[0]):
            if plant.viscous[i] != 0.0 or plant.coulomb[i] != 0.0:
                nominal = False
    return Mode(held=held, limited=limited, nominal=nominal)


# --- the closed loop: reference, controller, plant --------------------------------------------


@inline
def reference(t, dref, rdeg, tp, yd):
    """yd[i, d] = d-th derivative of output i's reference at t, d = 0..r_i."""
    tp[0] = 1.0
    for k in range(1, tp.shape[0]):
        tp[k] = tp[k - 1] * t
    for i in range(rdeg.shape[0]):
        for d in range(rdeg[i] + 1):
            acc = 0.0
            for k in range(tp.shape[0] - d):
                acc += dref[i, d, k] * tp[k]
            yd[i, d] = acc


@inline
def system_at(terms, t, z, params, model, w):
    """The reference at t (into w.yd), the state xi = xi_ref + z (n,) (into w.xi) and the system's
    b, A, Q there with ``params`` (into w.b, w.A, w.Qv)."""
    rdeg, offs = model.rdeg, model.offs
    reference(t, model.dref, rdeg, w.tp, w.yd)
    for i in range(rdeg.shape[0]):
        for d in range(rdeg[i]):
            w.xi[offs[i] + d] = w.yd[i, d] + z[offs[i] + d]
    terms(w.xi, t, params, w.b, w.A, w.Qv)


@inline
def control(z, model, E_hat, w):
    """The controller's input (into w.u) for errors z (n,) or longer, from the reference and the
    system's terms ``system_at`` left in w (the nominal model: the controller never sees the
    plant's E). Returns ||Q||^2."""
    rdeg, offs, K, yd, vs = model.rdeg, model.offs, model.K, w.yd, w.vs
    for i in range(rdeg.shape[0]):
        v = yd[i, rdeg[i]]
        for d in range(rdeg[i]):
            v -= K[offs[i] + d] * z[offs[i] + d]
        vs[i] = v
    return iss_control(z, vs, w.b, w.A, w.Qv, E_hat, model.P, offs, rdeg, w.u, w.work, w.piv)


@inline
def plant_sum(x, u, tf, b, A, Q, true_E, yd, rdeg, offs, dx):
    """The plant's error dynamics into dx[:n]: z_i' = z_{i+1} within each output's block and
    z_acc,i = b_i + (A (u - tf))_i + (E Q)_i - y_d,i^(r) (tf (m,) friction, 0 for the model)."""
    m = b.shape[0]
    p = Q.shape[0]
    for i in range(m):
        r = rdeg[i]
        off = offs[i]
        for d in range(r - 1):
            dx[off + d] = x[off + d + 1]
        acc = b[i] - yd[i, r]
        if p == m:  # the square case keeps the summation order (and so J, bitwise) of the m x m form
            for j in range(m):
                acc += A[i, j] * (u[j] - tf[j]) + true_E[i, j] * Q[j]
        else:
            for j in range(m):
                acc += A[i, j] * (u[j] - tf[j])
            for j in range(p):
                acc += true_E[i, j] * Q[j]
        dx[off + r - 1] = acc


@hook
def saturate(u, u_max):
    """Clip u (m,) to |u_i| <= u_max[i] in place; returns True when some entry is at its limit."""
    hit = False
    for i in range(u.shape[0]):
        if u[i] > u_max[i]:
            u[i] = u_max[i]
        elif u[i] < -u_max[i]:
            u[i] = -u_max[i]
        if abs(u[i]) >= u_max[i]:
            hit = True
    return hit


@inline
def field(terms, t, y, mode, model, E_hat, u_max, limits, adapt, w, hw, aw, dx):
    """The closed loop's vector field dx (N,) at t (s) and y (N,) for the trial's kind of control
    (``control_field`` or ``adaptive_field``). Returns whether some input is at its limit."""
    if adapt is not None:
        adaptive_field(terms, t, y, model, adapt.ident, adapt.plant, w, aw, dx)
        return False
    return control_field(terms, t, y, mode.held, mode.limited, model, E_hat, u_max, hw.uh, aw.tf, w, dx)


@hook
def control_field(terms, t, y, held, limited, model, E_hat, u_max, uh, tf, w, dx):
    """[z', J'] under continuous control (the input clipped to u_max if ``limited``) or, if
    ``held``, with the input held at uh (m,); tf (m,) zeros. Leaves the applied input in w.u (uh
    when held). Returns whether some input is at its limit (continuous control only: a held
    input is clipped at its sample)."""
    n = w.xi.shape[0]
    system_at(terms, t, y, model.params, model, w)
    hit = False
    if held:
        u = uh
    else:
        control(y, model, E_hat, w)
        if limited:
            hit = saturate(w.u, u_max)
        u = w.u
    plant_sum(y, u, tf, w.b, w.A, w.Qv, model.true_E, w.yd, model.rdeg, model.offs, dx)
    dx[n] = quadratic_form(model.W, y)
    return hit


@hook
def sample_control(terms, t, y, noise_std, noise_in_loop, model, E_hat, u_max, w, hw):
    """The sampled controller at t: measures z (plus N(0, noise_std^2) noise if ``noise_in_loop``),
    computes and clips the input into hw.uh. Returns whether some input is at its limit."""
    n = w.xi.shape[0]
    noisy = noise_in_loop and noise_std > 0
    hw.zm[n] = y[n]
    for i in range(n):
        hw.zm[i] = y[i]
        if noisy:
            hw.zm[i] += noise_std * np.random.standard_normal()
    system_at(terms, t, hw.zm, model.params, model, w)
    control(hw.zm, model, E_hat, w)
    hit = saturate(w.u, u_max)
    for i in range(hw.uh.shape[0]):
        hw.uh[i] = w.u[i]
    return hit


@inline
def sample(terms, t, y, options, model, E_hat, u_max, limits, w, hw):
    """``sample_control`` for a trial with ``limits`` (held: the caller knows it); False without."""
    if limits is None:
        return False
    return sample_control(terms, t, y, options.noise_std, limits.noise_in_loop, model, E_hat, u_max, w, hw)


# --- the adapting loop: the X-swapping identifier and a plant with model error ----------------
# The vector is [z (n), J, theta_hat (d), Omega_0 (m), Omega (m d), Gamma (d d)] (the last three
# blocks present by law, see ``adaptive_layout``): the X-swapping identifier of Krstic,
# Kanellakopoulos and Kokotovic (1995), Sec. 6.3 (see ``iac_gym.adaptation`` for the equations),
# on the rows y_i^(r_i) = b_i + (A u)_i + sum_k theta_k (B_k Q)_i where theta enters, and a
# plant that may differ from the controller's model (``Plant``: other physical constants, joint
# friction).


@inline
def identifier_field(y, n, ident, aw, dx):
    """The identifier's part of dx: theta_hat', Omega_0', Omega', Gamma' from the state y and the
    signals aw.fk, aw.phi, aw.xv, aw.th of ``adaptive_field`` (equations: ``iac_gym.adaptation``;
    the law's sums and the projection: ``identifier_partials``, shared with the Jacobian)."""
    law = ident.law
    d = ident.basis.shape[0]
    m = ident.basis.shape[1]
    i_theta, i_omega0, i_omega, i_gamma, N = adaptive_layout(n, m, d, law)
    fk, phi, xv = aw.fk, aw.phi, aw.xv
    for k in range(d):
        dx[i_theta + k] = 0.0
    if law == LAW_OFF:
        return
    a0 = ident.filter_pole
    for i in range(m):
        dx[i_omega0 + i] = -a0 * (y[i_omega0 + i] - xv[i]) + fk[i]
        for k in range(d):
            dx[i_omega + i * d + k] = -a0 * y[i_omega + i * d + k] + phi[i, k]
    if law == LAW_FILTERS:
        return
    norm = identifier_partials(y, n, ident, aw)
    sv, av, mv = aw.sv, aw.av, aw.mv
    for k in range(d):
        dx[i_theta + k] = av[k] if mv[k] != 0.0 else 0.0  # projection onto the box: the estimate stays in it
    if law == LAW_LEAST_SQUARES:
        for k in range(d * d):
            dx[i_gamma + k] = 0.0
        for i in range(m):  # Gamma' = -sum_i (Gamma Omega_i)(Gamma Omega_i)^T / norm
            for k in range(d):
                for l in range(d):
                    dx[i_gamma + k * d + l] -= sv[i, k] * sv[i, l] / norm


@hook
def adaptive_field(terms, t, y, model, ident, plant, w, aw, dx):
    """The adapting closed loop's field: the controller with E_hat = E(theta_hat) (theta_hat on its
    box, into aw.E_hat), the plant with its own constants and friction, the identifier's signals
    (aw.fk = b + A u from the model, aw.xv = y^(r - 1), aw.phi = [(B_k Q)_i], aw.th) and states.
    The controller and the identifier see the nominal model, the state and the applied u only."""
    rdeg, offs, basis = model.rdeg, model.offs, ident.basis
    E_hat, th = aw.E_hat, aw.th
    n = w.xi.shape[0]
    m = rdeg.shape[0]
    p = w.Qv.shape[0]
    d = basis.shape[0]
    for k in range(d):  # the estimate in use: theta_hat, on the box (between steps it may overshoot)
        th[k] = min(max(y[n + 1 + k], ident.low[k]), ident.high[k])
    for i in range(m):
        for j in range(p):
            acc = 0.0
            for k in range(d):
                acc += th[k] * basis[k, i, j]
            E_hat[i, j] = acc
    system_at(terms, t, y, model.params, model, w)
    control(y, model, E_hat, w)
    b, A, Qv, u, xi = w.b, w.A, w.Qv, w.u, w.xi
    for i in range(m):
        vel = xi[offs[i] + rdeg[i] - 1]
        aw.tf[i] = plant.viscous[i] * vel
        if plant.coulomb[i] != 0.0:
            aw.tf[i] += plant.coulomb[i] * np.tanh(vel / plant.coulomb_speed)
    if plant.distinct:
        terms(xi, t, plant.params, aw.bp, aw.Ap, aw.Qp)
        plant_sum(y, u, aw.tf, aw.bp, aw.Ap, aw.Qp, model.true_E, w.yd, rdeg, offs, dx)
    else:  # the plant's b, A, Q are the model's
        plant_sum(y, u, aw.tf, b, A, Qv, model.true_E, w.yd, rdeg, offs, dx)
    for i in range(m):
        fk = b[i]
        for j in range(m):
            fk += A[i, j] * u[j]
        aw.fk[i] = fk  # the identifier's known part, from the model, the measured state and u
        aw.xv[i] = xi[offs[i] + rdeg[i] - 1]
        for k in range(d):
            acc = 0.0
            for j in range(p):
                acc += basis[k, i, j] * Qv[j]
            aw.phi[i, k] = acc
    dx[n] = quadratic_form(model.W, y)
    identifier_field(y, n, ident, aw, dx)


# --- Jacobians --------------------------------------------------------------------------------


@inline
def cost_row(W, y, jac):
    """J's row of the Jacobian, exact: dJ'/dz_k = ((W + W^T) z)_k for the n errors (J' = z^T W z)."""
    n = W.shape[0]
    for k in range(n):
        acc = 0.0
        for j in range(n):
            acc += (W[k, j] + W[j, k]) * y[j]
        jac[n, k] = acc


@hook
def iss_jacobian(terms, t, y, model, E_hat, w, jw):
    """d[z', J']/d[z, J] and d[z', J']/dt at (t, y), into jw.jac[:n + 1, :n + 1] and jw.ft[:n + 1].

    In exact arithmetic the controller turns the plant into the error dynamics of eq. (dyn_z),
    z_acc,i = -sum_d K z_d - (Bt^T P z)_i ||Q||^2 + ((E - E_hat) Q(xi, t))_i, so only dQ/dxi
    and dQ/dt are needed: forward differences of the system's Q, no controller evaluation.
    (E is the plant's: the integrator simulates the plant, and the controller never sees it.)
    w must hold ``system_at(t, y)`` (the field's call at (t, y), which the driver makes just
    before: one model evaluation saved per step). Overwrites w's xi, b, A, Qv; leaves dQ/dxi,
    dQ/dt in jw.dQ, jw.dQt.
    """
    rdeg, offs, K, P, W, true_E = model.rdeg, model.offs, model.K, model.P, model.W, model.true_E
    xi, yd, b, A, Qv = w.xi, w.yd, w.b, w.A, w.Qv
    jac, ft, q0, dQ, dQt = jw.jac, jw.ft, jw.q0, jw.dQ, jw.dQt
    params = model.params
    n = xi.shape[0]
    m = b.shape[0]
    p = Qv.shape[0]
    s = 0.0
    for j in range(p):
        q0[j] = Qv[j]
        s += Qv[j] * Qv[j]
    for k in range(n):
        dk = EPS * max(1.0, abs(xi[k]))
        keep = xi[k]
        xi[k] = keep + dk
        terms(xi, t, params, b, A, Qv)
        xi[k] = keep
        for j in range(p):
            dQ[j, k] = (Qv[j] - q0[j]) / dk
    # Along t at fixed z, xi moves with the reference: xi' = xi_ref'.
    dt = EPS * max(1.0, t)
    for i in range(m):
        for d in range(rdeg[i]):
            xi[offs[i] + d] += dt * yd[i, d + 1]
    terms(xi, t + dt, params, b, A, Qv)
    for j in range(p):
        dQt[j] = (Qv[j] - q0[j]) / dt
    for i in range(n + 1):
        ft[i] = 0.0
        for k in range(n + 1):
            jac[i, k] = 0.0
    cost_row(W, y, jac)
    for i in range(m):
        off = offs[i]
        r = rdeg[i]
        row = off + r - 1
        for d in range(r - 1):
            jac[off + d, off + d + 1] = 1.0
        acc_w = 0.0
        for j in range(n):
            acc_w += P[row, j] * y[j]
        for k in range(n):
            ds = 0.0
            de = 0.0
            for j in range(p):
                ds += 2.0 * q0[j] * dQ[j, k]
                de += (true_E[i, j] - E_hat[i, j]) * dQ[j, k]
            jac[row, k] = -s * P[row, k] - acc_w * ds + de
        for d in range(r):
            jac[row, off + d] -= K[off + d]
        ds = 0.0
        de = 0.0
        for j in range(p):
            ds += 2.0 * q0[j] * dQt[j]
            de += (true_E[i, j] - E_hat[i, j]) * dQt[j]
        ft[row] = -acc_w * ds + de


@hook
def fd_jacobian(terms, t, y, f0, mode, model, E_hat, u_max, limits, adapt, w, jw, hw, aw):
    """The Jacobian by forward differences of ``field`` at (t, y) with field f0 (N,), into jw.jac
    and jw.ft: for a held or clipped input, or model error (where the ISS structure does not
    hold). The columns of an adapting trial's filters and Gamma first (exact: ``identifier_columns``),
    then those of z and theta_hat; J's column is zero (J feeds nothing back) and its row exact.
    Overwrites w (and, for continuous control, the input in it) and aw's signals."""
    jac, ft, f1 = jw.jac, jw.ft, jw.f1
    N = y.shape[0]
    n = w.xi.shape[0]
    n_state = N
    if adapt is not None:
        n_state = n + 1 + adapt.ident.basis.shape[0]  # columns through the field
        identifier_columns(y, n, adapt.ident, aw, jac)
    for k in range(n_state):
        if k == n:
            continue
        dk = EPS * max(1.0, abs(y[k]))
        keep = y[k]
        y[k] = keep + dk
        field(terms, t, y, mode, model, E_hat, u_max, limits, adapt, w, hw, aw, f1)
        y[k] = keep
        for i in range(N):
            jac[i, k] = (f1[i] - f0[i]) / dk
    cost_row(model.W, y, jac)
    for i in range(N):
        jac[i, n] = 0.0
    for k in range(n + 1, n_state):
        jac[n, k] = 0.0
    dt = EPS * max(1.0, t)
    field(terms, t + dt, y, mode, model, E_hat, u_max, limits, adapt, w, hw, aw, f1)
    for i in range(N):
        ft[i] = (f1[i] - f0[i]) / dt
    ft[n] = 0.0


@inline
def gain_entry(y, i_gamma, G, ls, k, l):
    """Entry (k, l) of the identifier's gain: the state Gamma for least squares, else the fixed one."""
    return y[i_gamma + k * G.shape[0] + l] if ls else G[k, l]


@hook
def identifier_partials(y, n, ident, aw):
    """What the derivatives of ``identifier_field`` are made of, at y and the signals in aw (the
    gradient or least-squares law; G the gain, the state Gamma for least squares): s_ik =
    (G Omega_i)_k into aw.sv (m, d), eps_i = x_i - Omega_0,i - Omega_i . th into aw.ev (m,),
    g = sum_i Omega_i eps_i into aw.g, a = G g / norm (theta_hat' before the projection) into
    aw.av, 1.0 where theta_hat' is not projected (else 0.0) into aw.mv (d,). Returns the
    normalisation 1 + nu sum_i Omega_i^T G Omega_i. ``identifier_field`` and
    ``identifier_columns`` both build on these."""
    low, high, law, G, nu = ident.low, ident.high, ident.law, ident.gain, ident.normalisation
    d = ident.basis.shape[0]
    m = ident.basis.shape[1]
    i_theta, i_omega0, i_omega, i_gamma, N = adaptive_layout(n, m, d, law)
    ls = law == LAW_LEAST_SQUARES
    xv, th, g, sv, ev, av, mv = aw.xv, aw.th, aw.g, aw.sv, aw.ev, aw.av, aw.mv
    norm = 1.0
    for k in range(d):
        g[k] = 0.0
    for i in range(m):
        eps = xv[i] - y[i_omega0 + i]
        for k in range(d):
            eps -= y[i_omega + i * d + k] * th[k]
        ev[i] = eps
        for k in range(d):
            g[k] += y[i_omega + i * d + k] * eps
            acc = 0.0
            for l in range(d):
                acc += gain_entry(y, i_gamma, G, ls, k, l) * y[i_omega + i * d + l]
            sv[i, k] = acc
            norm += nu * y[i_omega + i * d + k] * acc
    for k in range(d):
        acc = 0.0
        for l in range(d):
            acc += gain_entry(y, i_gamma, G, ls, k, l) * g[l]
        acc /= norm
        av[k] = acc
        v = y[i_theta + k]
        mv[k] = 0.0 if (v >= high[k] and acc > 0.0) or (v <= low[k] and acc < 0.0) else 1.0
    return norm


@hook
def identifier_columns(y, n, ident, aw, jac):
    """jac's columns of the filters and Gamma, from the identifier's equations (``identifier_field``:
    theta' = P(G g / norm), Omega_0,i' = -a0 (Omega_0,i - x_i) + fk_i, Omega_ik' = -a0 Omega_ik +
    phi_ik, Gamma' = -sum_i G Omega_i Omega_i^T G / norm, P the projection) differentiated by
    hand; only identifier rows are non-zero (the plant and the controller do not read these
    states). ``aw`` must hold the signals at y. Returns the normalisation (``identifier_partials``,
    whose quantities it leaves in aw), 1.0 without a gradient or least-squares law."""
    law, nu = ident.law, ident.normalisation
    d = ident.basis.shape[0]
    m = ident.basis.shape[1]
    i_theta, i_omega0, i_omega, i_gamma, N = adaptive_layout(n, m, d, law)
    for k in range(i_omega0, N):
        for i in range(N):
            jac[i, k] = 0.0
    if law == LAW_OFF:
        return 1.0
    a0 = ident.filter_pole
    for k in range(i_omega0, i_gamma):
        jac[k, k] = -a0
    if law == LAW_FILTERS:
        return 1.0
    ls = law == LAW_LEAST_SQUARES
    G = ident.gain
    norm = identifier_partials(y, n, ident, aw)
    sv, ev, av, mv, th, g, gp = aw.sv, aw.ev, aw.av, aw.mv, aw.th, aw.g, aw.gp
    if ls:  # Gamma' (d, d) into aw.gp
        for k in range(d):
            for l in range(d):
                acc = 0.0
                for i in range(m):
                    acc += sv[i, k] * sv[i, l]
                gp[k, l] = -acc / norm
    for j in range(m):
        for k in range(d):  # Omega_0,j: eps_j falls with it
            jac[i_theta + k, i_omega0 + j] = -mv[k] * sv[j, k] / norm
        for q in range(d):  # Omega_jq: g through eps_j and Omega_j, the normalisation through Omega_j
            col = i_omega + j * d + q
            dn = 0.0
            for l in range(d):
                sym = gain_entry(y, i_gamma, G, ls, q, l) + gain_entry(y, i_gamma, G, ls, l, q)
                dn += sym * y[i_omega + j * d + l]
            dn *= nu
            for k in range(d):
                dg = gain_entry(y, i_gamma, G, ls, k, q) * ev[j] - sv[j, k] * th[q]
                jac[i_theta + k, col] = mv[k] * (dg / norm - av[k] * dn / norm)
            if ls:
                for k in range(d):
                    for l in range(d):
                        ds = (gain_entry(y, i_gamma, G, ls, k, q) * sv[j, l]
                              + sv[j, k] * gain_entry(y, i_gamma, G, ls, l, q))
                        jac[i_gamma + k * d + l, col] = -ds / norm - gp[k, l] * dn / norm
    if ls:
        for a in range(d):  # Gamma_ab: s_i through Gamma, the normalisation through Gamma
            for b in range(d):
                col = i_gamma + a * d + b
                dn = 0.0
                for i in range(m):
                    dn += y[i_omega + i * d + a] * y[i_omega + i * d + b]
                dn *= nu
                for k in range(d):
                    jac[i_theta + k, col] = mv[k] * ((g[b] if k == a else 0.0) / norm - av[k] * dn / norm)
                for k in range(d):
                    for l in range(d):
                        ds = 0.0
                        for i in range(m):
                            if k == a:
                                ds += y[i_omega + i * d + b] * sv[i, l]
                            if l == a:
                                ds += sv[i, k] * y[i_omega + i * d + b]
                        jac[i_gamma + k * d + l, col] = -ds / norm - gp[k, l] * dn / norm
    return norm


@hook
def adaptive_jacobian(terms, t, y, f0, model, ident, w, jw, aw):
    """The adapting trial's Jacobian for a plant without model error, from the ISS structure: the
    z block is ``iss_jacobian``'s (with E_hat = E(theta_hat)); z_acc depends on theta_hat through
    -E_hat Q, so d z_acc,i / d theta_k = -(B_k Q)_i; the identifier depends on z and theta_hat
    only through its signals fk = b + A u = z_acc + y_d^(r) - E Q, x = y_d^(r-1) + z and
    phi = B_k Q, whose derivatives follow from dQ/dxi and dQ/dt (chain rule), and on its own
    states (``identifier_columns``). The identifier's derivatives in its signals are those of its
    equations: theta' = P(G g / norm) has d/dx_i = G Omega_i / norm and d/dth_k =
    -G sum_i Omega_i Omega_ik / norm (zero where projected), Omega_0,i' has d/dfk_i = 1 and
    d/dx_i = a0, Omega_ik' has d/dphi_ik = 1. ``aw`` must hold the signals of the field call at
    (t, y) that gave f0."""
    rdeg, offs, dref, true_E, basis = model.rdeg, model.offs, model.dref, model.true_E, ident.basis
    jac, ft = jw.jac, jw.ft
    N = y.shape[0]
    n = w.xi.shape[0]
    m = rdeg.shape[0]
    p = true_E.shape[1]
    d = basis.shape[0]
    law = ident.law
    i_theta, i_omega0, i_omega, i_gamma, _ = adaptive_layout(n, m, d, law)
    iss_jacobian(terms, t, y, model, aw.E_hat, w, jw)  # z and J rows and columns; leaves w.yd at t
    dQ, dQt, yd = jw.dQ, jw.dQt, w.yd
    for i in range(N):
        for k in range(n + 1 if i <= n else 0, N):
            jac[i, k] = 0.0
        if i > n:
            ft[i] = 0.0
    norm = identifier_columns(y, n, ident, aw, jac)
    sv, mv, phi = aw.sv, aw.mv, aw.phi
    for i in range(m):
        row = offs[i] + rdeg[i] - 1
        for k in range(d):
            v = y[n + 1 + k]
            if ident.low[k] <= v <= ident.high[k]:  # the controller uses the estimate on the box
                jac[row, n + 1 + k] = -phi[i, k]
    if law == LAW_OFF:
        return
    adapts = law >= LAW_GRADIENT
    # theta_hat columns of the identifier rows: th_k and, through u, fk_i = ... - (E_hat Q)_i.
    for k in range(d):
        col = n + 1 + k
        for i in range(m):
            jac[i_omega0 + i, col] = -phi[i, k]
        if adapts:
            for j in range(d):
                acc = 0.0
                for i in range(m):
                    acc += sv[i, j] * y[i_omega + i * d + k]
                jac[i_theta + j, col] = -mv[j] * acc / norm
    # z columns and t of the identifier rows, through the signals.
    a0 = ident.filter_pole
    for i in range(m):
        r = rdeg[i]
        row = offs[i] + r - 1
        # fk_i: Omega_0,i' only
        for j in range(n):
            acc = jac[row, j]
            for l in range(p):
                acc -= true_E[i, l] * dQ[l, j]
            jac[i_omega0 + i, j] += acc
        ydr1 = 0.0  # d/dt of y_d^(r): the r-th derivative's polynomial differentiated once more
        tk = 1.0
        for k in range(1, dref.shape[2]):
            ydr1 += k * dref[i, r, k] * tk
            tk *= t
        dsdt = ft[row] + ydr1
        for l in range(p):
            dsdt -= true_E[i, l] * dQt[l]
        ft[i_omega0 + i] += dsdt
        # x_i = y_d^(r-1) + z_row: Omega_0,i' and theta'
        jac[i_omega0 + i, row] += a0
        ft[i_omega0 + i] += a0 * yd[i, r]
        if adapts:
            for k in range(d):
                c = mv[k] * sv[i, k] / norm
                jac[i_theta + k, row] += c
                ft[i_theta + k] += c * yd[i, r]
        # phi_ik: Omega_ik' only
        for k in range(d):
            f = i_omega + i * d + k
            for j in range(n):
                acc = 0.0
                for l in range(p):
                    acc += basis[k, i, l] * dQ[l, j]
                jac[f, j] += acc
            acc = 0.0
            for l in range(p):
                acc += basis[k, i, l] * dQt[l]
            ft[f] += acc


@inline
def jacobian(terms, t, y, f0, sat, mode, model, E_hat, u_max, limits, adapt, w, jw, hw, aw):
    """The trial's Jacobian at (t, y) with field f0 into jw.jac, jw.ft; sat: whether an input was at
    its limit at (t, y). From the ISS structure where it holds, else by forward differences."""
    if adapt is not None:
        if mode.nominal:
            adaptive_jacobian(terms, t, y, f0, model, adapt.ident, w, jw, aw)
        else:
            fd_jacobian(terms, t, y, f0, mode, model, E_hat, u_max, limits, adapt, w, jw, hw, aw)
    elif limits is not None and (mode.held or sat):
        fd_jacobian(terms, t, y, f0, mode, model, E_hat, u_max, limits, adapt, w, jw, hw, aw)
    else:
        iss_jacobian(terms, t, y, model, E_hat, w, jw)


# --- the stage's linear solve -----------------------------------------------------------------


@hook
def factor_z_block(jac, inv_hg, Wm, wpiv):
    """LU-factor the z block (n, n) of I/(h gamma) - jac into Wm, wpiv.

    The cost J feeds nothing back (its Jacobian column is zero), so I/(h gamma) - jac is block
    lower triangular: its z block is all that needs factoring (see ``solve_z_block``)."""
    n = Wm.shape[0]
    for i in range(n):
        for j in range(n):
            Wm[i, j] = -jac[i, j]
        Wm[i, i] += inv_hg
    lu_factor(Wm, wpiv)


@hook
def solve_z_block(Wm, wpiv, jac, inv_hg, k):
    """Solve (I/(h gamma) - jac) x = k (N = n + 1,) in place with the factors of
    ``factor_z_block``: k_z by the LU, then k_J from the last row."""
    n = Wm.shape[0]
    lu_solve(Wm, wpiv, k[:n])
    acc = k[n]
    for j in range(n):
        acc += jac[n, j] * k[j]
    k[n] = acc / inv_hg


@inline
def _reads_filters(jac, i, f_lo, f_hi):
    for f in range(f_lo, f_hi):
        if jac[i, f] != 0.0:
            return True
    return False


@hook
def schur_factor(jac, inv_hg, f_lo, f_hi, cidx, S, piv, dF, n):
    """Factor I/(h gamma) - jac through its filter block F = [f_lo, f_hi) and J (state n): the
    filters' own block of jac is diagonal (-a0: each filter state's derivative reads no other
    filter state) and nothing reads J, so W_FF^-1 = dF is diagonal, J is solved last from its
    row, and only the Schur complement S = W_CC - W_CF dF W_FC over the other states C (``cidx``:
    z, theta_hat, Gamma) needs an LU. z rows read no filter state (W_CF = 0 there), and the
    filters read only z and theta_hat (W_FC = 0 but in C's first n + d states)."""
    nC = cidx.shape[0]
    for f in range(f_lo, f_hi):
        dF[f - f_lo] = 1.0 / (inv_hg - jac[f, f])
    for a in range(nC):
        i = cidx[a]
        for b in range(nC):
            j = cidx[b]
            v = -jac[i, j]
            if a == b:
                v += inv_hg
            S[a, b] = v
    n_read = f_lo - 1  # C's states the filters read: z and theta_hat
    for a in range(n, nC):
        i = cidx[a]
        if not _reads_filters(jac, i, f_lo, f_hi):
            continue
        for b in range(n_read):
            j = cidx[b]
            acc = 0.0
            for f in range(f_lo, f_hi):
                acc += jac[i, f] * dF[f - f_lo] * jac[f, j]
            S[a, b] -= acc
    lu_factor(S, piv)


@hook
def schur_solve(jac, inv_hg, f_lo, f_hi, cidx, S, piv, dF, x, xc, n):
    """x <- (I/(h gamma) - jac)^-1 x with the factors of ``schur_factor``."""
    nC = cidx.shape[0]
    for f in range(f_lo, f_hi):
        x[f] *= dF[f - f_lo]
    for a in range(nC):
        i = cidx[a]
        acc = x[i]
        if a >= n:  # z rows read no filter state
            for f in range(f_lo, f_hi):
                acc += jac[i, f] * x[f]
        xc[a] = acc
    lu_solve(S, piv, xc)
    for a in range(nC):
        x[cidx[a]] = xc[a]
    acc = x[n]  # J from its row: J' reads z only
    for j in range(n):
        acc += jac[n, j] * x[j]
    x[n] = acc / inv_hg
    n_read = f_lo - 1
    for f in range(f_lo, f_hi):  # the filters read z and theta_hat only (see ``schur_factor``)
        acc = x[f]
        for a in range(n_read):
            acc += dF[f - f_lo] * jac[f, cidx[a]] * xc[a]
        x[f] = acc


@inline
def factor(inv_hg, adapt, n, d, jac, sw):
    """Factor I/(h gamma) - jac for the trial's solver (z block, or Schur over the filters)."""
    if adapt is not None:
        f_lo = n + 1 + d  # the filters' block (empty without them)
        schur_factor(jac, inv_hg, f_lo, f_lo + sw.dF.shape[0], sw.cidx, sw.Sm, sw.spiv, sw.dF, n)
    else:
        factor_z_block(jac, inv_hg, sw.Wm, sw.wpiv)


@inline
def solve(inv_hg, adapt, n, d, jac, sw, k):
    """k <- (I/(h gamma) - jac)^-1 k with the factors of ``factor``."""
    if adapt is not None:
        f_lo = n + 1 + d
        schur_solve(jac, inv_hg, f_lo, f_lo + sw.dF.shape[0], sw.cidx, sw.Sm, sw.spiv, sw.dF, k, sw.xc, n)
    else:
        solve_z_block(sw.Wm, sw.wpiv, jac, inv_hg, k)


# --- the step's pieces ------------------------------------------------------------------------


@inline
def underflow_status(ks_last, n):
    """Status of a trial whose step fell below the floor, from the last rejected error estimate
    ks_last (N,): finite (tolerances out of reach), non-finite J only, or non-finite z."""
    for i in range(n):
        if not np.isfinite(ks_last[i]):
            return DIVERGED
    if not np.isfinite(ks_last[n]):
        return COST_OVERFLOW
    return STEP_UNDERFLOW


@inline
def measured_cost(t_a, t_b, y_a, f_a, y_b, f_b, options, k_sample, W, zs, total):
    """The measured cost's samples in (t_a, t_b] (and t = 0 itself) on one step from (y_a, f_a) to
    (y_b, f_b) (N,) at t_a, t_b (s): each z (n,) by cubic Hermite interpolation plus
    N(0, noise_std^2) noise from numba's generator. Sample k is at k sample_dt (the last at t_f;
    n_samples in all, see ``Options``), starting from index k_sample. Returns (the next sample's
    index, ``total`` plus each sample's trapezoid weight times its noisy z^T W z, added one by
    one); zs (>= n,) is scratch."""
    t_final, dt_s, sd, n_samples = options.t_final, options.sample_dt, options.noise_std, options.n_samples
    n = W.shape[0]
    span = t_b - t_a
    while k_sample < n_samples:
        t_s = t_final if k_sample == n_samples - 1 else k_sample * dt_s
        if t_s > t_b:
            break
        r = (t_s - t_a) / span if span > 0 else 0.0
        c0, c1 = (1.0 + 2.0 * r) * (1.0 - r) ** 2, r * (1.0 - r) ** 2
        c2, c3 = r * r * (3.0 - 2.0 * r), r * r * (r - 1.0)
        for j in range(n):
            zs[j] = (c0 * y_a[j] + c1 * span * f_a[j] + c2 * y_b[j] + c3 * span * f_b[j]
                     + sd * np.random.standard_normal())
        weight = 0.5 * dt_s if k_sample == 0 or k_sample == n_samples - 1 else dt_s
        total += weight * quadratic_form(W, zs)
        k_sample += 1
    return k_sample, total


@inline
def track_z(y, n, z_limit, max_abs_z):
    """Update max_abs_z (n,) with |z_j| = |y[j]|; returns whether some |z_j| exceeds z_limit or
    is NaN, or a state after J (an adapting trial's) is not finite."""
    bad = False
    for j in range(n):
        a = abs(y[j])
        if not a <= z_limit:  # also catches NaN
            bad = True
        if a > max_abs_z[j]:
            max_abs_z[j] = a
    for j in range(n + 1, y.shape[0]):
        if not np.isfinite(y[j]):
            bad = True
    return bad


@inline
def record_point(rec, nrec, t, y, f0, u):
    """Write row nrec of ``rec``: t (s), y and its derivative f0 (N,), the input u (m,); returns
    False (writing nothing) when ``rec`` is full."""
    if nrec >= rec.t.shape[0]:
        return False
    rec.t[nrec] = t
    for j in range(y.shape[0]):
        rec.x[nrec, j] = y[j]
        rec.f[nrec, j] = f0[j]
    for j in range(u.shape[0]):
        rec.u[nrec, j] = u[j]
    return True


@inline
def stop_status(bad_z, cost, t, t_final, steps, max_steps):
    """How a trial at time t (s) ends before its next step: a ``TrialStatus`` code, or -1 to go on. bad_z
    from ``track_z``, cost the running J."""
    if bad_z:
        return DIVERGED
    if not np.isfinite(cost):
        return COST_OVERFLOW
    if t >= t_final:
        return OK
    if steps >= max_steps:
        return MAX_STEPS
    return -1


@inline
def stage_point(y, ks, TA, st, ys):
    """Rosenbrock stage st's point ys = y + sum_{j < st} a[st, j] k_j (all (N,))."""
    for i in range(y.shape[0]):
        acc = y[i]
        for j in range(st):
            acc += TA[st, j] * ks[j, i]
        ys[i] = acc


@inline
def stage_rhs(f, ft, ks, TC, TD, st, h, inv_h):
    """Stage st's right-hand side ks[st] = f + h d_st f_t + sum_{j < st} (C[st, j] / h) k_j
    (before the solve); f the field at the stage's point, ft its time derivative (N,), h (s)."""
    for i in range(f.shape[0]):
        acc = f[i] + h * TD[st] * ft[i]
        for j in range(st):
            acc += TC[st, j] * inv_h * ks[j, i]
        ks[st, i] = acc


@inline
def step_error(y, ys, k_last, rtol, atol, yn):
    """The step's new solution yn = ys + k_last (N,) and its error norm: the RMS over components of
    k_last / (atol + rtol max(|y|, |yn|)), 1e10 when not finite."""
    N = y.shape[0]
    err = 0.0
    for i in range(N):
        yn[i] = ys[i] + k_last[i]
        sc = atol + rtol * max(abs(y[i]), abs(yn[i]))
        e = k_last[i] / sc
        err += e * e
    err = np.sqrt(err / N)
    if not np.isfinite(err):
        err = 1e10
    return err


@inline
def accept_step(y, yn, f0, yo, fo, adapt, n):
    """Keep the step's start (y, f0) in (yo, fo) for the measured cost's interpolation; y = yn,
    with an adapting trial's theta_hat put back on its box (the projection of its derivative
    keeps it there up to the local error)."""
    for i in range(y.shape[0]):
        yo[i] = y[i]
        fo[i] = f0[i]
        y[i] = yn[i]
    if adapt is not None:
        low, high = adapt.ident.low, adapt.ident.high
        for k in range(low.shape[0]):
            y[n + 1 + k] = min(max(y[n + 1 + k], low[k]), high[k])


@inline
def next_step(h, err, max_step):
    """The next step size (s) after a step of h with error norm err: grown at most 6x (and to at
    most max_step) if accepted (err <= 1), else shrunk to at least 0.2 h."""
    fac = 0.9 / np.sqrt(np.sqrt(max(err, 1e-10)))  # err ** (-1/4): order-3 estimate
    if err <= 1.0:
        return min(max_step, h * min(6.0, max(0.2, fac)))
    return h * max(0.2, fac)


# --- the driver -------------------------------------------------------------------------------


# The integrator allocates nothing and runs without reference counting (_nrt=False): with it,
# the atomic increments and decrements on the many small arrays cost about 40% of a trial.
@hook
def integrate(terms, y, options, record, seed, model, E_hat, limits, adapt, rec, max_abs_z, w, jw, sw, hw, aw):
    """Integrate y (N,) in place from t = 0 to options.t_final with Rodas4 and error control on
    every component; returns (status, steps, nrec, J_meas, saturated time in s).

    ``options`` an ``Options``; ``record``: write every accepted step into ``rec`` (``Records``);
    ``seed`` the noise's seed; ``E_hat`` (m, p) the controller's estimate; ``limits``, ``adapt``
    the optional bundles (None: not compiled in); ``max_abs_z`` (n,) updated with max_t |z_j|; w,
    jw, sw, hw, aw the scratch. The work is bounded: at most max_steps accepted steps and
    ATTEMPTS_PER_STEP * max_steps attempts (MAX_STEPS), and time_limit s of wall-clock time, read
    every TIME_CHECK_EVERY attempts (TIME_LIMIT). With noise_std > 0 the errors are sampled every
    sample_dt s (cubic Hermite between steps), each sample gets N(0, noise_std^2) noise from
    numba's generator seeded with ``seed``, and the trapezoid sum of the noisy samples' z^T W z
    is returned as the measured J (else 0). Sampled data (limits.control_dt > 0, dividing t_f):
    at t_k = k control_dt the controller measures z and its clipped input is held until t_{k+1};
    each hold interval is integrated on its own (the integrator restarts at every sample with a
    fresh field and Jacobian: it never steps across the input's jump). ``nrec`` is the number of
    records.
    """
    t_final, rtol, atol = options.t_final, options.rtol, options.atol
    h0, max_step, z_limit = options.first_step, options.max_step, options.z_limit
    noise_std = options.noise_std
    max_steps = options.max_steps
    max_attempts, time_limit = ATTEMPTS_PER_STEP * max_steps, options.time_limit
    t_start = monotonic()
    attempts = 0
    f0, fp, ys, yn, yo, fo, ks = sw.f0, sw.fp, sw.ys, sw.yn, sw.yo, sw.fo, sw.ks
    ft, jac = jw.ft, jw.jac
    W = model.W
    mode = mode_of(limits, adapt)
    held = mode.held
    u_max = hw.no_limit
    control_dt = 0.0
    if limits is not None:
        u_max = limits.u_max
        control_dt = limits.control_dt
    n_hold = int(round(t_final / control_dt)) if held else 1
    n = w.xi.shape[0]
    d = 0
    if adapt is not None:
        d = adapt.ident.basis.shape[0]
    N = y.shape[0]
    t = 0.0
    h = min(h0, max_step, t_final)
    steps = 0
    status = OK
    nrec = 0
    J_meas = 0.0
    k_sample = 0
    sat_time = 0.0
    k_hold = 0
    t_next = t_final if not held or n_hold <= 1 else control_dt  # the next breakpoint
    if noise_std > 0:
        np.random.seed(seed)
    sat = False
    if held:
        sat = sample(terms, t, y, options, model, E_hat, u_max, limits, w, hw)
    hit = field(terms, t, y, mode, model, E_hat, u_max, limits, adapt, w, hw, aw, f0)
    if not held:
        sat = hit
    for i in range(N):
        yo[i] = y[i]
        fo[i] = f0[i]
    t_old = 0.0
    while True:
        if noise_std > 0:  # samples in (t_old, t] (and t = 0 itself), interpolated on the last step
            k_sample, J_meas = measured_cost(t_old, t, yo, fo, y, f0, options, k_sample, W, ys, J_meas)
        bad_z = track_z(y, n, z_limit, max_abs_z)
        if held and t >= t_next and t < t_final and not bad_z:
            # A sample: the controller measures and a new hold interval starts from here.
            k_hold += 1
            t_next = t_final if k_hold >= n_hold - 1 else (k_hold + 1) * control_dt
            sat = sample(terms, t, y, options, model, E_hat, u_max, limits, w, hw)
            field(terms, t, y, mode, model, E_hat, u_max, limits, adapt, w, hw, aw, f0)
        if record:
            if not record_point(rec, nrec, t, y, f0, hw.uh if held else w.u):  # u at (t, y)
                status = RECORD_FULL
                break
            nrec += 1
        stop = stop_status(bad_z, y[n], t, t_final, steps, max_steps)
        if stop >= 0:
            status = stop
            break
        jacobian(terms, t, y, f0, sat, mode, model, E_hat, u_max, limits, adapt, w, jw, hw, aw)
        while True:
            if h < STEP_FLOOR * t_final:  # rejected down to nothing
                status = underflow_status(ks[S - 1], n)
                break
            if attempts >= max_attempts:  # the work budget, rejected attempts included
                status = MAX_STEPS
                break
            if attempts % TIME_CHECK_EVERY == 0 and monotonic() - t_start > time_limit:
                status = TIME_LIMIT
                break
            attempts += 1
            last = h >= t_next - t
            if last:
                h = t_next - t
            inv_h = 1.0 / h
            inv_hg = inv_h / GAMMA
            factor(inv_hg, adapt, n, d, jac, sw)
            for st in range(S):
                if st == 0:
                    stage_rhs(f0, ft, ks, TC, TD, st, h, inv_h)
                else:
                    stage_point(y, ks, TA, st, ys)
                    field(terms, t + TCT[st] * h, ys, mode, model, E_hat, u_max, limits, adapt, w, hw, aw, fp)
                    stage_rhs(fp, ft, ks, TC, TD, st, h, inv_h)
                solve(inv_hg, adapt, n, d, jac, sw, ks[st])
            err = step_error(y, ys, ks[S - 1], rtol, atol, yn)
            if err <= 1.0:
                t_old = t
                t = t_next if last else t + h
                if sat:
                    sat_time += t - t_old
                accept_step(y, yn, f0, yo, fo, adapt, n)
                h = next_step(h, err, max_step)
                break
            h = next_step(h, err, max_step)
        if status != OK:
            break
        steps += 1
        hit = field(terms, t, y, mode, model, E_hat, u_max, limits, adapt, w, hw, aw, f0)
        if not held:
            sat = hit
    if status == OK and noise_std > 0 and not np.isfinite(J_meas):
        status = MEASUREMENT_OVERFLOW
    return status, steps, nrec, J_meas, sat_time


# --- entry points -----------------------------------------------------------------------------


@jit(nogil=True, error_model="numpy")
def run(system, problem, limits, adapt, options, out, rec, first, last):
    """Trials ``first .. last - 1`` of ``problem`` (a ``Problem``) with ``options``, into ``out`` (an
    ``Output``), for the system whose ``affine_terms`` is at ``system`` (``function_addresses``);
    with options.record the trial ``first`` writes ``rec`` (``Records``, room for every step the
    budget allows). ``limits`` (``Limits``) and ``adapt`` (``Adaptive``) are None for a trial
    without them. Each trial allocates its scratch and runs ``integrate``; an exception raised by
    the system's function ends that trial with the status MODEL_ERROR. Releases the GIL: threads
    may run disjoint slices of one ``out``."""
    terms = function_at(system)
    model = problem.model
    n = model.P.shape[0]
    m = model.rdeg.shape[0]
    p = model.true_E.shape[1]
    N = problem.y0.shape[1]
    for k in range(first, last):
        y = problem.y0[k].copy()
        w, jw, sw, hw, aw = work(n, m, p, N, model.dref, adapt)
        record = options.record and k == first
        try:
            status, steps, nrec, J_meas, sat_time = integrate(terms, y, options, record, problem.seed[k], model,
                                                              problem.E_hat[k], limits, adapt, rec, out.max_abs_z[k],
                                                              w, jw, sw, hw, aw)
        except Exception:  # noqa: BLE001  (numba catches only Exception, and gives no details)
            status, steps, nrec, J_meas, sat_time = MODEL_ERROR, 0, 0, np.nan, 0.0
            y[n] = np.nan
        out.J[k] = y[n]
        out.J_measured[k] = J_meas
        out.status[k] = status
        out.steps[k] = steps
        out.saturated[k] = sat_time / options.t_final
        out.nrec[k] = nrec
        for i in range(N):
            out.final[k, i] = y[i]


@numba.njit(error_model="numpy")
def _field_at(terms, t, y, model, E_hat, limits, adapt):
    """The vector field at (t, y (N,)) and the scratch it leaves: (f (N,), sat, mode, u_max, work)."""
    n, m, p = model.P.shape[0], model.rdeg.shape[0], model.true_E.shape[1]
    w, jw, sw, hw, aw = work(n, m, p, y.shape[0], model.dref, adapt)
    mode = mode_of(limits, adapt)
    u_max = hw.no_limit
    if limits is not None:
        u_max = limits.u_max
    f = np.empty(y.shape[0])
    sat = field(terms, t, y, mode, model, E_hat, u_max, limits, adapt, w, hw, aw, f)
    return f, sat, mode, u_max, w, jw, hw, aw


@jit(error_model="numpy")
def field_at(system, t, y, model, E_hat, limits, adapt):
    """The vector field at (t, y (N,)): returns ([z', J', ...] (N,), u (m,), ||Q||^2 at y's state)."""
    dx, _, _, _, w, _, _, _ = _field_at(function_at(system), t, y, model, E_hat, limits, adapt)
    q_sq = 0.0
    for j in range(w.Qv.shape[0]):
        q_sq += w.Qv[j] * w.Qv[j]
    return dx, w.u.copy(), q_sq


@jit(error_model="numpy")
def field_jacobian(system, t, y, model, E_hat, limits, adapt):
    """The integrator's Jacobian at (t, y (N,)): returns (d(field)/dy (N, N), d(field)/dt (N,))."""
    terms = function_at(system)
    y = y.copy()
    f0, sat, mode, u_max, w, jw, hw, aw = _field_at(terms, t, y, model, E_hat, limits, adapt)
    jacobian(terms, t, y, f0, sat, mode, model, E_hat, u_max, limits, adapt, w, jw, hw, aw)
    return jw.jac.copy(), jw.ft.copy()


def _layout_key(args) -> tuple:
    """What decides the compiled signature of ``args`` at the top level, cheaply: each array's
    dtype, dimensions, contiguity and writability, each other argument's type. The bundles
    (``Problem``, ``Options``, ...) are built by ``iac_gym.engine.trials`` from writable C
    float64 (int64 where marked) arrays of fixed dimensions and from Python floats, ints and
    bools, so their type is their class."""
    return tuple((a.dtype.num, a.ndim, a.flags.c_contiguous, a.flags.writeable) if isinstance(a, np.ndarray)
                 else type(a) for a in args)


def _kind(args) -> str:
    """The kind of trial a call compiles for, from its bundles (for the compile's announcement)."""
    kinds = [name for name, bundle in (("limited", Limits), ("adapting", Adaptive)) if any(isinstance(a, bundle)
                                                                                            for a in args)]
    return " and ".join(kinds) or "plain"


class EntryPoint:
    """A kernel function called from Python with a system's ``function_addresses`` first.

    The system enters as two integers (the addresses of its compiled ``affine_terms``), not as
    its function: every system shares the entry point's machine code and its cache entry, and a
    new system compiles only its own ``affine_terms``. Compiled on the first call with each
    layout of the arguments (a compilation, not a load from the cache, is announced once on
    stderr); later calls with that layout go straight to the compiled code's native entry
    (numba's own dispatch would type every bundle again, which costs a good fraction of a short
    trial).
    """

    def __init__(self, dispatcher):
        self.dispatcher = dispatcher
        self._native: dict = {}

    def native(self, system, *args):
        """The compiled code's native entry for the layout of ``args`` (compiled or loaded from the
        cache on the first call with that layout), to be called as ``native(system, *args)``."""
        key = _layout_key(args)
        native = self._native.get(key)
        if native is None:
            signature = (numba.types.UniTuple(numba.types.int64, 2), *(numba.typeof(a) for a in args))
            if signature not in self.dispatcher.overloads:
                self._compile(signature, _kind(args))
            native = self._native[key] = self.dispatcher.overloads[signature].entry_point
        return native

    def __call__(self, system, *args):
        return self.native(system, *args)(system, *args)

    def _compile(self, signature, kind: str) -> None:
        self.dispatcher.disable_compile(False)
        try:
            with event.install_listener("numba:compile", _Announcement(self.dispatcher, kind)):
                try:
                    self.dispatcher.compile(signature)
                except Exception as exc:  # noqa: BLE001 (a cache entry that does not load: damage)
                    if isinstance(exc, numba.core.errors.TypingError):
                        raise
                    discard_damaged(exc)
                    self.dispatcher.compile(signature)
        finally:
            self.dispatcher.disable_compile()  # compiled only for the layouts asked for here


COMPILE_TIME = "about half a minute of CPU on a 2-core machine"
"""What the announcement of a kernel compilation says it takes (an entry point's first compilation
for one kind of trial, measured by ``benchmarks/compile_time.py``); every later process loads it
from the cache in about a second."""


class _Announcement(event.Listener):
    """One line on stderr when numba starts compiling an entry point for a kind of trial (numba's
    "numba:compile" event is sent only on a cache miss: a load from the cache says nothing)."""

    def __init__(self, dispatcher, kind: str):
        self.dispatcher, self.kind, self.said = dispatcher, kind, False

    def on_start(self, ev):
        if not self.said and ev.data["dispatcher"] is self.dispatcher:
            self.said = True
            folder = active_folder()
            where = f"it is cached in {folder}" if folder is not None else "not cached: compiled in memory"
            print(f"iac_gym: compiling the simulation kernel ({self.dispatcher.py_func.__name__}, {self.kind} "
                  f"trials), once for this installation: {COMPILE_TIME}; {where}", file=sys.stderr, flush=True)

    def on_end(self, ev):
        pass


ENTRY_POINTS = ("run", "field_at", "field_jacobian")
entry = SimpleNamespace(**{name: EntryPoint(globals()[name]) for name in ENTRY_POINTS})
"""The entry points, each called as ``entry.NAME(terms, *args)``."""
