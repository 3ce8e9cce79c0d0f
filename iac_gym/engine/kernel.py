"""The compiled closed-loop trial: one Rosenbrock driver for every kind of trial (see
``iac_gym.simulate`` for the method).

Compiled once per installation and shared by every system: the system's ``affine_terms`` is the
first argument of every function that evaluates the model (``terms``, a numba first-class
function of the signature ``SYSTEM_SIGNATURE``), never a global, so no function here depends on
a particular system. The layout of options, statuses and records is ``iac_gym.engine.layout``.

One trial integrates y = [z (n), J, extra states] from t = 0 to t_f with Rodas4 (``integrate``).
What differs between trials is a *problem*, fixed for the trial and read by a few hooks:

- ``field``: the closed loop's vector field. Continuous control (the paper's), with the input
  clipped to limits if any; or sampled-data control (the input held between samples); or the
  adapting loop, whose extra states are the X-swapping identifier's and whose plant may differ
  from the controller's model. The controller (``control``) and the plant (``plant_sum``) are
  each written once.
- ``jacobian``: from the ISS structure (``iss_jacobian``; ``adaptive_jacobian`` adds the
  identifier's rows by the chain rule), or by forward differences where that structure does not
  hold (a held or clipped input, model error).
- ``factor`` / ``solve``: the linear solve of each stage, by the z block's LU (J feeds nothing
  back) or, with the identifier's filters, through their diagonal block (a Schur complement).
- the driver itself: the next hold breakpoint (a sample of the controller) and, after each
  accepted step, the projection of an adapting estimate onto its box.

Interface. Arrays are float64 unless marked int (int64); n states, m outputs, p regressors,
d parameters, N the length of y, S = 6 stages. A trial reads the closed loop's ``Model``, the
estimate, the input limits, the ``Identifier`` and the ``Plant``, its options from flat arrays
indexed by the layout's constants, and its ``Mode`` (derived once); it writes ``Records`` and an
``Output``; scratch arrays are grouped by their use (``FieldWork``, ``JacobianWork``, ...).

All functions use numpy's error model: a division by zero inside the model gives inf or NaN
(and so a non-ok status) instead of raising from compiled code; an exception the system's
function raises anyway ends that trial with STATUS_MODEL_ERROR (in a batch, the other trials
are unaffected).

Entry points (``entry``): ``trial`` (one trial, with records), ``trial_batch`` (B trials in
parallel), ``field`` and ``field_jacobian`` (the vector field and the integrator's Jacobian at
one point, for inspection and tests).
"""

import re
import sys
import time
from collections import namedtuple
from types import SimpleNamespace

import numba
import numpy as np
from llvmlite import ir
from numba.core import cgutils
from numba.extending import intrinsic

from iac_gym._linalg import lu_factor, lu_solve, quadratic_form
from iac_gym.control import iss_control
from iac_gym.engine.cache import discard_damaged, is_package_function, jit, kernel_folder
from iac_gym.engine.layout import (  # the option indices, statuses and record types
    ATOL,
    ATTEMPTS_PER_STEP,
    CONTROL_DT,
    FIRST_STEP,
    LAW_FILTERS,
    LAW_LEAST_SQUARES,
    LAW_OFF,
    MAX_STEP,
    MAX_STEPS,
    N_SAMPLES,
    NOISE_IN_LOOP,
    NOISE_SEED,
    NOISE_STD,
    RECORD,
    RTOL,
    SAMPLE_DT,
    STATUS_COST_OVERFLOW,
    STATUS_DIVERGED,
    STATUS_MAX_STEPS,
    STATUS_MEASUREMENT_OVERFLOW,
    STATUS_MODEL_ERROR,
    STATUS_OK,
    STATUS_RECORD_FULL,
    STATUS_STEP_UNDERFLOW,
    STATUS_TIME_LIMIT,
    STEP_FLOOR,
    T_FINAL,
    TIME_CHECK_EVERY,
    TIME_LIMIT,
    Z_LIMIT,
    Records,
)
from iac_gym.engine.layout import adaptive_layout as _adaptive_layout

EPS = 1.4901161193847656e-08  # sqrt(machine epsilon): the relative step of every forward difference

Mode = namedtuple("Mode", "held limited adaptive nominal")
Mode.__doc__ = """The kind of a trial, derived once by ``mode_of``: held (sampled-data control),
limited (some input has a finite limit), adaptive (y has states after J: the identifier's),
nominal (the plant is the controller's model: no model error)."""

FieldWork = namedtuple("FieldWork", "xi yd b A Qv vs u work piv tp")
JacobianWork = namedtuple("JacobianWork", "jac ft q0 dQ dQt y1 f1 dz")
StepWork = namedtuple("StepWork", "f0 fp ys yn yo fo ks Wm wpiv cidx Sm spiv dF xc")
HeldWork = namedtuple("HeldWork", "uh zm")
AdaptiveWork = namedtuple("AdaptiveWork", "E_hat bp Ap Qp fk phi xv th tf g gw")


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


# --- scratch ----------------------------------------------------------------------------------


