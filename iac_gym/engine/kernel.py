"""The compiled closed-loop trial (see ``iac_gym.simulate`` for the method).

Compiled once per installation and shared by every system: the system's ``affine_terms`` is the
first argument of every function that evaluates the model (``terms``, a numba first-class
function of the signature ``SYSTEM_SIGNATURE``), never a global, so no function here depends on
a particular system. The layout of options, statuses and records is ``iac_gym.engine.layout``.

Interface. Arrays are float64 unless marked int (int64); n states, m outputs, p regressors,
N = n + 1 (the integrated vector ``[z, J]``), S = 6 stages. Everything a trial reads is passed
by name: the closed loop's constants in a ``Model``, the method in a ``Tableau``, the options in
flat arrays indexed by the layout's constants, the outputs in ``Records`` / ``BatchOutput``; the
scratch arrays are grouped by the function that uses them (``FieldWork``, ``JacobianWork``,
``StepWork``) and allocated in ``trial``.

All functions use numpy's error model: a division by zero inside the model gives inf or NaN
(and so a non-ok status) instead of raising from compiled code; an exception the system's
functions raise anyway ends that trial with STATUS_MODEL_ERROR (in a batch, the other trials
are unaffected).

Entry points (``ENTRY_POINTS``): ``trial`` (one trial, with records), ``trial_batch`` (B trials
in parallel), ``field`` and ``field_jacobian`` (the vector field and the integrator's Jacobian at
one point), their sampled-data/limited and adapting counterparts.
"""

from collections import namedtuple
from types import SimpleNamespace

import numba
import numpy as np

from iac_gym._linalg import lu_factor, lu_solve, quadratic_form
from iac_gym.control import iss_control
from iac_gym.engine.cache import discard_damaged, is_package_function, jit
from iac_gym.engine.layout import *  # noqa: F403 (the option indices, statuses and record types)
from iac_gym.engine.layout import adaptive_layout as _adaptive_layout

FieldWork = namedtuple("FieldWork", "xi yd b A Qv vs u work piv tp")
JacobianWork = namedtuple("JacobianWork", "jac ft q0 dQ dQt")
StepWork = namedtuple("StepWork", "f0 fp ys yn yo fo Wm wpiv ks")


@jit(error_model="numpy")
def field_work(n, m, p, dref):
    """Scratch of ``rhs``: xi (n,), yd (m, r_max + 1), b (m,), A (m, m), Qv (p,), vs, u (m,),
    work (m, m), piv (m,) int, tp (K,) powers of t."""
    return FieldWork(xi=np.empty(n), yd=np.empty((m, dref.shape[1])), b=np.empty(m), A=np.empty((m, m)),
                     Qv=np.empty(p), vs=np.empty(m), u=np.empty(m), work=np.empty((m, m)),
                     piv=np.empty(m, dtype=np.int64), tp=np.empty(dref.shape[2]))


@jit(error_model="numpy")
def jacobian_work(n, p):
    """Scratch of ``jacobian``: jac (N, N), ft (N,) its outputs; q0 (p,), dQ (p, n), dQt (p,)."""
    return JacobianWork(jac=np.empty((n + 1, n + 1)), ft=np.empty(n + 1), q0=np.empty(p), dQ=np.empty((p, n)),
                        dQt=np.empty(p))


@jit(error_model="numpy")
def step_work(N, n_lu, S):
    """Scratch of the integrators: f0, fp, ys, yn, yo, fo (N,); Wm (n_lu, n_lu) and wpiv (n_lu,) int
    the factored z block (n_lu = 0 where another solver is used); ks (S, N) the stages."""
    return StepWork(f0=np.empty(N), fp=np.empty(N), ys=np.empty(N), yn=np.empty(N), yo=np.empty(N), fo=np.empty(N),
                    Wm=np.empty((n_lu, n_lu)), wpiv=np.empty(n_lu, dtype=np.int64), ks=np.empty((S, N)))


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


@jit(_nrt=False, error_model="numpy")
def rhs(terms, t, x, model, E_hat, w, dx):
    """The closed loop's vector field: dx = [z', J'] at time t (s) and x = [z, J] (N,).

    The controller sees the nominal model and ``E_hat`` (m, p) only; the plant uses
    ``model.E_true``. ``w`` is a ``FieldWork``; returns ||Q||^2.
    """
    # Reference and its derivatives at t, then xi = xi_ref + z.
    rdeg, offs, K = model.rdeg, model.offs, model.K
    xi, yd, b, A, Qv, vs, u = w.xi, w.yd, w.b, w.A, w.Qv, w.vs, w.u
    E_true = model.E_true
    n = xi.shape[0]
    m = b.shape[0]
    p = Qv.shape[0]
    reference(t, model.dref, rdeg, w.tp, yd)
    for i in range(m):
        r = rdeg[i]
        off = offs[i]
        v = yd[i, r]
        for d in range(r):
            xi[off + d] = yd[i, d] + x[off + d]
            v -= K[off + d] * x[off + d]
        vs[i] = v
    terms(xi, t, model.params, b, A, Qv)
    # Controller: sees the nominal model and E_hat only.
    q_sq = iss_control(x, vs, b, A, Qv, E_hat, model.P, offs, rdeg, u, w.work, w.piv)
    # Plant: the same model with the true E; z' = xi' - xi_ref'.
    for i in range(m):
        r = rdeg[i]
        off = offs[i]
        for d in range(r - 1):
            dx[off + d] = x[off + d + 1]
        acc = b[i] - yd[i, r]
        if p == m:  # the square case keeps the summation order (and so J, bitwise) of the m x m form
            for j in range(m):
                acc += A[i, j] * u[j] + E_true[i, j] * Qv[j]
        else:
            for j in range(m):
                acc += A[i, j] * u[j]
            for j in range(p):
                acc += E_true[i, j] * Qv[j]
        dx[off + r - 1] = acc
    dx[n] = quadratic_form(model.W, x)
    return q_sq


