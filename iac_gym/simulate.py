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

import functools
from dataclasses import dataclass

import numba
import numpy as np

from ._linalg import lu_factor, lu_solve, quadratic_form
from .control import ISSDesign, iss_control
from .reference import PolynomialReference
from .systems.base import ControlAffineSystem

STATUS_NAMES = ("ok", "diverged", "max_steps", "record_full")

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


@functools.lru_cache(maxsize=None)
def _compile_trial(affine_terms):
    """Build the compiled closed-loop trial for one system's ``affine_terms`` (once per process)."""

    @numba.njit(_nrt=False, inline="always")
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

    @numba.njit(_nrt=False)
    def rhs(t, x, params, dref, rdeg, offs, K, P, W, E_true, E_hat, dx, xi, yd, b, A, Qv, vs, u, work, piv, tp):
        # x = [z, J]. Reference and its derivatives at t, then xi = xi_ref + z.
        n = xi.shape[0]
        m = b.shape[0]
        reference(t, dref, rdeg, tp, yd)
        for i in range(m):
            r = rdeg[i]
            off = offs[i]
            v = yd[i, r]
            for d in range(r):
                xi[off + d] = yd[i, d] + x[off + d]
                v -= K[off + d] * x[off + d]
            vs[i] = v
        affine_terms(xi, t, params, b, A, Qv)
        # Controller: sees the nominal model and E_hat only.
        q_sq = iss_control(x, vs, b, A, Qv, E_hat, P, offs, rdeg, u, work, piv)
        # Plant: the same model with the true E; z' = xi' - xi_ref'.
        for i in range(m):
            r = rdeg[i]
            off = offs[i]
            for d in range(r - 1):
                dx[off + d] = x[off + d + 1]
            acc = b[i] - yd[i, r]
            for j in range(m):
                acc += A[i, j] * u[j] + E_true[i, j] * Qv[j]
            dx[off + r - 1] = acc
        dx[n] = quadratic_form(W, x)
        return q_sq

    @numba.njit(_nrt=False)
    def jacobian(t, y, params, dref, rdeg, offs, K, P, W, E_true, E_hat, jac, ft, xi, yd, b, A, Qv, tp, q0, dQ, dQt):
        """Jacobian d[z', J']/d[z, J] and d[z', J']/dt at fixed (z, J), written into jac and ft.

        In exact arithmetic the controller turns the plant into the error dynamics of eq. (dyn_z),
        z_acc,i = -sum_d K z_d - (Bt^T P z)_i ||Q||^2 + ((E - E_hat) Q(xi, t))_i, so only dQ/dxi
        and dQ/dt are needed: forward differences of the system's Q, no controller evaluation.
        (E is the plant's: the integrator simulates the plant, and the controller never sees it.)
        """
        n = xi.shape[0]
        m = b.shape[0]
        eps = 1.4901161193847656e-08  # sqrt(machine epsilon)
        reference(t, dref, rdeg, tp, yd)
        for i in range(m):
            for d in range(rdeg[i]):
                xi[offs[i] + d] = yd[i, d] + y[offs[i] + d]
        affine_terms(xi, t, params, b, A, Qv)
        s = 0.0
        for j in range(m):
            q0[j] = Qv[j]
            s += Qv[j] * Qv[j]
        for k in range(n):
            dk = eps * max(1.0, abs(xi[k]))
            keep = xi[k]
            xi[k] = keep + dk
            affine_terms(xi, t, params, b, A, Qv)
            xi[k] = keep
            for j in range(m):
                dQ[j, k] = (Qv[j] - q0[j]) / dk
        # Along t at fixed z, xi moves with the reference: xi' = xi_ref'.
        dt = eps * max(1.0, t)
        for i in range(m):
            for d in range(rdeg[i]):
                xi[offs[i] + d] += dt * yd[i, d + 1]
        affine_terms(xi, t + dt, params, b, A, Qv)
        for j in range(m):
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
            w = 0.0
            for j in range(n):
                w += P[row, j] * y[j]
            for k in range(n):
                ds = 0.0
                de = 0.0
                for j in range(m):
                    ds += 2.0 * q0[j] * dQ[j, k]
                    de += (E_true[i, j] - E_hat[i, j]) * dQ[j, k]
                jac[row, k] = -s * P[row, k] - w * ds + de
            for d in range(r):
                jac[row, off + d] -= K[off + d]
            ds = 0.0
            de = 0.0
            for j in range(m):
                ds += 2.0 * q0[j] * dQt[j]
                de += (E_true[i, j] - E_hat[i, j]) * dQt[j]
            ft[row] = -w * ds + de

    # The integrator allocates nothing and runs without reference counting (_nrt=False): with
    # it, the atomic increments and decrements on the many small arrays cost about 40% of a trial.
    @numba.njit(_nrt=False)
    def integrate(y, opts, iopts, params, dref, rdeg, offs, K, P, W, E_true, E_hat, rec_t, rec_x, rec_f, rec_u,
                  TA, TC, TCT, TD, f0, ft, fp, ys, yn, yo, fo, jac, Wm, wpiv, ks, xi, yd, b, A, Qv, vs, u, work, piv,
                  tp, max_abs_z, q0, dQ, dQt):
        """Integrate [z, J] from y; returns (status, steps, records, measured J).

        opts = [t_final, rtol, atol, first_step, max_step, z_limit, gamma, noise_std, sample_dt];
        iopts = [max_steps, record, n_samples, noise_seed]. With noise_std > 0 the errors are
        sampled every sample_dt (cubic Hermite between steps), each sample gets N(0, noise_std^2)
        noise from numba's generator seeded with noise_seed, and the trapezoid sum of the noisy
        samples' z^T W z is returned as the measured J (else 0).
        """
        t_final, rtol, atol, h0, max_step, z_limit, gam, noise_std, sample_dt = (
            opts[0], opts[1], opts[2], opts[3], opts[4], opts[5], opts[6], opts[7], opts[8])
        max_steps, record, n_samples = iopts[0], iopts[1] != 0, iopts[2]
        n = xi.shape[0]
        N = n + 1
        S = TCT.shape[0]
        t = 0.0
        h = min(h0, max_step, t_final)
        steps = 0
        status = 0
        nrec = 0
        J_meas = 0.0
        k_sample = 0
        if noise_std > 0:
            np.random.seed(iopts[3])
        rhs(t, y, params, dref, rdeg, offs, K, P, W, E_true, E_hat, f0, xi, yd, b, A, Qv, vs, u, work, piv, tp)
        for i in range(N):
            yo[i] = y[i]
            fo[i] = f0[i]
        t_old = 0.0
        while True:
            if noise_std > 0:
                # Samples in (t_old, t] (and t = 0 itself), interpolated on the last step.
                while k_sample < n_samples:
                    tk = t_final if k_sample == n_samples - 1 else k_sample * sample_dt
                    if tk > t:
                        break
                    hs = t - t_old
                    sk = (tk - t_old) / hs if hs > 0 else 0.0
                    h00 = (1.0 + 2.0 * sk) * (1.0 - sk) ** 2
                    h10 = sk * (1.0 - sk) ** 2
                    h01 = sk * sk * (3.0 - 2.0 * sk)
                    h11 = sk * sk * (sk - 1.0)
                    for i in range(n):
                        ys[i] = (h00 * yo[i] + h10 * hs * fo[i] + h01 * y[i] + h11 * hs * f0[i]
                                 + noise_std * np.random.standard_normal())
                    wk = 0.5 * sample_dt if k_sample == 0 or k_sample == n_samples - 1 else sample_dt
                    J_meas += wk * quadratic_form(W, ys)
                    k_sample += 1
            bad = not np.isfinite(y[n])
            for j in range(n):
                a = abs(y[j])
                if not a <= z_limit:  # also catches NaN
                    bad = True
                if a > max_abs_z[j]:
                    max_abs_z[j] = a
            if record:
                if nrec >= rec_t.shape[0]:
                    status = 3
                    break
                rec_t[nrec] = t
                for j in range(N):
                    rec_x[nrec, j] = y[j]
                    rec_f[nrec, j] = f0[j]
                for j in range(u.shape[0]):
                    rec_u[nrec, j] = u[j]  # u of the last rhs call, which was at (t, y)
                nrec += 1
            if bad:
                status = 1
                break
            if t >= t_final:
                break
            if steps >= max_steps:
                status = 2
                break
            jacobian(t, y, params, dref, rdeg, offs, K, P, W, E_true, E_hat, jac, ft, xi, yd, b, A, Qv, tp,
                     q0, dQ, dQt)
            while True:
                if h < 1e-12 * t_final:  # rejected down to nothing: the solution is blowing up
                    status = 1
                    break
                last = False
                if h >= t_final - t:
                    h = t_final - t
                    last = True
                inv_h = 1.0 / h
                inv_hg = inv_h / gam
                for i in range(N):
                    for j in range(N):
                        Wm[i, j] = -jac[i, j]
                    Wm[i, i] += inv_hg
                lu_factor(Wm, wpiv)
                for st in range(S):
                    if st == 0:
                        for i in range(N):
                            ks[0, i] = f0[i] + h * TD[0] * ft[i]
                    else:
                        for i in range(N):
                            acc = y[i]
                            for j in range(st):
                                acc += TA[st, j] * ks[j, i]
                            ys[i] = acc
                        rhs(t + TCT[st] * h, ys, params, dref, rdeg, offs, K, P, W, E_true, E_hat, fp, xi, yd,
                            b, A, Qv, vs, u, work, piv, tp)
                        for i in range(N):
                            acc = fp[i] + h * TD[st] * ft[i]
                            for j in range(st):
                                acc += TC[st, j] * inv_h * ks[j, i]
                            ks[st, i] = acc
                    lu_solve(Wm, wpiv, ks[st])
                err = 0.0
                for i in range(N):
                    yn[i] = ys[i] + ks[S - 1, i]
                    sc = atol + rtol * max(abs(y[i]), abs(yn[i]))
                    e = ks[S - 1, i] / sc
                    err += e * e
                err = np.sqrt(err / N)
                if not np.isfinite(err):
                    err = 1e10
                fac = 0.9 / np.sqrt(np.sqrt(max(err, 1e-10)))  # err ** (-1/4): order-3 estimate
                if err <= 1.0:
                    t_old = t
                    t = t_final if last else t + h
                    for i in range(N):
                        yo[i] = y[i]
                        fo[i] = f0[i]
                        y[i] = yn[i]
                    h = min(max_step, h * min(6.0, max(0.2, fac)))
                    break
                h = h * max(0.2, fac)
            if status != 0:
                break
            steps += 1
            rhs(t, y, params, dref, rdeg, offs, K, P, W, E_true, E_hat, f0, xi, yd, b, A, Qv, vs, u, work, piv, tp)
        return status, steps, nrec, J_meas

    @numba.njit
    def trial(x0, opts, iopts, params, dref, rdeg, offs, K, P, W, E_true, E_hat, rec_t, rec_x, rec_f, rec_u,
              TA, TC, TCT, TD, max_abs_z):
        """Allocate the scratch and integrate one trial; returns (J, status, steps, final z, records, J_meas)."""
        n = x0.shape[0]
        m = rdeg.shape[0]
        N = n + 1
        S = TCT.shape[0]
        y = np.zeros(N)
        y[:n] = x0
        status, steps, nrec, J_meas = integrate(
            y, opts, iopts, params, dref, rdeg, offs, K, P, W, E_true, E_hat, rec_t, rec_x, rec_f, rec_u,
            TA, TC, TCT, TD, np.empty(N), np.empty(N), np.empty(N), np.empty(N), np.empty(N), np.empty(N),
            np.empty(N), np.empty((N, N)), np.empty((N, N)), np.empty(N, dtype=np.int64), np.empty((S, N)),
            np.empty(n), np.empty((m, dref.shape[1])), np.empty(m), np.empty((m, m)), np.empty(m), np.empty(m),
            np.empty(m), np.empty((m, m)), np.empty(m, dtype=np.int64), np.empty(dref.shape[2]), max_abs_z,
            np.empty(m), np.empty((m, n)), np.empty(m))
        return y[n], status, steps, y[:n].copy(), nrec, J_meas

    @numba.njit(parallel=True)
    def trial_batch(x0, opts, iopts, seeds, params, dref, rdeg, offs, K, P, W, E_true, E_hats, TA, TC, TCT, TD,
                    J, J_meas, status, steps, max_abs_z, final_z):
        """``trial`` for every E_hats[k] (and noise seed seeds[k]), in parallel over k; no records."""
        n = x0.shape[0]
        m = rdeg.shape[0]
        for k in numba.prange(E_hats.shape[0]):
            io = iopts.copy()
            io[3] = seeds[k]
            Jk, sk, nk, zk, _, Jm = trial(x0, opts, io, params, dref, rdeg, offs, K, P, W, E_true, E_hats[k],
                                          np.empty(0), np.empty((0, n + 1)), np.empty((0, n + 1)),
                                          np.empty((0, m)), TA, TC, TCT, TD, max_abs_z[k])
            J[k] = Jk
            J_meas[k] = Jm
            status[k] = sk
            steps[k] = nk
            final_z[k, :] = zk

    @numba.njit
    def field(t, x, params, dref, rdeg, offs, K, P, W, E_true, E_hat):
        n = x.shape[0] - 1
        m = rdeg.shape[0]
        dx = np.empty(n + 1)
        u = np.empty(m)
        q_sq = rhs(t, x, params, dref, rdeg, offs, K, P, W, E_true, E_hat, dx, np.empty(n),
                   np.empty((m, dref.shape[1])), np.empty(m), np.empty((m, m)), np.empty(m), np.empty(m), u,
                   np.empty((m, m)), np.empty(m, dtype=np.int64), np.empty(dref.shape[2]))
        return dx, u, q_sq

    return trial, trial_batch, field