@jit(error_model="numpy")
def work(n, m, p, N, dref, S, ident):
    """Every scratch array of one trial on a vector of length N (n + 1 without extra states).

    FieldWork: xi (n,), yd (m, r_max + 1), b (m,), A (m, m), Qv (p,), vs, u (m,), work (m, m),
    piv (m,) int, tp (K,) powers of t. JacobianWork: jac (N, N), ft (N,); q0 (p,), dQ (p, n),
    dQt (p,) of the system's Q; y1, f1 (N,) a perturbed point and its field; dz (n,). StepWork:
    f0, fp, ys, yn, yo, fo (N,), ks (S, N) the stages; Wm (n, n), wpiv (n,) int the z block's LU;
    cidx (nC,) int, Sm (nC, nC), spiv (nC,) int, dF (nF,), xc (nC,) the Schur solve over the nF
    filter states (nC = N - nF; empty without them). HeldWork: uh (m,) the held input, zm (N,)
    the controller's measured state. AdaptiveWork: see ``adaptive_field``.
    """
    d = ident.basis.shape[0]
    w = FieldWork(xi=np.empty(n), yd=np.empty((m, dref.shape[1])), b=np.empty(m), A=np.empty((m, m)),
                  Qv=np.empty(p), vs=np.empty(m), u=np.empty(m), work=np.empty((m, m)),
                  piv=np.empty(m, dtype=np.int64), tp=np.empty(dref.shape[2]))
    jw = JacobianWork(jac=np.empty((N, N)), ft=np.empty(N), q0=np.empty(p), dQ=np.empty((p, n)), dQt=np.empty(p),
                      y1=np.empty(N), f1=np.empty(N), dz=np.empty(n))
    nF = 0
    if N > n + 1:
        i_theta, i_omega0, i_omega, i_gamma, _ = adaptive_layout(n, m, d, ident.law)
        nF = i_gamma - i_omega0
    nC = N - nF if N > n + 1 else 0
    cidx = np.empty(nC, dtype=np.int64)  # every state but the filters
    if nC > 0:
        for a in range(n + 1 + d):
            cidx[a] = a
        for a in range(n + 1 + d + nF, N):
            cidx[a - nF] = a
    sw = StepWork(f0=np.empty(N), fp=np.empty(N), ys=np.empty(N), yn=np.empty(N), yo=np.empty(N), fo=np.empty(N),
                  ks=np.empty((S, N)), Wm=np.empty((n, n)), wpiv=np.empty(n, dtype=np.int64), cidx=cidx,
                  Sm=np.empty((nC, nC)), spiv=np.empty(nC, dtype=np.int64), dF=np.empty(nF), xc=np.empty(nC))
    hw = HeldWork(uh=np.zeros(m), zm=np.zeros(N))
    aw = AdaptiveWork(E_hat=np.empty((m, p)), bp=np.empty(m), Ap=np.empty((m, m)), Qp=np.empty(p),
                      fk=np.empty(m), phi=np.empty((m, d)), xv=np.empty(m), th=np.empty(d), tf=np.zeros(m),
                      g=np.empty(d), gw=np.empty(d))
    return w, jw, sw, hw, aw


adaptive_layout = jit(inline="always", error_model="numpy")(_adaptive_layout)


@jit(error_model="numpy")
def mode_of(y, model, u_max, sopts, plant):
    """The ``Mode`` of a trial on y (N,)."""
    nominal = not plant.distinct
    for i in range(plant.viscous.shape[0]):
        if plant.viscous[i] != 0.0 or plant.coulomb[i] != 0.0:
            nominal = False
    limited = False
    for i in range(u_max.shape[0]):
        if u_max[i] < np.inf:
            limited = True
    return Mode(held=sopts[CONTROL_DT] > 0, limited=limited, adaptive=y.shape[0] > model.P.shape[0] + 1,
                nominal=nominal)


# --- the closed loop: reference, controller, plant --------------------------------------------


@jit(_nrt=False, inline="always", error_model="numpy")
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


@jit(_nrt=False, inline="always", error_model="numpy")
def system_at(terms, t, z, params, model, w):
    """The reference at t (into w.yd), the state xi = xi_ref + z (n,) (into w.xi) and the system's
    b, A, Q there with ``params`` (into w.b, w.A, w.Qv)."""
    rdeg, offs = model.rdeg, model.offs
    reference(t, model.dref, rdeg, w.tp, w.yd)
    for i in range(rdeg.shape[0]):
        for d in range(rdeg[i]):
            w.xi[offs[i] + d] = w.yd[i, d] + z[offs[i] + d]
    terms(w.xi, t, params, w.b, w.A, w.Qv)


@jit(_nrt=False, inline="always", error_model="numpy")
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


@jit(_nrt=False, inline="always", error_model="numpy")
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


@jit(_nrt=False, error_model="numpy")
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


@jit(_nrt=False, inline="always", error_model="numpy")
def field(terms, t, y, mode, model, E_hat, u_max, ident, plant, w, hw, aw, dx):
    """The closed loop's vector field dx (N,) at t (s) and y (N,) for the trial's kind of control
    (``control_field`` or ``adaptive_field``). Returns whether some input is at its limit."""
    if mode.adaptive:
        adaptive_field(terms, t, y, model, ident, plant, w, aw, dx)
        return False
    return control_field(terms, t, y, mode.held, mode.limited, model, E_hat, u_max, hw.uh, aw.tf, w, dx)


@jit(_nrt=False, error_model="numpy")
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


@jit(_nrt=False, error_model="numpy")
def sample_control(terms, t, y, opts, sopts, model, E_hat, u_max, w, hw):
    """The sampled controller at t: measures z (plus noise with NOISE_IN_LOOP), computes and clips
    the input into hw.uh. Returns whether some input is at its limit."""
    n = w.xi.shape[0]
    noisy = sopts[NOISE_IN_LOOP] != 0.0 and opts[NOISE_STD] > 0
    hw.zm[n] = y[n]
    for i in range(n):
        hw.zm[i] = y[i]
        if noisy:
            hw.zm[i] += opts[NOISE_STD] * np.random.standard_normal()
    system_at(terms, t, hw.zm, model.params, model, w)
    control(hw.zm, model, E_hat, w)
    hit = saturate(w.u, u_max)
    for i in range(hw.uh.shape[0]):
        hw.uh[i] = w.u[i]
    return hit


# --- the adapting loop: the X-swapping identifier and a plant with model error ----------------
# The vector is [z (n), J, theta_hat (d), Omega_0 (m), Omega (m d), Gamma (d d)] (the last three
# blocks present by law, see ``adaptive_layout``): the X-swapping identifier of Krstic,
# Kanellakopoulos and Kokotovic (1995), Sec. 6.3 (see ``iac_gym.adaptation`` for the equations),
# on the rows y_i^(r_i) = b_i + (A u)_i + sum_k theta_k (B_k Q)_i where theta enters, and a
# plant that may differ from the controller's model (``Plant``: other physical constants, joint
# friction).