@jit(_nrt=False, error_model="numpy")
def jacobian(terms, t, y, model, E_hat, w, jw):
    """Jacobian d[z', J']/d[z, J] (N, N) and d[z', J']/dt (N,) at (t, y), into jw.jac and jw.ft.

    In exact arithmetic the controller turns the plant into the error dynamics of eq. (dyn_z),
    z_acc,i = -sum_d K z_d - (Bt^T P z)_i ||Q||^2 + ((E - E_hat) Q(xi, t))_i, so only dQ/dxi
    and dQ/dt are needed: forward differences of the system's Q, no controller evaluation.
    (E is the plant's: the integrator simulates the plant, and the controller never sees it.)
    ``w`` is a ``FieldWork`` (its xi, yd, b, A, Qv, tp are overwritten), ``jw`` a ``JacobianWork``.
    """
    rdeg, offs, K, P, W, E_true = model.rdeg, model.offs, model.K, model.P, model.W, model.E_true
    xi, yd, b, A, Qv, tp = w.xi, w.yd, w.b, w.A, w.Qv, w.tp
    jac, ft, q0, dQ, dQt = jw.jac, jw.ft, jw.q0, jw.dQ, jw.dQt
    params = model.params
    n = xi.shape[0]
    m = b.shape[0]
    p = Qv.shape[0]
    eps = 1.4901161193847656e-08  # sqrt(machine epsilon)
    reference(t, model.dref, rdeg, tp, yd)
    for i in range(m):
        for d in range(rdeg[i]):
            xi[offs[i] + d] = yd[i, d] + y[offs[i] + d]
    terms(xi, t, params, b, A, Qv)
    s = 0.0
    for j in range(p):
        q0[j] = Qv[j]
        s += Qv[j] * Qv[j]
    for k in range(n):
        dk = eps * max(1.0, abs(xi[k]))
        keep = xi[k]
        xi[k] = keep + dk
        terms(xi, t, params, b, A, Qv)
        xi[k] = keep
        for j in range(p):
            dQ[j, k] = (Qv[j] - q0[j]) / dk
    # Along t at fixed z, xi moves with the reference: xi' = xi_ref'.
    dt = eps * max(1.0, t)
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
    for k in range(n):
        acc = 0.0
        for j in range(n):
            acc += (W[k, j] + W[j, k]) * y[j]
        jac[n, k] = acc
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
                de += (E_true[i, j] - E_hat[i, j]) * dQ[j, k]
            jac[row, k] = -s * P[row, k] - acc_w * ds + de
        for d in range(r):
            jac[row, off + d] -= K[off + d]
        ds = 0.0
        de = 0.0
        for j in range(p):
            ds += 2.0 * q0[j] * dQt[j]
            de += (E_true[i, j] - E_hat[i, j]) * dQt[j]
        ft[row] = -acc_w * ds + de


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
    """Update max_abs_z (n,) with |z_j| = |y[j]|; returns whether some |z_j| exceeds z_limit or is NaN."""
    bad_z = False
    for j in range(n):
        a = abs(y[j])
        if not a <= z_limit:  # also catches NaN
            bad_z = True
        if a > max_abs_z[j]:
            max_abs_z[j] = a
    return bad_z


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
    """Solve (I/(h gamma) - jac) x = k (N,) in place with the factors of ``factor_z_block``: k_z by
    the LU, then k_J from the last row."""
    n = Wm.shape[0]
    lu_solve(Wm, wpiv, k[:n])
    acc = k[n]
    for j in range(n):
        acc += jac[n, j] * k[j]
    k[n] = acc / inv_hg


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


@jit(_nrt=False, error_model="numpy")
def accept_step(y, yn, f0, yo, fo):
    """Keep the step's start (y, f0) in (yo, fo) for the measured cost's interpolation; y = yn."""
    for i in range(y.shape[0]):
        yo[i] = y[i]
        fo[i] = f0[i]
        y[i] = yn[i]


@jit(_nrt=False, error_model="numpy")
def next_step(h, err, max_step):
    """The next step size (s) after a step of h with error norm err: grown at most 6x (and to at
    most max_step) if accepted (err <= 1), else shrunk to at least 0.2 h."""
    fac = 0.9 / np.sqrt(np.sqrt(max(err, 1e-10)))  # err ** (-1/4): order-3 estimate
    if err <= 1.0:
        return min(max_step, h * min(6.0, max(0.2, fac)))
    return h * max(0.2, fac)


# The integrator allocates nothing and runs without reference counting (_nrt=False): with
# it, the atomic increments and decrements on the many small arrays cost about 40% of a trial.
@jit(_nrt=False, error_model="numpy")
def integrate(terms, y, opts, iopts, model, E_hat, tab, rec, max_abs_z, w, jw, sw):
    """Integrate [z, J] (N,) in place from t = 0 to opts[T_FINAL]; returns (status, steps, nrec, J_meas).

    ``opts``/``iopts`` are indexed by the option constants above; ``model`` a ``Model``,
    ``E_hat`` (m, p) the controller's estimate, ``tab`` a ``Tableau``, ``rec`` the ``Records``
    (used when iopts[RECORD] != 0), ``max_abs_z`` (n,) updated with max_t |z_j|; ``w``, ``jw``,
    ``sw`` the scratch. With opts[NOISE_STD] > 0 the errors are sampled every opts[SAMPLE_DT]
    s (cubic Hermite between steps), each sample gets N(0, NOISE_STD^2) noise from numba's
    generator seeded with iopts[NOISE_SEED], and the trapezoid sum of the noisy samples'
    z^T W z is returned as the measured J (else 0). ``nrec`` is the number of records written.
    """
    t_final, rtol, atol = opts[T_FINAL], opts[RTOL], opts[ATOL]
    h0, max_step, z_limit = opts[FIRST_STEP], opts[MAX_STEP], opts[Z_LIMIT]
    noise_std = opts[NOISE_STD]
    max_steps, record, n_samples = iopts[MAX_STEPS], iopts[RECORD] != 0, iopts[N_SAMPLES]
    TA, TC, TCT, TD, gam = tab.a, tab.C, tab.c, tab.d, tab.gamma
    f0, fp, ys, yn, yo, fo, Wm, wpiv, ks = sw.f0, sw.fp, sw.ys, sw.yn, sw.yo, sw.fo, sw.Wm, sw.wpiv, sw.ks
    jac, ft = jw.jac, jw.ft
    u = w.u
    W = model.W
    n = w.xi.shape[0]
    N = n + 1
    S = TCT.shape[0]
    t = 0.0
    h = min(h0, max_step, t_final)
    steps = 0
    status = STATUS_OK
    nrec = 0
    J_meas = 0.0
    k_sample = 0
    if noise_std > 0:
        np.random.seed(iopts[NOISE_SEED])
    rhs(terms, t, y, model, E_hat, w, f0)
    for i in range(N):
        yo[i] = y[i]
        fo[i] = f0[i]
    t_old = 0.0
    while True:
        if noise_std > 0:  # samples in (t_old, t] (and t = 0 itself), interpolated on the last step
            k_sample, J_meas = measured_cost(t_old, t, yo, fo, y, f0, opts, n_samples, k_sample, W, ys, J_meas)
        bad_z = track_z(y, n, z_limit, max_abs_z)
        if record:
            if not record_point(rec, nrec, t, y, f0, u):  # u of the last rhs call, which was at (t, y)
                status = STATUS_RECORD_FULL
                break
            nrec += 1
        stop = stop_status(bad_z, y[n], t, t_final, steps, max_steps)
        if stop >= 0:
            status = stop
            break
        jacobian(terms, t, y, model, E_hat, w, jw)
        while True:
            if h < STEP_FLOOR * t_final:  # rejected down to nothing
                status = underflow_status(ks[S - 1], n)
                break
            last = h >= t_final - t
            if last:
                h = t_final - t
            inv_h = 1.0 / h
            inv_hg = inv_h / gam
            factor_z_block(jac, inv_hg, Wm, wpiv)
            for st in range(S):
                if st == 0:
                    stage_rhs(f0, ft, ks, TC, TD, st, h, inv_h)
                else:
                    stage_point(y, ks, TA, st, ys)
                    rhs(terms, t + TCT[st] * h, ys, model, E_hat, w, fp)
                    stage_rhs(fp, ft, ks, TC, TD, st, h, inv_h)
                solve_z_block(Wm, wpiv, jac, inv_hg, ks[st])
            err = step_error(y, ys, ks[S - 1], rtol, atol, yn)
            if err <= 1.0:
                t_old = t
                t = t_final if last else t + h
                accept_step(y, yn, f0, yo, fo)
                h = next_step(h, err, max_step)
                break
            h = next_step(h, err, max_step)
        if status != STATUS_OK:
            break
        steps += 1
        rhs(terms, t, y, model, E_hat, w, f0)
    if status == STATUS_OK and noise_std > 0 and not np.isfinite(J_meas):
        status = STATUS_MEASUREMENT_OVERFLOW
    return status, steps, nrec, J_meas