@dataclass
class Trajectory:
    """Time series of one trial, T samples at the integrator's steps.

    Attributes:
        t: (T,) s. xi: (T, n) state. xi_ref: (T, n) reference and its derivatives in xi's layout.
        u: (T, m) control. cost: (T,) running cost J(t). z_dot: (T, n) error derivative.
    """

    t: np.ndarray
    xi: np.ndarray
    xi_ref: np.ndarray
    u: np.ndarray
    cost: np.ndarray
    z_dot: np.ndarray

    @property
    def z(self) -> np.ndarray:
        """Tracking errors xi - xi_ref, (T, n)."""
        return self.xi - self.xi_ref


@dataclass
class TrialResult:
    """Outcome of one trial.

    Attributes:
        J: the cost (eq. cost). status: "ok", "diverged" or "max_steps".
        n_steps: integrator steps taken. max_abs_error, final_error: (n,) over z.
        trajectory: the time series when requested, else None.
        J_measured: the cost from noisy samples when noise was requested, else None.
    """

    J: float
    status: str
    n_steps: int
    max_abs_error: np.ndarray
    final_error: np.ndarray
    trajectory: Trajectory | None = None
    J_measured: float | None = None


@dataclass
class BatchResult:
    """Outcome of B trials: the fields of ``TrialResult`` stacked along a first axis of size B."""

    J: np.ndarray
    status: np.ndarray
    n_steps: np.ndarray
    max_abs_error: np.ndarray
    final_error: np.ndarray
    J_measured: np.ndarray | None = None