@jit(_nrt=False, inline="always", error_model="numpy")
def identifier_field(y, n, ident, aw, dx):
    """The identifier's part of dx: theta_hat', Omega_0', Omega', Gamma' from the state y and the
    signals aw.fk, aw.phi, aw.xv, aw.th of ``adaptive_field`` (equations: ``iac_gym.adaptation``)."""
    basis, low, high, law = ident.basis, ident.low, ident.high, ident.law
    d = basis.shape[0]
    m = basis.shape[1]
    i_theta, i_omega0, i_omega, i_gamma, N = adaptive_layout(n, m, d, law)
    fk, phi, xv, th, g, gw = aw.fk, aw.phi, aw.xv, aw.th, aw.g, aw.gw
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
    ls = law == LAW_LEAST_SQUARES
    G = ident.gain
    norm = 1.0
    for k in range(d):
        g[k] = 0.0
    for i in range(m):
        eps = xv[i] - y[i_omega0 + i]
        for k in range(d):
            eps -= y[i_omega + i * d + k] * th[k]
        for k in range(d):
            g[k] += y[i_omega + i * d + k] * eps
            acc = 0.0  # (Gamma Omega_i)_k
            for l in range(d):
                acc += (y[i_gamma + k * d + l] if ls else G[k, l]) * y[i_omega + i * d + l]
            norm += ident.normalisation * y[i_omega + i * d + k] * acc
    for k in range(d):
        acc = 0.0
        for l in range(d):
            acc += (y[i_gamma + k * d + l] if ls else G[k, l]) * g[l]
        acc /= norm
        v = y[i_theta + k]
        if (v >= high[k] and acc > 0.0) or (v <= low[k] and acc < 0.0):
            acc = 0.0  # projection onto the box: the estimate does not leave it
        dx[i_theta + k] = acc
    if ls:
        for k in range(d * d):
            dx[i_gamma + k] = 0.0
        for i in range(m):
            for k in range(d):
                acc = 0.0
                for l in range(d):
                    acc += y[i_gamma + k * d + l] * y[i_omega + i * d + l]
                gw[k] = acc  # (Gamma Omega_i)_k
            for k in range(d):
                for l in range(d):
                    dx[i_gamma + k * d + l] -= gw[k] * gw[l] / norm


@jit(_nrt=False, error_model="numpy")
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
    if plant.distinct:
        terms(xi, t, plant.params, aw.bp, aw.Ap, aw.Qp)
    else:
        for i in range(m):
            aw.bp[i] = b[i]
            for j in range(m):
                aw.Ap[i, j] = A[i, j]
        for j in range(p):
            aw.Qp[j] = Qv[j]
    for i in range(m):
        vel = xi[offs[i] + rdeg[i] - 1]
        aw.tf[i] = plant.viscous[i] * vel
        if plant.coulomb[i] != 0.0:
            aw.tf[i] += plant.coulomb[i] * np.tanh(vel / plant.coulomb_speed)
    plant_sum(y, u, aw.tf, aw.bp, aw.Ap, aw.Qp, model.true_E, w.yd, rdeg, offs, dx)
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


@jit(_nrt=False, inline="always", error_model="numpy")
def cost_row(W, y, jac):
    """J's row of the Jacobian, exact: dJ'/dz_k = ((W + W^T) z)_k for the n errors (J' = z^T W z)."""
    n = W.shape[0]
    for k in range(n):
        acc = 0.0
        for j in range(n):
            acc += (W[k, j] + W[j, k]) * y[j]
        jac[n, k] = acc


@jit(_nrt=False, error_model="numpy")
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


@jit(_nrt=False, error_model="numpy")
def fd_jacobian(terms, t, y, f0, mode, model, E_hat, u_max, ident, plant, w, jw, hw, aw):
    """The Jacobian by forward differences of ``field`` at (t, y) with field f0 (N,), into jw.jac
    and jw.ft: for a held or clipped input, or model error (where the ISS structure does not
    hold). The columns of an adapting trial's filters and Gamma first (see ``identifier_columns``),
    then those of z and theta_hat; J's column is zero (J feeds nothing back) and its row exact.
    Overwrites w (and, for continuous control, the input in it) and aw's signals."""
    jac, ft, f1, y1 = jw.jac, jw.ft, jw.f1, jw.y1
    N = y.shape[0]
    n = w.xi.shape[0]
    n_state = N if not mode.adaptive else n + 1 + ident.basis.shape[0]  # columns through the field
    if mode.adaptive:
        identifier_columns(y, f0, n, ident, aw, jac, y1, f1)
    for k in range(n_state):
        if k == n:
            continue
        dk = EPS * max(1.0, abs(y[k]))
        keep = y[k]
        y[k] = keep + dk
        field(terms, t, y, mode, model, E_hat, u_max, ident, plant, w, hw, aw, f1)
        y[k] = keep
        for i in range(N):
            jac[i, k] = (f1[i] - f0[i]) / dk
    cost_row(model.W, y, jac)
    for i in range(N):
        jac[i, n] = 0.0
    for k in range(n + 1, n_state):
        jac[n, k] = 0.0
    dt = EPS * max(1.0, t)
    field(terms, t + dt, y, mode, model, E_hat, u_max, ident, plant, w, hw, aw, f1)
    for i in range(N):
        ft[i] = (f1[i] - f0[i]) / dt
    ft[n] = 0.0


@jit(_nrt=False, error_model="numpy")
def identifier_columns(y, f0, n, ident, aw, jac, y1, f1):
    """jac's columns of the filters and Gamma (rows of the identifier only; the plant and the
    controller do not read these states), by forward differences of ``identifier_field``; leaves
    y1 = y."""
    N = y.shape[0]
    d = ident.basis.shape[0]
    for i in range(N):
        y1[i] = y[i]
    for k in range(n + 1 + d, N):
        for i in range(n + 1):
            jac[i, k] = 0.0
        dk = EPS * max(1.0, abs(y[k]))
        y1[k] = y[k] + dk
        identifier_field(y1, n, ident, aw, f1)
        y1[k] = y[k]
        for i in range(n + 1, N):
            jac[i, k] = (f1[i] - f0[i]) / dk


@jit(_nrt=False, inline="always", error_model="numpy")
def signal_column(y, f0, n, ident, aw, f1, dk, jac, ft, dz, dsdt, col):
    """Add the chain-rule term of one perturbed identifier signal (already perturbed by dk in aw):
    jac[id rows, :n] += c dz^T and ft[id rows] += c dsdt with c = d(identifier field)/d(signal);
    or, if col >= 0, write c into jac[id rows, col] (dz, dsdt unused)."""
    N = y.shape[0]
    identifier_field(y, n, ident, aw, f1)
    for i in range(n + 1, N):
        c = (f1[i] - f0[i]) / dk
        if col >= 0:
            jac[i, col] = c
        else:
            for j in range(n):
                jac[i, j] += c * dz[j]
            ft[i] += c * dsdt