@jit(error_model="numpy")
def run_trial(terms, x0, opts, iopts, model, E_hat, tab, rec, max_abs_z):
    """Allocate the scratch and integrate one trial from z(0) = x0 (n,), J(0) = 0.

    Returns (J, status, steps, final z (n,), records written, J_meas); see ``integrate``. An
    exception raised by the system's compiled functions ends the trial with STATUS_MODEL_ERROR.
    """
    n = x0.shape[0]
    m = model.rdeg.shape[0]
    p = model.E_true.shape[1]  # length of Q(xi, t): E is m x p
    N = n + 1
    S = tab.c.shape[0]
    y = np.zeros(N)
    y[:n] = x0
    sw = step_work(N, n, S)
    try:
        status, steps, nrec, J_meas = integrate(terms, y, opts, iopts, model, E_hat, tab, rec, max_abs_z,
                                                field_work(n, m, p, model.dref), jacobian_work(n, p), sw)
    except Exception:  # noqa: BLE001  (numba catches only Exception, and gives no details)
        status, steps, nrec, J_meas = STATUS_MODEL_ERROR, 0, 0, np.nan
        y[n] = np.nan
    return y[n], status, steps, y[:n].copy(), nrec, J_meas


@jit(parallel=True, error_model="numpy")
def trial_batch(terms, x0, opts, iopts, seeds, model, E_hats, tab, out):
    """``trial`` for every E_hats[k] (B, m, p) with noise seed seeds[k] (B,) int, in parallel
    over k, into ``out`` (a ``BatchOutput``); no records."""
    n = x0.shape[0]
    m = model.rdeg.shape[0]
    # Plain array names inside the parallel loop (parfors does not write through tuple fields).
    J, J_measured, status, steps, max_abs_z, final_z = (out.J, out.J_measured, out.status, out.steps,
                                                        out.max_abs_z, out.final_z)
    for k in numba.prange(E_hats.shape[0]):
        io = iopts.copy()
        io[NOISE_SEED] = seeds[k]
        rec = Records(t=np.empty(0), x=np.empty((0, n + 1)), f=np.empty((0, n + 1)), u=np.empty((0, m)))
        Jk, sk, nk, zk, _, Jm = run_trial(terms, x0, opts, io, model, E_hats[k], tab, rec, max_abs_z[k])
        J[k] = Jk
        J_measured[k] = Jm
        status[k] = sk
        steps[k] = nk
        final_z[k, :] = zk


@jit(error_model="numpy")
def field(terms, t, x, model, E_hat):
    """The vector field at (t, x = [z, J]): returns ([z', J'] (N,), u (m,), ||Q||^2)."""
    n = x.shape[0] - 1
    m = model.rdeg.shape[0]
    w = field_work(n, m, model.E_true.shape[1], model.dref)
    dx = np.empty(n + 1)
    q_sq = rhs(terms, t, x, model, E_hat, w, dx)
    return dx, w.u.copy(), q_sq


@jit(error_model="numpy")
def field_jacobian(terms, t, x, model, E_hat):
    """The integrator's Jacobian at (t, x = [z, J]): returns (d[z', J']/d[z, J] (N, N), d/dt (N,))."""
    n = x.shape[0] - 1
    m = model.rdeg.shape[0]
    p = model.E_true.shape[1]
    jw = jacobian_work(n, p)
    jacobian(terms, t, x, model, E_hat, field_work(n, m, p, model.dref), jw)
    return jw.jac.copy(), jw.ft.copy()


# ---------------------------------------------------------------------------------------------
# Closer to a real robot: sampled-data control (zero-order hold), measurement noise in the loop

HeldWork = namedtuple("HeldWork", "uh zm fq")
HeldWork.__doc__ = """Scratch of the sampled-data trial: uh (m,) the held input, zm (N,) the
controller's measured [z, J], fq (N,) a perturbed field for the finite-difference Jacobian."""


@jit(_nrt=False, error_model="numpy")
def control_at(terms, t, zm, model, E_hat, w):
    """The controller's input at time t for measured errors zm (n,) or longer, into w.u; also
    leaves the reference (w.yd) and the system's terms at the measured state in w. Returns ||Q||^2."""
    rdeg, offs, K = model.rdeg, model.offs, model.K
    xi, yd, vs = w.xi, w.yd, w.vs
    reference(t, model.dref, rdeg, w.tp, yd)
    for i in range(rdeg.shape[0]):
        v = yd[i, rdeg[i]]
        for d in range(rdeg[i]):
            xi[offs[i] + d] = yd[i, d] + zm[offs[i] + d]
            v -= K[offs[i] + d] * zm[offs[i] + d]
        vs[i] = v
    terms(xi, t, model.params, w.b, w.A, w.Qv)
    return iss_control(zm, vs, w.b, w.A, w.Qv, E_hat, model.P, offs, rdeg, w.u, w.work, w.piv)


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