def _seed(value) -> int:
    seed = int(value)
    if not 0 <= seed < 2**32:
        raise ValueError(f"noise seeds must be integers in [0, 2^32), got {value!r}")
    return seed


def _matrix(name: str, value, shape: tuple[int, int]) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return np.ascontiguousarray(arr)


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
        max_step: largest step, s.
        max_steps: a trial needing more steps stops with status "max_steps".
        divergence_threshold: a trial with any |z_j| above it (or a non-finite state) stops
            with status "diverged".
    """

    def __init__(self, system: ControlAffineSystem, design: ISSDesign, reference: PolynomialReference,
                 cost_weight: np.ndarray, t_final: float, xi0: np.ndarray | None = None,
                 rtol: float = 1e-6, atol: float = 1e-8, first_step: float = 1e-4,
                 max_step: float = 0.1, max_steps: int = 100_000,
                 divergence_threshold: float = 1e3):
        n, m = system.n_states, system.n_outputs
        if tuple(design.relative_degrees) != tuple(system.relative_degrees):
            raise ValueError("design and system have different relative degrees")
        if reference.coeffs.shape[0] != m:
            raise ValueError(f"reference must have {m} polynomials, got {reference.coeffs.shape[0]}")
        for name, v in (("t_final", t_final), ("rtol", rtol), ("atol", atol), ("first_step", first_step),
                        ("max_step", max_step),
                        ("divergence_threshold", divergence_threshold)):
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
        if int(max_steps) < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps!r}")
        self.system, self.design, self.reference = system, design, reference
        self.cost_weight = _matrix("cost_weight", cost_weight, (n, n))
        self.t_final = float(t_final)
        self.xi0 = np.zeros(n) if xi0 is None else _matrix("xi0", np.reshape(xi0, (1, n)), (1, n))[0]
        self.rtol, self.atol = float(rtol), float(atol)
        self.first_step, self.max_step = float(first_step), float(max_step)
        self.max_steps, self.divergence_threshold = int(max_steps), float(divergence_threshold)
        self._rdeg = np.asarray(system.relative_degrees, dtype=np.int64)
        self._dref = reference.derivative_table(int(self._rdeg.max()))
        self._trial, self._trial_batch, self._field = _compile_trial(type(system).affine_terms)
        self._record_capacity = 1024

    def _options(self, noise_std: float, sample_rate: float) -> tuple[np.ndarray, np.ndarray]:
        if not np.isfinite(noise_std) or noise_std < 0:
            raise ValueError(f"noise_std must be a finite number >= 0, got {noise_std!r}")
        if not np.isfinite(sample_rate) or sample_rate <= 0:
            raise ValueError(f"sample_rate must be a positive number of Hz, got {sample_rate!r}")
        n_samples = int(round(self.t_final * sample_rate)) + 1
        opts = np.array([self.t_final, self.rtol, self.atol, self.first_step, self.max_step,
                         self.divergence_threshold, _GAMMA, noise_std, self.t_final / (n_samples - 1)])
        iopts = np.array([self.max_steps, 0, n_samples, 0], dtype=np.int64)
        return opts, iopts

    def _constants(self):
        d = self.design
        return (self.system.params, self._dref, self._rdeg, d.offsets, d.gains_flat, d.P, self.cost_weight)

    def run(self, E_true: np.ndarray, E_hat: np.ndarray, record: bool = False, noise_std: float = 0.0,
            sample_rate: float = 1000.0, noise_seed: int = 0) -> TrialResult:
        """One trial with the plant's true ``E_true`` and the controller's ``E_hat`` (both m x m).

        With ``noise_std > 0`` the result's ``J_measured`` is the cost computed from the errors
        sampled at ``sample_rate`` Hz with independent N(0, noise_std^2) noise on every sample
        (seeded by ``noise_seed``, 0 <= seed < 2^32); ``J`` stays the exact cost.
        """
        m, n = self.system.n_outputs, self.system.n_states
        E_true = _matrix("E_true", E_true, (m, m))
        E_hat = _matrix("E_hat", E_hat, (m, m))
        opts, iopts = self._options(noise_std, sample_rate)
        iopts[1], iopts[3] = int(record), _seed(noise_seed)
        while True:
            cap = self._record_capacity if record else 0
            rec_t, rec_x, rec_f = np.empty(cap), np.empty((cap, n + 1)), np.empty((cap, n + 1))
            rec_u = np.empty((cap, m))
            max_abs_z = np.zeros(n)
            J, status, steps, final_z, nrec, J_meas = self._trial(
                self.xi0, opts, iopts, *self._constants(), E_true, E_hat, rec_t, rec_x, rec_f, rec_u,
                _A, _C, _CT, _D, max_abs_z)
            if status != 3:
                break
            self._record_capacity *= 4
        trajectory = None
        if record:
            trajectory = self._trajectory(rec_t[:nrec], rec_x[:nrec], rec_f[:nrec], rec_u[:nrec])
        # The integrand z^T W z is >= 0: a negative total is round-off of an exact zero (E_hat = E).
        return TrialResult(J=max(float(J), 0.0), status=STATUS_NAMES[status], n_steps=int(steps),
                           max_abs_error=max_abs_z, final_error=final_z, trajectory=trajectory,
                           J_measured=float(J_meas) if noise_std > 0 else None)

    def run_batch(self, E_true: np.ndarray, E_hats: np.ndarray, noise_std: float = 0.0,
                  sample_rate: float = 1000.0, noise_seeds=None) -> BatchResult:
        """``run`` for a batch of estimates ``E_hats`` (B, m, m) in one compiled pass over all cores.

        Each trial is exactly the one ``run`` computes for the same estimate and noise seed
        (``noise_seeds``, shape (B,)); memory is O(B) (no time series).
        """
        m, n = self.system.n_outputs, self.system.n_states
        E_true = _matrix("E_true", E_true, (m, m))
        E_hats = np.ascontiguousarray(E_hats, dtype=np.float64)
        if E_hats.ndim != 3 or E_hats.shape[1:] != (m, m):
            raise ValueError(f"E_hats must have shape (B, {m}, {m}), got {E_hats.shape}")
        if not np.all(np.isfinite(E_hats)):
            bad = np.flatnonzero(~np.all(np.isfinite(E_hats.reshape(len(E_hats), -1)), axis=1))
            raise ValueError(f"E_hats must be finite; trials {bad.tolist()} are not")
        B = E_hats.shape[0]
        seeds = np.zeros(B, dtype=np.int64) if noise_seeds is None else np.array(
            [_seed(s) for s in np.asarray(noise_seeds).reshape(B)], dtype=np.int64)
        opts, iopts = self._options(noise_std, sample_rate)
        J, J_meas = np.empty(B), np.empty(B)
        status, steps = np.empty(B, dtype=np.int64), np.empty(B, dtype=np.int64)
        max_abs_z, final_z = np.zeros((B, n)), np.empty((B, n))
        self._trial_batch(self.xi0, opts, iopts, seeds, *self._constants(), E_true, E_hats, _A, _C, _CT, _D,
                          J, J_meas, status, steps, max_abs_z, final_z)
        return BatchResult(J=np.maximum(J, 0.0), status=np.array(STATUS_NAMES)[status], n_steps=steps,
                           max_abs_error=max_abs_z, final_error=final_z,
                           J_measured=J_meas if noise_std > 0 else None)

    def error_derivative(self, t: float, z: np.ndarray, E_true: np.ndarray, E_hat: np.ndarray):
        """The closed loop's vector field at one point, for inspection and tests (not the hot path).

        Returns ``(z_dot, u, q_sq)``: the error derivative (n,), the control (m,) and ||Q||^2 at
        time ``t`` (s) and tracking error ``z`` (n,).
        """
        m, n = self.system.n_outputs, self.system.n_states
        x = np.zeros(n + 1)
        x[:n] = _matrix("z", np.reshape(z, (1, n)), (1, n))[0]
        dx, u, q_sq = self._field(float(t), x, self.system.params, self._dref, self._rdeg, self.design.offsets,
                                  self.design.gains_flat, self.design.P, self.cost_weight,
                                  _matrix("E_true", E_true, (m, m)), _matrix("E_hat", E_hat, (m, m)))
        return dx[:n], u, float(q_sq)

    def _trajectory(self, t: np.ndarray, x: np.ndarray, f: np.ndarray, u: np.ndarray) -> Trajectory:
        n = self.system.n_states
        xi_ref = np.empty((t.size, n))
        for i, (off, r) in enumerate(zip(self.design.offsets, self.system.relative_degrees)):
            for d in range(r):
                xi_ref[:, off + d] = self.reference.evaluate(t, d)[:, i]
        return Trajectory(t=t.copy(), xi=xi_ref + x[:, :n], xi_ref=xi_ref, u=u.copy(), cost=x[:, n].copy(),
                          z_dot=f[:, :n].copy())