@jit(_nrt=False, error_model="numpy")
def adaptive_jacobian(terms, t, y, f0, model, ident, w, jw, aw):
    """The adapting trial's Jacobian for a plant without model error, from the ISS structure: the
    z block is ``iss_jacobian``'s (with E_hat = E(theta_hat)); z_acc depends on theta_hat through
    -E_hat Q, so d z_acc,i / d theta_k = -(B_k Q)_i; the identifier depends on z and theta_hat
    only through its signals fk = b + A u = z_acc + y_d^(r) - E Q, x = y_d^(r-1) + z and
    phi = B_k Q, whose derivatives follow from dQ/dxi and dQ/dt (chain rule; the identifier's own
    derivatives by forward differences of ``identifier_field``, which costs no model evaluation).
    ``aw`` must hold the signals of the field call at (t, y) that gave f0."""
    rdeg, offs, dref, true_E, basis = model.rdeg, model.offs, model.dref, model.true_E, ident.basis
    jac, ft, y1, f1, dz = jw.jac, jw.ft, jw.y1, jw.f1, jw.dz
    N = y.shape[0]
    n = w.xi.shape[0]
    m = rdeg.shape[0]
    p = true_E.shape[1]
    d = basis.shape[0]
    iss_jacobian(terms, t, y, model, aw.E_hat, w, jw)  # z and J rows and columns; leaves w.yd at t
    dQ, dQt, yd = jw.dQ, jw.dQt, w.yd
    for i in range(N):
        for k in range(n + 1 if i <= n else 0, N):
            jac[i, k] = 0.0
        if i > n:
            ft[i] = 0.0
    identifier_columns(y, f0, n, ident, aw, jac, y1, f1)
    for i in range(m):
        row = offs[i] + rdeg[i] - 1
        for k in range(d):
            v = y[n + 1 + k]
            if ident.low[k] <= v <= ident.high[k]:  # the controller uses the estimate on the box
                jac[row, n + 1 + k] = -aw.phi[i, k]
    # theta_hat columns of the identifier rows: th_k and, through u, fk_i = ... - (E_hat Q)_i.
    for k in range(d):
        dk = EPS * max(1.0, abs(aw.th[k]))
        keep = aw.th[k]
        aw.th[k] = keep + dk
        for i in range(m):
            aw.fk[i] -= aw.phi[i, k] * dk
        signal_column(y, f0, n, ident, aw, f1, dk, jac, ft, dz, 0.0, n + 1 + k)
        aw.th[k] = keep
        for i in range(m):
            aw.fk[i] += aw.phi[i, k] * dk
    # z columns and t of the identifier rows, through the signals.
    for i in range(m):
        r = rdeg[i]
        row = offs[i] + r - 1
        # fk_i
        for j in range(n):
            acc = jac[row, j]
            for l in range(p):
                acc -= true_E[i, l] * dQ[l, j]
            dz[j] = acc
        ydr1 = 0.0  # d/dt of y_d^(r): the r-th derivative's polynomial differentiated once more
        tk = 1.0
        for k in range(1, dref.shape[2]):
            ydr1 += k * dref[i, r, k] * tk
            tk *= t
        dsdt = ft[row] + ydr1
        for l in range(p):
            dsdt -= true_E[i, l] * dQt[l]
        keep = aw.fk[i]
        dk = EPS * max(1.0, abs(keep))
        aw.fk[i] = keep + dk
        signal_column(y, f0, n, ident, aw, f1, dk, jac, ft, dz, dsdt, -1)
        aw.fk[i] = keep
        # x_i
        for j in range(n):
            dz[j] = 0.0
        dz[row] = 1.0
        keep = aw.xv[i]
        dk = EPS * max(1.0, abs(keep))
        aw.xv[i] = keep + dk
        signal_column(y, f0, n, ident, aw, f1, dk, jac, ft, dz, yd[i, r], -1)
        aw.xv[i] = keep
        # phi_ik
        for k in range(d):
            for j in range(n):
                acc = 0.0
                for l in range(p):
                    acc += basis[k, i, l] * dQ[l, j]
                dz[j] = acc
            dsdt = 0.0
            for l in range(p):
                dsdt += basis[k, i, l] * dQt[l]
            keep = aw.phi[i, k]
            dk = EPS * max(1.0, abs(keep))
            aw.phi[i, k] = keep + dk
            signal_column(y, f0, n, ident, aw, f1, dk, jac, ft, dz, dsdt, -1)
            aw.phi[i, k] = keep


@jit(_nrt=False, inline="always", error_model="numpy")
def jacobian(terms, t, y, f0, sat, mode, model, E_hat, u_max, ident, plant, w, jw, hw, aw):
    """The trial's Jacobian at (t, y) with field f0 into jw.jac, jw.ft; sat: whether an input was at
    its limit at (t, y)."""
    if mode.adaptive and mode.nominal:
        adaptive_jacobian(terms, t, y, f0, model, ident, w, jw, aw)
    elif mode.adaptive or mode.held or sat:
        fd_jacobian(terms, t, y, f0, mode, model, E_hat, u_max, ident, plant, w, jw, hw, aw)
    else:
        iss_jacobian(terms, t, y, model, E_hat, w, jw)


# --- the stage's linear solve -----------------------------------------------------------------


@jit(_nrt=False, error_model="numpy")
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


@jit(_nrt=False, error_model="numpy")
def solve_z_block(Wm, wpiv, jac, inv_hg, k):
    """Solve (I/(h gamma) - jac) x = k (N = n + 1,) in place with the factors of
    ``factor_z_block``: k_z by the LU, then k_J from the last row."""
    n = Wm.shape[0]
    lu_solve(Wm, wpiv, k[:n])
    acc = k[n]
    for j in range(n):
        acc += jac[n, j] * k[j]
    k[n] = acc / inv_hg


@jit(_nrt=False, inline="always", error_model="numpy")
def _reads_filters(jac, i, f_lo, f_hi):
    for f in range(f_lo, f_hi):
        if jac[i, f] != 0.0:
            return True
    return False