@jit(_nrt=False, error_model="numpy")
def plant_field(x, u, model, w, dx):
    """[z', J'] of the plant under input u (m,), from the reference and system terms already in w
    (w.yd, w.b, w.A, w.Qv at the true state): the summation order of ``rhs``."""
    rdeg, offs, E_true, b, A, Qv, yd = model.rdeg, model.offs, model.E_true, w.b, w.A, w.Qv, w.yd
    n = w.xi.shape[0]
    m = b.shape[0]
    p = Qv.shape[0]
    for i in range(m):
        r = rdeg[i]
        off = offs[i]
        for d in range(r - 1):
            dx[off + d] = x[off + d + 1]
        acc = b[i] - yd[i, r]
        if p == m:
            for j in range(m):
                acc += A[i, j] * u[j] + E_true[i, j] * Qv[j]
        else:
            for j in range(m):
                acc += A[i, j] * u[j]
            for j in range(p):
                acc += E_true[i, j] * Qv[j]
        dx[off + r - 1] = acc
    dx[n] = quadratic_form(model.W, x)


@jit(_nrt=False, error_model="numpy")
def limited_rhs(terms, t, x, model, E_hat, u_max, w, dx):
    """``rhs`` with the input clipped to u_max (bitwise ``rhs`` while no limit is reached); the
    applied input is left in w.u. Returns whether some input is at its limit."""
    control_at(terms, t, x, model, E_hat, w)
    hit = saturate(w.u, u_max)
    plant_field(x, w.u, model, w, dx)
    return hit


@jit(_nrt=False, error_model="numpy")
def held_rhs(terms, t, x, model, uh, w, dx):
    """[z', J'] of the plant with the input held at uh (m,)."""
    rdeg, offs = model.rdeg, model.offs
    xi, yd = w.xi, w.yd
    reference(t, model.dref, rdeg, w.tp, yd)
    for i in range(rdeg.shape[0]):
        for d in range(rdeg[i]):
            xi[offs[i] + d] = yd[i, d] + x[offs[i] + d]
    terms(xi, t, model.params, w.b, w.A, w.Qv)
    plant_field(x, uh, model, w, dx)


@jit(_nrt=False, error_model="numpy")
def limited_field(terms, t, y, model, E_hat, u_max, held, hw, w, dx):
    """The field the limited trial integrates: held input (sampled data) or clipped continuous
    control. Returns whether some input is at its limit (always False for the held input: its
    limit is applied at the sample)."""
    if held:
        held_rhs(terms, t, y, model, hw.uh, w, dx)
        return False
    return limited_rhs(terms, t, y, model, E_hat, u_max, w, dx)


@jit(_nrt=False, error_model="numpy")
def fd_jacobian(terms, t, y, f, model, E_hat, u_max, held, hw, w, jw):
    """Forward-difference Jacobian of ``limited_field`` at (t, y) with field f (N,), into jw.jac,
    jw.ft: for a held input, or a clipped one (where ``jacobian``'s ISS structure does not hold).
    J's row is exact. Overwrites w (and, for continuous control, w.u)."""
    jac, ft, fq = jw.jac, jw.ft, hw.fq
    n = y.shape[0] - 1
    eps = 1.4901161193847656e-08
    for k in range(n):
        dk = eps * max(1.0, abs(y[k]))
        keep = y[k]
        y[k] = keep + dk
        limited_field(terms, t, y, model, E_hat, u_max, held, hw, w, fq)
        y[k] = keep
        for i in range(n):
            jac[i, k] = (fq[i] - f[i]) / dk
        jac[n, k] = 0.0
        for j in range(n):
            jac[n, k] += (model.W[k, j] + model.W[j, k]) * y[j]
    for i in range(n):
        jac[i, n] = 0.0
    jac[n, n] = 0.0
    dt = eps * max(1.0, t)
    limited_field(terms, t + dt, y, model, E_hat, u_max, held, hw, w, fq)
    for i in range(n):
        ft[i] = (fq[i] - f[i]) / dt
    ft[n] = 0.0


@jit(_nrt=False, error_model="numpy")
def sample_control(terms, t, y, opts, sopts, model, E_hat, u_max, hw, w):
    """The sampled controller at t: measures z (with noise if NOISE_IN_LOOP), computes and clips
    the input into hw.uh. Returns whether some input is at its limit."""
    n = w.xi.shape[0]
    noisy = sopts[NOISE_IN_LOOP] != 0.0 and opts[NOISE_STD] > 0
    hw.zm[n] = y[n]
    for i in range(n):
        hw.zm[i] = y[i]
        if noisy:
            hw.zm[i] += opts[NOISE_STD] * np.random.standard_normal()
    control_at(terms, t, hw.zm, model, E_hat, w)
    hit = saturate(w.u, u_max)
    for i in range(hw.uh.shape[0]):
        hw.uh[i] = w.u[i]
    return hit


@jit(_nrt=False, error_model="numpy")
def integrate_limited(terms, y, opts, iopts, sopts, u_max, model, E_hat, tab, rec, max_abs_z, w, jw, sw, hw):
    """``integrate`` with input limits and, with sopts[CONTROL_DT] > 0, sampled-data control.

    Sampled data: at t_k = k CONTROL_DT (CONTROL_DT divides t_f) the controller measures z
    (plus noise with NOISE_IN_LOOP), its clipped input is held until t_{k+1}, and the plant is
    integrated over each hold interval separately (the integrator restarts at every sample with
    a fresh field and Jacobian: it never steps across the input's jump). Continuous control:
    the field of ``rhs`` with the input clipped; its Jacobian is ``jacobian``'s while no limit is
    active at the step's start (so without active limits every step is ``integrate``'s, bitwise),
    else ``fd_jacobian``'s. The measured cost is sampled as in
    ``integrate``. Returns (status, steps, nrec, J_meas, saturated time in s).
    """
    t_final, rtol, atol = opts[T_FINAL], opts[RTOL], opts[ATOL]
    h0, max_step, z_limit = opts[FIRST_STEP], opts[MAX_STEP], opts[Z_LIMIT]
    noise_std = opts[NOISE_STD]
    max_steps, record, n_samples = iopts[MAX_STEPS], iopts[RECORD] != 0, iopts[N_SAMPLES]
    control_dt = sopts[CONTROL_DT]
    held = control_dt > 0
    n_hold = int(round(t_final / control_dt)) if held else 1
    TA, TC, TCT, TD, gam = tab.a, tab.C, tab.c, tab.d, tab.gamma
    f0, fp, ys, yn, yo, fo, Wm, wpiv, ks = sw.f0, sw.fp, sw.ys, sw.yn, sw.yo, sw.fo, sw.Wm, sw.wpiv, sw.ks
    jac, ft = jw.jac, jw.ft
    W = model.W
    n = w.xi.shape[0]
    N = n + 1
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
    t_next = t_final if not held or n_hold <= 1 else control_dt
    if noise_std > 0:
        np.random.seed(iopts[NOISE_SEED])
    sat = False
    if held:
        sat = sample_control(terms, t, y, opts, sopts, model, E_hat, u_max, hw, w)
    hit = limited_field(terms, t, y, model, E_hat, u_max, held, hw, w, f0)
    if not held:
        sat = hit
    for i in range(N):
        yo[i] = y[i]
        fo[i] = f0[i]
    t_old = 0.0
    while True:
        if noise_std > 0:
            k_sample, J_meas = measured_cost(t_old, t, yo, fo, y, f0, opts, n_samples, k_sample, W, ys, J_meas)
        bad_z = track_z(y, n, z_limit, max_abs_z)
        if held and t >= t_next and t < t_final and not bad_z:
            # A sample: the controller measures and a new hold interval starts from here.
            k_hold += 1
            t_next = t_final if k_hold >= n_hold - 1 else (k_hold + 1) * control_dt
            sat = sample_control(terms, t, y, opts, sopts, model, E_hat, u_max, hw, w)
            limited_field(terms, t, y, model, E_hat, u_max, held, hw, w, f0)
        if record:
            if not record_point(rec, nrec, t, y, f0, hw.uh if held else w.u):
                status = STATUS_RECORD_FULL
                break
            nrec += 1
        stop = stop_status(bad_z, y[n], t, t_final, steps, max_steps)
        if stop >= 0:
            status = stop
            break
        if held or sat:
            fd_jacobian(terms, t, y, f0, model, E_hat, u_max, held, hw, w, jw)
        else:
            jacobian(terms, t, y, model, E_hat, w, jw)
        while True:
            if h < STEP_FLOOR * t_final:
                status = underflow_status(ks[S - 1], n)
                break
            last = h >= t_next - t
            if last:
                h = t_next - t
            inv_h = 1.0 / h
            inv_hg = inv_h / gam
            factor_z_block(jac, inv_hg, Wm, wpiv)
            for st in range(S):
                if st == 0:
                    stage_rhs(f0, ft, ks, TC, TD, st, h, inv_h)
                else:
                    stage_point(y, ks, TA, st, ys)
                    limited_field(terms, t + TCT[st] * h, ys, model, E_hat, u_max, held, hw, w, fp)
                    stage_rhs(fp, ft, ks, TC, TD, st, h, inv_h)
                solve_z_block(Wm, wpiv, jac, inv_hg, ks[st])
            err = step_error(y, ys, ks[S - 1], rtol, atol, yn)
            if err <= 1.0:
                t_old = t
                t = t_next if last else t + h
                if sat:
                    sat_time += t - t_old
                accept_step(y, yn, f0, yo, fo)
                h = next_step(h, err, max_step)
                break
            h = next_step(h, err, max_step)
        if status != STATUS_OK:
            break
        steps += 1
        hit = limited_field(terms, t, y, model, E_hat, u_max, held, hw, w, f0)
        if not held:
            sat = hit
    if status == STATUS_OK and noise_std > 0 and not np.isfinite(J_meas):
        status = STATUS_MEASUREMENT_OVERFLOW
    return status, steps, nrec, J_meas, sat_time


@jit(error_model="numpy")
def run_limited_trial(terms, x0, opts, iopts, sopts, u_max, model, E_hat, tab, rec, max_abs_z):
    """``trial`` through ``integrate_limited``; returns (J, status, steps, final z (n,), records
    written, J_meas, saturated fraction of [0, t_f])."""
    n = x0.shape[0]
    m = model.rdeg.shape[0]
    p = model.E_true.shape[1]
    N = n + 1
    S = tab.c.shape[0]
    y = np.zeros(N)
    y[:n] = x0
    sw = step_work(N, n, S)
    hw = HeldWork(uh=np.zeros(m), zm=np.zeros(N), fq=np.empty(N))
    try:
        status, steps, nrec, J_meas, sat_time = integrate_limited(terms, 
            y, opts, iopts, sopts, u_max, model, E_hat, tab, rec, max_abs_z, field_work(n, m, p, model.dref),
            jacobian_work(n, p), sw, hw)
    except Exception:  # noqa: BLE001
        status, steps, nrec, J_meas, sat_time = STATUS_MODEL_ERROR, 0, 0, np.nan, 0.0
        y[n] = np.nan
    return y[n], status, steps, y[:n].copy(), nrec, J_meas, sat_time / opts[T_FINAL]


@jit(parallel=True, error_model="numpy")
def limited_trial_batch(terms, x0, opts, iopts, sopts, u_max, seeds, model, E_hats, tab, out):
    """``trial_batch`` through ``limited_trial``, into ``out`` (a ``LimitedOutput``)."""
    n = x0.shape[0]
    m = model.rdeg.shape[0]
    J, J_measured, status, steps, max_abs_z, final_z, saturated = (out.J, out.J_measured, out.status, out.steps,
                                                                   out.max_abs_z, out.final_z, out.saturated)
    for k in numba.prange(E_hats.shape[0]):
        io = iopts.copy()
        io[NOISE_SEED] = seeds[k]
        rec = Records(t=np.empty(0), x=np.empty((0, n + 1)), f=np.empty((0, n + 1)), u=np.empty((0, m)))
        res = run_limited_trial(terms, x0, opts, io, sopts, u_max, model, E_hats[k], tab, rec, max_abs_z[k])
        saturated[k] = res[6]
        Jk, sk, nk, zk, Jm = res[0], res[1], res[2], res[3], res[5]
        J[k] = Jk
        J_measured[k] = Jm
        status[k] = sk
        steps[k] = nk
        final_z[k, :] = zk

# ---------------------------------------------------------------------------------------------
# The adapting trial (issue 10): the same closed loop with extra states, appended; nothing above
# changes. The integrated vector is [z (n), J, theta_hat (d), Omega_0 (m), Omega (m d), Gamma (d d)]
# (the last three blocks present by law, see ``adaptive_layout``): the X-swapping identifier of
# Krstic, Kanellakopoulos and Kokotovic (1995), Sec. 6.3 (see ``iac_gym.adaptation`` for the
# equations), on the rows y_i^(r_i) = b_i + (A u)_i + sum_k theta_k (B_k Q)_i where theta enters,
# and a plant that may differ from the controller's model (``Plant``: other physical constants,
# joint friction). The Jacobian is by forward differences of the whole field (the ISS structure
# that ``jacobian`` exploits no longer holds with model error), over the full augmented system.


AdaptiveWork = namedtuple("AdaptiveWork", "E_hat bp Ap Qp fk phi xv th tf g gw")


adaptive_layout = jit(inline="always", error_model="numpy")(_adaptive_layout)


@jit(error_model="numpy")
def adaptive_work(m, p, d):
    """Scratch of ``rhs_adaptive``: E_hat (m, p); the plant's bp (m,), Ap (m, m), Qp (p,); the
    identifier's signals fk (m,) = b + A u, phi (m, d) = [(B_k Q)_i], xv (m,) = y^(r - 1); th (d,)
    the clipped estimate; tf (m,) friction; g, gw (d,) the update's scratch."""
    return AdaptiveWork(E_hat=np.empty((m, p)), bp=np.empty(m), Ap=np.empty((m, m)), Qp=np.empty(p),
                        fk=np.empty(m), phi=np.empty((m, d)), xv=np.empty(m), th=np.empty(d), tf=np.empty(m),
                        g=np.empty(d), gw=np.empty(d))