@jit(_nrt=False, error_model="numpy")
def schur_factor(jac, inv_hg, f_lo, f_hi, cidx, S, piv, dF):
    """Factor I/(h gamma) - jac through its filter block F = [f_lo, f_hi): the filters' own block
    of jac is diagonal (-a0: each filter state's derivative reads no other filter state), so
    W_FF^-1 = dF is diagonal and only the Schur complement S = W_CC - W_CF dF W_FC over the
    other states C (``cidx``) needs an LU. z and J rows read no filter state (W_CF = 0 there)."""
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
    for a in range(nC):
        i = cidx[a]
        if not _reads_filters(jac, i, f_lo, f_hi):  # z and J rows
            continue
        for b in range(nC):
            j = cidx[b]
            acc = 0.0
            for f in range(f_lo, f_hi):
                acc += jac[i, f] * dF[f - f_lo] * jac[f, j]
            S[a, b] -= acc
    lu_factor(S, piv)


@jit(_nrt=False, error_model="numpy")
def schur_solve(jac, f_lo, f_hi, cidx, S, piv, dF, x, xc):
    """x <- (I/(h gamma) - jac)^-1 x with the factors of ``schur_factor``."""
    nC = cidx.shape[0]
    for f in range(f_lo, f_hi):
        x[f] *= dF[f - f_lo]
    for a in range(nC):
        i = cidx[a]
        acc = x[i]
        for f in range(f_lo, f_hi):
            acc += jac[i, f] * x[f]
        xc[a] = acc
    lu_solve(S, piv, xc)
    for a in range(nC):
        x[cidx[a]] = xc[a]
    for f in range(f_lo, f_hi):
        acc = x[f]
        for a in range(nC):
            acc += dF[f - f_lo] * jac[f, cidx[a]] * xc[a]
        x[f] = acc


@jit(_nrt=False, inline="always", error_model="numpy")
def factor(inv_hg, mode, n, d, jac, sw):
    """Factor I/(h gamma) - jac for the trial's solver (z block, or Schur over the filters)."""
    if mode.adaptive:
        f_lo = n + 1 + d  # the filters' block (empty without them)
        schur_factor(jac, inv_hg, f_lo, f_lo + sw.dF.shape[0], sw.cidx, sw.Sm, sw.spiv, sw.dF)
    else:
        factor_z_block(jac, inv_hg, sw.Wm, sw.wpiv)


@jit(_nrt=False, inline="always", error_model="numpy")
def solve(inv_hg, mode, n, d, jac, sw, k):
    """k <- (I/(h gamma) - jac)^-1 k with the factors of ``factor``."""
    if mode.adaptive:
        f_lo = n + 1 + d
        schur_solve(jac, f_lo, f_lo + sw.dF.shape[0], sw.cidx, sw.Sm, sw.spiv, sw.dF, k, sw.xc)
    else:
        solve_z_block(sw.Wm, sw.wpiv, jac, inv_hg, k)


# --- the step's pieces ------------------------------------------------------------------------


@jit(_nrt=False, error_model="numpy")
def underflow_status(ks_last, n):
    """Status of a trial whose step fell below the floor, from the last rejected error estimate
    ks_last (N,): finite (tolerances out of reach), non-finite J only, or non-finite z."""
    for i in range(n):
        if not np.isfinite(ks_last[i]):
            return STATUS_DIVERGED
    if not np.isfinite(ks_last[n]):
        return STATUS_COST_OVERFLOW
    return STATUS_STEP_UNDERFLOW


@jit(_nrt=False, error_model="numpy")
def measured_cost(t_a, t_b, y_a, f_a, y_b, f_b, opts, n_samples, k_sample, W, zs, total):
    """The measured cost's samples in (t_a, t_b] (and t = 0 itself) on one step from (y_a, f_a) to
    (y_b, f_b) (N,) at t_a, t_b (s): each z (n,) by cubic Hermite interpolation plus
    N(0, NOISE_STD^2) noise from numba's generator. Sample k is at k SAMPLE_DT (the last at t_f),
    starting from index k_sample. Returns (the next sample's index, ``total`` plus each sample's
    trapezoid weight times its noisy z^T W z, added one by one); zs (>= n,) is scratch."""
    t_final, dt_s, sd = opts[T_FINAL], opts[SAMPLE_DT], opts[NOISE_STD]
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


@jit(_nrt=False, error_model="numpy")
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


@jit(_nrt=False, error_model="numpy")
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


@jit(_nrt=False, error_model="numpy")
def stop_status(bad_z, cost, t, t_final, steps, max_steps):
    """How a trial at time t (s) ends before its next step: a ``STATUS_*``, or -1 to go on. bad_z
    from ``track_z``, cost the running J."""
    if bad_z:
        return STATUS_DIVERGED
    if not np.isfinite(cost):
        return STATUS_COST_OVERFLOW
    if t >= t_final:
        return STATUS_OK
    if steps >= max_steps:
        return STATUS_MAX_STEPS
    return -1


@jit(_nrt=False, error_model="numpy")
def stage_point(y, ks, TA, st, ys):
    """Rosenbrock stage st's point ys = y + sum_{j < st} a[st, j] k_j (all (N,))."""
    for i in range(y.shape[0]):
        acc = y[i]
        for j in range(st):
            acc += TA[st, j] * ks[j, i]
        ys[i] = acc


@jit(_nrt=False, error_model="numpy")
def stage_rhs(f, ft, ks, TC, TD, st, h, inv_h):
    """Stage st's right-hand side ks[st] = f + h d_st f_t + sum_{j < st} (C[st, j] / h) k_j
    (before the solve); f the field at the stage's point, ft its time derivative (N,), h (s)."""
    for i in range(f.shape[0]):
        acc = f[i] + h * TD[st] * ft[i]
        for j in range(st):
            acc += TC[st, j] * inv_h * ks[j, i]
        ks[st, i] = acc


@jit(_nrt=False, error_model="numpy")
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


@jit(_nrt=False, inline="always", error_model="numpy")
def accept_step(y, yn, f0, yo, fo, mode, n, low, high):
    """Keep the step's start (y, f0) in (yo, fo) for the measured cost's interpolation; y = yn,
    with an adapting trial's theta_hat put back on its box (the projection of its derivative
    keeps it there up to the local error)."""
    for i in range(y.shape[0]):
        yo[i] = y[i]
        fo[i] = f0[i]
        y[i] = yn[i]
    if mode.adaptive:
        for k in range(low.shape[0]):
            y[n + 1 + k] = min(max(y[n + 1 + k], low[k]), high[k])