@jit(_nrt=False, inline="always", error_model="numpy")
def identifier_field(y, n, ident, aw, dx):
    """The identifier's part of dx: theta_hat', Omega_0', Omega', Gamma' from the state y and the
    signals aw.fk, aw.phi, aw.xv, aw.th of ``rhs_adaptive`` (equations: ``iac_gym.adaptation``)."""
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
def rhs_adaptive(terms, t, y, model, ident, plant, w, aw, dx):
    """The augmented closed loop's vector field dx (N,) at t (s) and y (N,); returns ||Q||^2.

    The controller and the identifier see the nominal model, the measured state and the applied u
    only; the plant uses ``model.E_true`` and ``plant`` (its constants and friction).
    """
    rdeg, offs, K = model.rdeg, model.offs, model.K
    xi, yd, b, A, Qv, vs, u = w.xi, w.yd, w.b, w.A, w.Qv, w.vs, w.u
    E_true, basis = model.E_true, ident.basis
    E_hat, bp, Ap, Qp, tf, th = aw.E_hat, aw.bp, aw.Ap, aw.Qp, aw.tf, aw.th
    n = xi.shape[0]
    m = b.shape[0]
    p = Qv.shape[0]
    d = basis.shape[0]
    reference(t, model.dref, rdeg, w.tp, yd)
    for i in range(m):
        r = rdeg[i]
        off = offs[i]
        v = yd[i, r]
        for j in range(r):
            xi[off + j] = yd[i, j] + y[off + j]
            v -= K[off + j] * y[off + j]
        vs[i] = v
    for k in range(d):  # the estimate in use: theta_hat, on the box (between steps it may overshoot)
        th[k] = min(max(y[n + 1 + k], ident.low[k]), ident.high[k])
    for i in range(m):
        for j in range(p):
            acc = 0.0
            for k in range(d):
                acc += th[k] * basis[k, i, j]
            E_hat[i, j] = acc
    terms(xi, t, model.params, b, A, Qv)
    q_sq = iss_control(y, vs, b, A, Qv, E_hat, model.P, offs, rdeg, u, w.work, w.piv)
    if plant.distinct:
        terms(xi, t, plant.params, bp, Ap, Qp)
    else:
        for i in range(m):
            bp[i] = b[i]
            for j in range(m):
                Ap[i, j] = A[i, j]
        for j in range(p):
            Qp[j] = Qv[j]
    for i in range(m):
        vel = xi[offs[i] + rdeg[i] - 1]
        tf[i] = plant.viscous[i] * vel
        if plant.coulomb[i] != 0.0:
            tf[i] += plant.coulomb[i] * np.tanh(vel / plant.coulomb_speed)
    for i in range(m):
        r = rdeg[i]
        off = offs[i]
        for j in range(r - 1):
            dx[off + j] = y[off + j + 1]
        acc = bp[i] - yd[i, r]
        fk = b[i]
        for j in range(m):
            acc += Ap[i, j] * (u[j] - tf[j])
            fk += A[i, j] * u[j]
        for j in range(p):
            acc += E_true[i, j] * Qp[j]
        dx[off + r - 1] = acc
        aw.fk[i] = fk  # the identifier's known part, from the model, the measured state and u
        aw.xv[i] = xi[off + r - 1]
        for k in range(d):
            acc = 0.0
            for j in range(p):
                acc += basis[k, i, j] * Qv[j]
            aw.phi[i, k] = acc
    dx[n] = quadratic_form(model.W, y)
    identifier_field(y, n, ident, aw, dx)
    return q_sq


@jit(_nrt=False, error_model="numpy")
def jacobian_adaptive(terms, t, y, f0, model, ident, plant, w, aw, jac, ft, y1, f1):
    """d(dx)/dy (N, N) and d(dx)/dt (N,) at (t, y) by forward differences, into jac and ft.

    ``f0`` is the field at (t, y), and ``aw`` must hold that call's signals. The columns of the
    filters and of Gamma change only the identifier's part (they do not reach the plant or the
    controller), so they need ``identifier_field`` alone; z, theta_hat and t need the whole field.
    The running cost J feeds nothing back: its column is zero.
    """
    N = y.shape[0]
    n = w.xi.shape[0]
    d = ident.basis.shape[0]
    eps = 1.4901161193847656e-08  # sqrt(machine epsilon)
    for i in range(N):
        jac[i, n] = 0.0
    identifier_columns(y, f0, n, ident, aw, jac, y1, f1)
    for k in range(n + 1 + d):
        if k == n:
            continue
        dk = eps * max(1.0, abs(y[k]))
        y1[k] = y[k] + dk
        rhs_adaptive(terms, t, y1, model, ident, plant, w, aw, f1)
        y1[k] = y[k]
        for i in range(N):
            jac[i, k] = (f1[i] - f0[i]) / dk
    dt = eps * max(1.0, t)
    rhs_adaptive(terms, t + dt, y, model, ident, plant, w, aw, f1)
    for i in range(N):
        ft[i] = (f1[i] - f0[i]) / dt


@jit(_nrt=False, error_model="numpy")
def identifier_columns(y, f0, n, ident, aw, jac, y1, f1):
    """jac's columns of the filters and Gamma (rows of the identifier only; the plant and the
    controller do not read these states), by forward differences of ``identifier_field``."""
    N = y.shape[0]
    d = ident.basis.shape[0]
    eps = 1.4901161193847656e-08
    for i in range(N):
        y1[i] = y[i]
    for k in range(n + 1 + d, N):
        for i in range(n + 1):
            jac[i, k] = 0.0
        dk = eps * max(1.0, abs(y[k]))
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
def jacobian_nominal(terms, t, y, f0, model, ident, w, jw, aw, jac, ft, y1, f1, dz):
    """``jacobian_adaptive`` for a plant without model error, from the ISS structure: the z block
    is ``jacobian``'s (with E_hat = E(theta_hat)); z_acc depends on theta_hat through -E_hat Q, so
    d z_acc,i / d theta_k = -(B_k Q)_i; the identifier depends on z and theta_hat only through its
    signals fk = b + A u = z_acc + y_d^(r) - E Q, x = y_d^(r-1) + z and phi = B_k Q, whose
    derivatives follow from jacobian's dQ/dxi and dQ/dt (chain rule; the identifier's own
    derivatives by forward differences of ``identifier_field``, which costs no model evaluation).
    ``aw`` must hold the signals of the field call at (t, y) that gave f0."""
    rdeg, offs, dref, E_true, basis = model.rdeg, model.offs, model.dref, model.E_true, ident.basis
    N = y.shape[0]
    n = w.xi.shape[0]
    m = rdeg.shape[0]
    p = E_true.shape[1]
    d = basis.shape[0]
    eps = 1.4901161193847656e-08
    jacobian(terms, t, y, model, aw.E_hat, w, jw)  # z and J rows and columns; leaves w.yd at t
    jz, fz, dQ, dQt, yd = jw.jac, jw.ft, jw.dQ, jw.dQt, w.yd
    for i in range(N):
        ft[i] = 0.0
        for k in range(N):
            jac[i, k] = 0.0
    for i in range(n + 1):
        ft[i] = fz[i]
        for k in range(n + 1):
            jac[i, k] = jz[i, k]
    identifier_columns(y, f0, n, ident, aw, jac, y1, f1)
    for i in range(m):
        row = offs[i] + rdeg[i] - 1
        for k in range(d):
            v = y[n + 1 + k]
            if ident.low[k] <= v <= ident.high[k]:  # the controller uses the estimate on the box
                jac[row, n + 1 + k] = -aw.phi[i, k]
    # theta_hat columns of the identifier rows: th_k and, through u, fk_i = ... - (E_hat Q)_i.
    for k in range(d):
        dk = eps * max(1.0, abs(aw.th[k]))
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
            acc = jz[row, j]
            for l in range(p):
                acc -= E_true[i, l] * dQ[l, j]
            dz[j] = acc
        ydr1 = 0.0  # d/dt of y_d^(r): the r-th derivative's polynomial differentiated once more
        tk = 1.0
        for k in range(1, dref.shape[2]):
            ydr1 += k * dref[i, r, k] * tk
            tk *= t
        dsdt = fz[row] + ydr1
        for l in range(p):
            dsdt -= E_true[i, l] * dQt[l]
        keep = aw.fk[i]
        dk = eps * max(1.0, abs(keep))
        aw.fk[i] = keep + dk
        signal_column(y, f0, n, ident, aw, f1, dk, jac, ft, dz, dsdt, -1)
        aw.fk[i] = keep
        # x_i
        for j in range(n):
            dz[j] = 0.0
        dz[row] = 1.0
        keep = aw.xv[i]
        dk = eps * max(1.0, abs(keep))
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
            dk = eps * max(1.0, abs(keep))
            aw.phi[i, k] = keep + dk
            signal_column(y, f0, n, ident, aw, f1, dk, jac, ft, dz, dsdt, -1)
            aw.phi[i, k] = keep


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


@jit(_nrt=False, inline="always", error_model="numpy")
def _reads_filters(jac, i, f_lo, f_hi):
    for f in range(f_lo, f_hi):
        if jac[i, f] != 0.0:
            return True
    return False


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


@jit(_nrt=False, error_model="numpy")
def integrate_adaptive(terms, y, opts, iopts, model, ident, plant, tab, rec, max_abs_z, w, aw, sw, jac, ft, y1, f1, jw, dz,
                       cidx, Sm, spiv, dF, xc):
    """``integrate`` for the augmented vector y (N,): Rodas4 with error control on every
    component and a dense LU of I/(h gamma) - jac (the identifier couples into z through E_hat);
    after each accepted step theta_hat is put back on the box (the projection of its derivative
    keeps it there up to the local error). Returns (status, steps, nrec, J_meas)."""
    t_final, rtol, atol = opts[T_FINAL], opts[RTOL], opts[ATOL]
    h0, max_step, z_limit = opts[FIRST_STEP], opts[MAX_STEP], opts[Z_LIMIT]
    noise_std = opts[NOISE_STD]
    max_steps, record, n_samples = iopts[MAX_STEPS], iopts[RECORD] != 0, iopts[N_SAMPLES]
    TA, TC, TCT, TD, gam = tab.a, tab.C, tab.c, tab.d, tab.gamma
    f0, fp, ys, yn, yo, fo, ks = sw.f0, sw.fp, sw.ys, sw.yn, sw.yo, sw.fo, sw.ks
    u = w.u
    n = w.xi.shape[0]
    d = ident.basis.shape[0]
    N = y.shape[0]
    S = TCT.shape[0]
    f_lo = n + 1 + d  # the filters' block (empty without them)
    f_hi = f_lo + (N - cidx.shape[0])
    t = 0.0
    h = min(h0, max_step, t_final)
    steps = 0
    status = STATUS_OK
    nrec = 0
    J_meas = 0.0
    k_sample = 0
    nominal = not plant.distinct
    for i in range(plant.viscous.shape[0]):
        if plant.viscous[i] != 0.0 or plant.coulomb[i] != 0.0:
            nominal = False
    if noise_std > 0:
        np.random.seed(iopts[NOISE_SEED])
    rhs_adaptive(terms, t, y, model, ident, plant, w, aw, f0)
    for i in range(N):
        yo[i] = y[i]
        fo[i] = f0[i]
    t_old = 0.0
    while True:
        if noise_std > 0:
            # The step's samples summed from 0, then added (this trial's order since issue 10).
            k_sample, part = measured_cost(t_old, t, yo, fo, y, f0, opts, n_samples, k_sample, model.W, ys, 0.0)
            J_meas += part
        bad_z = track_z(y, n, z_limit, max_abs_z)
        for j in range(n + 1, N):
            if not np.isfinite(y[j]):
                bad_z = True
        if record:
            if not record_point(rec, nrec, t, y, f0, u):
                status = STATUS_RECORD_FULL
                break
            nrec += 1
        stop = stop_status(bad_z, y[n], t, t_final, steps, max_steps)
        if stop >= 0:
            status = stop
            break
        if nominal:
            jacobian_nominal(terms, t, y, f0, model, ident, w, jw, aw, jac, ft, y1, f1, dz)
        else:
            jacobian_adaptive(terms, t, y, f0, model, ident, plant, w, aw, jac, ft, y1, f1)
        while True:
            if h < STEP_FLOOR * t_final:
                status = underflow_status(ks[S - 1], n)
                break
            last = h >= t_final - t
            if last:
                h = t_final - t
            inv_h = 1.0 / h
            inv_hg = inv_h / gam
            schur_factor(jac, inv_hg, f_lo, f_hi, cidx, Sm, spiv, dF)
            for st in range(S):
                if st == 0:
                    stage_rhs(f0, ft, ks, TC, TD, st, h, inv_h)
                else:
                    stage_point(y, ks, TA, st, ys)
                    rhs_adaptive(terms, t + TCT[st] * h, ys, model, ident, plant, w, aw, fp)
                    stage_rhs(fp, ft, ks, TC, TD, st, h, inv_h)
                schur_solve(jac, f_lo, f_hi, cidx, Sm, spiv, dF, ks[st], xc)
            err = step_error(y, ys, ks[S - 1], rtol, atol, yn)
            if err <= 1.0:
                t_old = t
                t = t_final if last else t + h
                accept_step(y, yn, f0, yo, fo)
                for k in range(d):
                    y[n + 1 + k] = min(max(y[n + 1 + k], ident.low[k]), ident.high[k])
                h = next_step(h, err, max_step)
                break
            h = next_step(h, err, max_step)
        if status != STATUS_OK:
            break
        steps += 1
        rhs_adaptive(terms, t, y, model, ident, plant, w, aw, f0)
    if status == STATUS_OK and noise_std > 0 and not np.isfinite(J_meas):
        status = STATUS_MEASUREMENT_OVERFLOW
    return status, steps, nrec, J_meas