@jit(_nrt=False, error_model="numpy")
def next_step(h, err, max_step):
    """The next step size (s) after a step of h with error norm err: grown at most 6x (and to at
    most max_step) if accepted (err <= 1), else shrunk to at least 0.2 h."""
    fac = 0.9 / np.sqrt(np.sqrt(max(err, 1e-10)))  # err ** (-1/4): order-3 estimate
    if err <= 1.0:
        return min(max_step, h * min(6.0, max(0.2, fac)))
    return h * max(0.2, fac)


# --- the driver -------------------------------------------------------------------------------


# The integrator allocates nothing and runs without reference counting (_nrt=False): with
# it, the atomic increments and decrements on the many small arrays cost about 40% of a trial.
@jit(_nrt=False, error_model="numpy")
def integrate(terms, y, opts, iopts, sopts, mode, model, E_hat, u_max, ident, plant, tab, rec, max_abs_z,
              w, jw, sw, hw, aw):
    """Integrate y (N,) in place from t = 0 to opts[T_FINAL] with Rodas4 and error control on every
    component; returns (status, steps, nrec, J_meas, saturated time in s).

    ``opts``/``iopts``/``sopts`` are indexed by the layout's option constants; ``mode`` a ``Mode``;
    ``tab`` a ``Tableau``, ``rec`` the ``Records`` (written when iopts[RECORD] != 0, every
    accepted step), ``max_abs_z`` (n,) updated with max_t |z_j|; w, jw, sw, hw, aw the scratch. The
    work is bounded: at most MAX_STEPS accepted steps and ATTEMPTS_PER_STEP * MAX_STEPS attempts
    (STATUS_MAX_STEPS), and opts[TIME_LIMIT] s of wall-clock time, read every TIME_CHECK_EVERY
    attempts (STATUS_TIME_LIMIT). With
    opts[NOISE_STD] > 0 the errors are sampled every opts[SAMPLE_DT] s (cubic Hermite between
    steps), each sample gets N(0, NOISE_STD^2) noise from numba's generator seeded with
    iopts[NOISE_SEED], and the trapezoid sum of the noisy samples' z^T W z is returned as the
    measured J (else 0). Sampled data (sopts[CONTROL_DT] > 0, dividing t_f): at t_k = k
    CONTROL_DT the controller measures z and its clipped input is held until t_{k+1}; each hold
    interval is integrated on its own (the integrator restarts at every sample with a fresh field
    and Jacobian: it never steps across the input's jump). ``nrec`` is the number of records.
    """
    t_final, rtol, atol = opts[T_FINAL], opts[RTOL], opts[ATOL]
    h0, max_step, z_limit = opts[FIRST_STEP], opts[MAX_STEP], opts[Z_LIMIT]
    noise_std = opts[NOISE_STD]
    max_steps, record, n_samples = iopts[MAX_STEPS], iopts[RECORD] != 0, iopts[N_SAMPLES]
    max_attempts, time_limit = ATTEMPTS_PER_STEP * max_steps, opts[TIME_LIMIT]
    t_start = monotonic()
    attempts = 0
    TA, TC, TCT, TD, gam = tab.a, tab.C, tab.c, tab.d, tab.gamma
    f0, fp, ys, yn, yo, fo, ks = sw.f0, sw.fp, sw.ys, sw.yn, sw.yo, sw.fo, sw.ks
    ft, jac = jw.ft, jw.jac
    W = model.W
    held = mode.held
    control_dt = sopts[CONTROL_DT]
    n_hold = int(round(t_final / control_dt)) if held else 1
    n = w.xi.shape[0]
    d = ident.basis.shape[0]
    N = y.shape[0]
    S = TCT.shape[0]
    t = 0.0
    h = min(h0, max_step, t_final)
    steps = 0
    status = STATUS_OK
    nrec = 0
    J_meas = 0.0
    k_sample = 0
    sat_time = 0.0
    k_hold = 0
    t_next = t_final if not held or n_hold <= 1 else control_dt  # the next breakpoint
    if noise_std > 0:
        np.random.seed(iopts[NOISE_SEED])
    sat = False
    if held:
        sat = sample_control(terms, t, y, opts, sopts, model, E_hat, u_max, w, hw)
    hit = field(terms, t, y, mode, model, E_hat, u_max, ident, plant, w, hw, aw, f0)
    if not held:
        sat = hit
    for i in range(N):
        yo[i] = y[i]
        fo[i] = f0[i]
    t_old = 0.0
    while True:
        if noise_std > 0:  # samples in (t_old, t] (and t = 0 itself), interpolated on the last step
            k_sample, J_meas = measured_cost(t_old, t, yo, fo, y, f0, opts, n_samples, k_sample, W, ys, J_meas)
        bad_z = track_z(y, n, z_limit, max_abs_z)
        if held and t >= t_next and t < t_final and not bad_z:
            # A sample: the controller measures and a new hold interval starts from here.
            k_hold += 1
            t_next = t_final if k_hold >= n_hold - 1 else (k_hold + 1) * control_dt
            sat = sample_control(terms, t, y, opts, sopts, model, E_hat, u_max, w, hw)
            field(terms, t, y, mode, model, E_hat, u_max, ident, plant, w, hw, aw, f0)
        if record:
            if not record_point(rec, nrec, t, y, f0, hw.uh if held else w.u):  # u at (t, y)
                status = STATUS_RECORD_FULL
                break
            nrec += 1
        stop = stop_status(bad_z, y[n], t, t_final, steps, max_steps)
        if stop >= 0:
            status = stop
            break
        jacobian(terms, t, y, f0, sat, mode, model, E_hat, u_max, ident, plant, w, jw, hw, aw)
        while True:
            if h < STEP_FLOOR * t_final:  # rejected down to nothing
                status = underflow_status(ks[S - 1], n)
                break
            if attempts >= max_attempts:  # the work budget, rejected attempts included
                status = STATUS_MAX_STEPS
                break
            if attempts % TIME_CHECK_EVERY == 0 and monotonic() - t_start > time_limit:
                status = STATUS_TIME_LIMIT
                break
            attempts += 1
            last = h >= t_next - t
            if last:
                h = t_next - t
            inv_h = 1.0 / h
            inv_hg = inv_h / gam
            factor(inv_hg, mode, n, d, jac, sw)
            for st in range(S):
                if st == 0:
                    stage_rhs(f0, ft, ks, TC, TD, st, h, inv_h)
                else:
                    stage_point(y, ks, TA, st, ys)
                    field(terms, t + TCT[st] * h, ys, mode, model, E_hat, u_max, ident, plant, w, hw, aw, fp)
                    stage_rhs(fp, ft, ks, TC, TD, st, h, inv_h)
                solve(inv_hg, mode, n, d, jac, sw, ks[st])
            err = step_error(y, ys, ks[S - 1], rtol, atol, yn)
            if err <= 1.0:
                t_old = t
                t = t_next if last else t + h
                if sat:
                    sat_time += t - t_old
                accept_step(y, yn, f0, yo, fo, mode, n, ident.low, ident.high)
                h = next_step(h, err, max_step)
                break
            h = next_step(h, err, max_step)
        if status != STATUS_OK:
            break
        steps += 1
        hit = field(terms, t, y, mode, model, E_hat, u_max, ident, plant, w, hw, aw, f0)
        if not held:
            sat = hit
    if status == STATUS_OK and noise_std > 0 and not np.isfinite(J_meas):
        status = STATUS_MEASUREMENT_OVERFLOW
    return status, steps, nrec, J_meas, sat_time


@jit(error_model="numpy")
def run_trial(terms, y0, opts, iopts, sopts, u_max, model, E_hat, ident, plant, tab, rec, max_abs_z):
    """Allocate the scratch and integrate one trial from y0 (N,): z(0), J(0) = 0 and an adapting
    trial's initial identifier states (see ``adaptive_layout``).

    Returns (J, status, steps, final y (N,), records written, J_meas, saturated fraction of
    [0, t_f]); see ``integrate``. An exception raised by the system's function ends the trial
    with STATUS_MODEL_ERROR.
    """
    n = model.P.shape[0]
    y = y0.copy()
    mode = mode_of(y, model, u_max, sopts, plant)
    w, jw, sw, hw, aw = work(n, model.rdeg.shape[0], model.true_E.shape[1], y.shape[0], model.dref, tab.c.shape[0],
                             ident)
    try:
        status, steps, nrec, J_meas, sat_time = integrate(terms, y, opts, iopts, sopts, mode, model, E_hat, u_max,
                                                          ident, plant, tab, rec, max_abs_z, w, jw, sw, hw, aw)
    except Exception:  # noqa: BLE001  (numba catches only Exception, and gives no details)
        status, steps, nrec, J_meas, sat_time = STATUS_MODEL_ERROR, 0, 0, np.nan, 0.0
        y[n] = np.nan
    return y[n], status, steps, y.copy(), nrec, J_meas, sat_time / opts[T_FINAL]


# --- entry points -----------------------------------------------------------------------------


@jit(error_model="numpy")
def trial(terms, y0, opts, iopts, sopts, u_max, model, E_hat, ident, plant, tab, rec, max_abs_z):
    """One trial of any kind with records (``run_trial``), called from Python."""
    return run_trial(terms, y0, opts, iopts, sopts, u_max, model, E_hat, ident, plant, tab, rec, max_abs_z)


@jit(parallel=True, error_model="numpy")
def trial_batch(terms, y0s, opts, iopts, sopts, u_max, seeds, model, E_hats, ident, plant, tab, out):
    """``trial`` for every y0s[k] (B, N) and E_hats[k] (B, m, p) with noise seed seeds[k] (B,) int,
    in parallel over k, into ``out`` (an ``Output``); no records."""
    m = model.rdeg.shape[0]
    N = y0s.shape[1]
    # Plain array names inside the parallel loop (parfors does not write through tuple fields, and
    # dropped the writes to some of the unpacked arrays: those two go through a local array).
    J, status, steps, max_abs_z, final = out.J, out.status, out.steps, out.max_abs_z, out.final
    scalars = np.empty((E_hats.shape[0], 2))
    for k in numba.prange(E_hats.shape[0]):
        io = iopts.copy()
        io[NOISE_SEED] = seeds[k]
        io[RECORD] = 0
        rec = Records(t=np.empty(0), x=np.empty((0, N)), f=np.empty((0, N)), u=np.empty((0, m)))
        Jk, sk, nk, yk, _, Jm, fraction = run_trial(terms, y0s[k], opts, io, sopts, u_max, model, E_hats[k], ident,
                                                    plant, tab, rec, max_abs_z[k])
        J[k] = Jk
        status[k] = sk
        steps[k] = nk
        final[k, :] = yk
        scalars[k, 0] = Jm
        scalars[k, 1] = fraction
    for k in range(E_hats.shape[0]):
        out.J_measured[k] = scalars[k, 0]
        out.saturated[k] = scalars[k, 1]


@jit(error_model="numpy")
def _field_at(terms, t, y, sopts, u_max, model, E_hat, ident, plant):
    """The vector field at (t, y (N,)) and the scratch it leaves: (f (N,), sat, mode, work)."""
    mode = mode_of(y, model, u_max, sopts, plant)
    w, jw, sw, hw, aw = work(model.P.shape[0], model.rdeg.shape[0], model.true_E.shape[1], y.shape[0], model.dref, 6,
                             ident)
    f = np.empty(y.shape[0])
    sat = field(terms, t, y, mode, model, E_hat, u_max, ident, plant, w, hw, aw, f)
    return f, sat, mode, w, jw, hw, aw


@jit(error_model="numpy")
def field_at(terms, t, y, sopts, u_max, model, E_hat, ident, plant):
    """The vector field at (t, y (N,)) under continuous control: returns ([z', J', ...] (N,),
    u (m,), ||Q||^2 at y's state)."""
    dx, _, _, w, _, _, _ = _field_at(terms, t, y, sopts, u_max, model, E_hat, ident, plant)
    q_sq = 0.0
    for j in range(w.Qv.shape[0]):
        q_sq += w.Qv[j] * w.Qv[j]
    return dx, w.u.copy(), q_sq


@jit(error_model="numpy")
def field_jacobian(terms, t, y, sopts, u_max, model, E_hat, ident, plant):
    """The integrator's Jacobian at (t, y (N,)): returns (d(field)/dy (N, N), d(field)/dt (N,))."""
    y = y.copy()
    f0, sat, mode, w, jw, hw, aw = _field_at(terms, t, y, sopts, u_max, model, E_hat, ident, plant)
    jacobian(terms, t, y, f0, sat, mode, model, E_hat, u_max, ident, plant, w, jw, hw, aw)
    return jw.jac.copy(), jw.ft.copy()