@jit(error_model="numpy")
def trial_adaptive(terms, y0, opts, iopts, model, ident, plant, tab, rec, max_abs_z):
    """One adapting trial from the augmented initial vector y0 (N,) (z(0), J(0) = 0, theta_hat(0),
    the filters' and Gamma's initial values; see ``adaptive_layout``).

    Returns (J, status, steps, final vector (N,), records written, J_meas); see ``integrate_adaptive``.
    """
    m = model.rdeg.shape[0]
    p = model.E_true.shape[1]
    d = ident.basis.shape[0]
    n = model.P.shape[0]
    N = y0.shape[0]
    S = tab.c.shape[0]
    y = y0.copy()
    sw = step_work(N, 0, S)
    i_theta, i_omega0, i_omega, i_gamma, _ = adaptive_layout(n, m, d, ident.law)
    nF = i_gamma - i_omega0
    cidx = np.empty(N - nF, dtype=np.int64)  # every state but the filters
    for a in range(i_omega0):
        cidx[a] = a
    for a in range(i_gamma, N):
        cidx[a - nF] = a
    nC = N - nF
    try:
        status, steps, nrec, J_meas = integrate_adaptive(terms, 
            y, opts, iopts, model, ident, plant, tab, rec, max_abs_z, field_work(n, m, p, model.dref),
            adaptive_work(m, p, d), sw, np.empty((N, N)), np.empty(N), np.empty(N), np.empty(N),
            jacobian_work(n, p), np.empty(n), cidx, np.empty((nC, nC)), np.empty(nC, dtype=np.int64),
            np.empty(nF), np.empty(nC))
    except Exception:  # noqa: BLE001
        status, steps, nrec, J_meas = STATUS_MODEL_ERROR, 0, 0, np.nan
        y[n] = np.nan
    return y[n], status, steps, y.copy(), nrec, J_meas


@jit(error_model="numpy")
def field_adaptive(terms, t, y, model, ident, plant):
    """The augmented field at (t, y (N,)): returns (dx (N,), u (m,)), for tests."""
    n = model.P.shape[0]
    m = model.rdeg.shape[0]
    p = model.E_true.shape[1]
    w = field_work(n, m, p, model.dref)
    dx = np.empty(y.shape[0])
    rhs_adaptive(terms, t, y, model, ident, plant, w, adaptive_work(m, p, ident.basis.shape[0]), dx)
    return dx, w.u.copy()


# --- entry points ---------------------------------------------------------------------------


@jit(error_model="numpy")
def trial(terms, x0, opts, iopts, model, E_hat, tab, rec, max_abs_z):
    """``run_trial`` (one trial with records), called from Python."""
    return run_trial(terms, x0, opts, iopts, model, E_hat, tab, rec, max_abs_z)


@jit(error_model="numpy")
def limited_trial(terms, x0, opts, iopts, sopts, u_max, model, E_hat, tab, rec, max_abs_z):
    """``run_limited_trial``, called from Python."""
    return run_limited_trial(terms, x0, opts, iopts, sopts, u_max, model, E_hat, tab, rec, max_abs_z)


SYSTEM_SIGNATURE = numba.types.void(numba.float64[::1], numba.float64, numba.float64[::1], numba.float64[::1],
                                    numba.float64[:, ::1], numba.float64[::1])
"""The signature of a system's ``affine_terms(xi, t, params, b, A, Q)``."""
TERMS = numba.types.FunctionType(SYSTEM_SIGNATURE)


class EntryPoint:
    """A kernel function called from Python with a system's ``affine_terms`` first.

    It is compiled for ``terms`` of type ``TERMS`` (a first-class function), not for a particular
    system's function: every system shares its machine code and its cache entry, and a new
    system compiles only its own ``affine_terms``. Compiled on the first call with each layout
    of the other arguments.
    """

    def __init__(self, dispatcher):
        self.dispatcher = dispatcher

    def __call__(self, terms, *args):
        if self.dispatcher.signatures:  # compilation is disabled: numba converts terms to TERMS
            try:
                return self.dispatcher(terms, *args)
            except TypeError:
                if (TERMS, *(numba.typeof(a) for a in args)) in self.dispatcher.signatures:
                    raise
        self._compile((TERMS, *(numba.typeof(a) for a in args)))
        return self.dispatcher(terms, *args)

    def _compile(self, signature) -> None:
        self.dispatcher.disable_compile(False)
        try:
            try:
                self.dispatcher.compile(signature)
            except Exception as exc:  # noqa: BLE001 (a cache entry that does not load: damage)
                if isinstance(exc, numba.core.errors.TypingError):
                    raise
                discard_damaged(exc)
                self.dispatcher.compile(signature)
        finally:
            self.dispatcher.disable_compile()  # never specialised on a system's own dispatcher type


_SYSTEM_FUNCTIONS: dict = {}


def system_terms(func):
    """The function the kernel calls for a system's ``affine_terms``.

    The package's own systems' functions (made by ``iac_gym.engine.cache.jit``, cached under its
    checked rule) as they are; any other, a plain Python function or a numba dispatcher, is
    compiled here from its Python source, in memory, once per process, with numpy's error model:
    it is never read from a cache (so never stale after an edit to a helper it calls, and never
    loaded from a folder others can write), and compiling it is all a new system costs.
    """
    if is_package_function(func):
        return func
    py_func = getattr(func, "py_func", func)
    if not callable(py_func):
        raise ValueError(f"affine_terms must be a function, got {func!r}")
    if py_func not in _SYSTEM_FUNCTIONS:
        _SYSTEM_FUNCTIONS[py_func] = numba.njit(error_model="numpy")(py_func)
    return _SYSTEM_FUNCTIONS[py_func]


ENTRY_POINTS = ("trial", "trial_batch", "field", "field_jacobian", "limited_trial", "limited_trial_batch",
                "trial_adaptive", "field_adaptive")
entry = SimpleNamespace(**{name: EntryPoint(globals()[name]) for name in ENTRY_POINTS})
"""The entry points, each called as ``entry.NAME(terms, *args)``."""