SYSTEM_SIGNATURE = numba.types.void(numba.float64[::1], numba.float64, numba.float64[::1], numba.float64[::1],
                                    numba.float64[:, ::1], numba.float64[::1])
"""The signature of a system's ``affine_terms(xi, t, params, b, A, Q)``."""
TERMS = numba.types.FunctionType(SYSTEM_SIGNATURE)


def _layout_key(args) -> tuple:
    """What decides the compiled signature of ``args`` at the top level, cheaply: each array's
    dtype, dimensions, contiguity and writability, each other argument's type. The record
    arguments (``Model``, ``Plant``, ...) are built by ``iac_gym.simulate`` from writable C
    float64 (int64 where marked) arrays of fixed dimensions, so their type is their class."""
    return tuple((a.dtype.num, a.ndim, a.flags.c_contiguous, a.flags.writeable) if isinstance(a, np.ndarray)
                 else type(a) for a in args)


class EntryPoint:
    """A kernel function called from Python with a system's ``affine_terms`` first.

    It is compiled for ``terms`` of type ``TERMS`` (a first-class function), not for a particular
    system's function: every system shares its machine code and its cache entry, and a new
    system compiles only its own ``affine_terms``. Compiled on the first call with each layout
    of the other arguments; later calls with that layout go straight to the compiled code's
    native entry (numba's own dispatch would type every record argument again, which costs a
    good fraction of a short trial).
    """

    def __init__(self, dispatcher):
        self.dispatcher = dispatcher
        self._native: dict = {}

    def __call__(self, terms, *args):
        native = self._native.get(_layout_key(args))
        if native is not None:
            return native(terms, *args)
        signature = (TERMS, *(numba.typeof(a) for a in args))
        if signature not in self.dispatcher.overloads:
            self._compile(signature)
        self._native[_layout_key(args)] = self.dispatcher.overloads[signature].entry_point
        return self.dispatcher(terms, *args)

    def _compile(self, signature) -> None:
        self.dispatcher.disable_compile(False)
        try:
            with numba.core.event.install_listener("numba:compile", _Announcement(self.dispatcher.__name__)):
                try:
                    self.dispatcher.compile(signature)
                except Exception as exc:  # noqa: BLE001 (a cache entry that does not load: damage)
                    if isinstance(exc, numba.core.errors.TypingError):
                        raise
                    discard_damaged(exc)
                    self.dispatcher.compile(signature)
        finally:
            self.dispatcher.disable_compile()  # never specialised on a system's own dispatcher type


COMPILE_TIME = "1 to 3 minutes on a 2-core machine"
"""What the announcement of a kernel compilation says it takes: an entry point's first compilation
(``trial`` for one trial, ``trial_batch`` for a vector env's batch) measured 1 to 2 minutes on an
idle 2-core machine, more under load; every later process loads it from the cache in about a second."""
_ANNOUNCED: set = set()


class _Announcement(numba.core.event.Listener):
    """One line on stderr when numba starts compiling an entry point (a cache miss: a load from the
    cache compiles nothing and says nothing), once per entry point and process."""

    def __init__(self, name: str):
        self.name = name

    def on_start(self, event) -> None:
        if self.name not in _ANNOUNCED:
            _ANNOUNCED.add(self.name)
            print(f"iac_gym: compiling the simulation kernel ({self.name}), once for this installation: "
                  f"{COMPILE_TIME}; it is cached in {kernel_folder()}", file=sys.stderr, flush=True)

    def on_end(self, event) -> None:
        pass


_SYSTEM_FUNCTIONS: dict = {}


def compile_failure(exc: BaseException) -> str:
    """Why numba could not compile a system's function for ``SYSTEM_SIGNATURE``: its message's first
    two lines, without numba's terminal colours."""
    lines = [line.strip() for line in re.sub(r"\x1b\[[0-9;]*m", "", str(exc)).splitlines() if line.strip()]
    return (f"numba cannot compile it for float64 arrays xi, params, b, Q (1-d, C order), A (2-d) and a float t: "
            f"{' '.join(lines[:2]) if lines else type(exc).__name__}")


def system_terms(func):
    """The function the kernel calls for a system's ``affine_terms``.

    The package's own systems' functions (made by ``iac_gym.engine.cache.jit``, cached under its
    checked rule) as they are; any other, a plain Python function or a numba dispatcher, is
    compiled here from its Python source, in memory, once per process, with numpy's error model:
    it is never read from a cache (so never stale after an edit to a helper it calls, and never
    loaded from a folder others can write), and compiling it is all a new system costs. It is
    compiled here, for ``SYSTEM_SIGNATURE``: what numba cannot compile (an undefined name, a call
    of a plain Python function, a wrong number of arguments) raises a ``ValueError`` naming
    ``affine_terms`` with numba's own reason, not a typing error from inside the kernel.
    """
    py_func = getattr(func, "py_func", func)
    if not callable(py_func):
        raise ValueError(f"affine_terms must be a function, got {func!r:.100}")
    if is_package_function(func):
        return func
    if py_func not in _SYSTEM_FUNCTIONS:
        dispatcher = numba.njit(error_model="numpy")(py_func)
        try:
            dispatcher.compile(SYSTEM_SIGNATURE)
        except (numba.core.errors.NumbaError, TypeError) as exc:  # numba's typing errors, a wrong signature
            raise ValueError(f"affine_terms ({getattr(py_func, '__qualname__', py_func)!s}): {compile_failure(exc)}; "
                             f"expected a function affine_terms(xi, t, params, b, A, Q) in the subset of Python "
                             f"numba compiles that writes b (m,), A (m, m) and Q (p,) in place and returns "
                             f"nothing") from exc
        _SYSTEM_FUNCTIONS[py_func] = dispatcher
    return _SYSTEM_FUNCTIONS[py_func]


ENTRY_POINTS = ("trial", "trial_batch", "field_at", "field_jacobian")
entry = SimpleNamespace(**{name: EntryPoint(globals()[name]) for name in ENTRY_POINTS})
"""The entry points, each called as ``entry.NAME(terms, *args)``."""
