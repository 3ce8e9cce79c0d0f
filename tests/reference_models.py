"""Independent references for the systems' tests: plain numpy, scipy and sympy, no package code.

- ``three_link_symbolic``: H, C, G of a three-link planar arm from its link kinematics
  (Lagrangian, Euler-Lagrange, Christoffel symbols), differentiated with sympy.
- ``iss_closed_loop`` / ``radau_cost``: the paper's generic closed loop (eqs. norm, feedback,
  case3, lyap, cost) for any model given as a plain function ``model(xi, t) -> (b, A, Q)``,
  integrated in the state ``xi`` (the package integrates the error z) by scipy's Radau.
"""

from __future__ import annotations

import numpy as np
import scipy.integrate
import scipy.linalg
import sympy as sp


def three_link_symbolic(m, l, lc, inertia, g):
    """Numpy functions H(q, qd), C(q, qd), G(q, qd) and EL(q, qd) = C q' (the Euler-Lagrange
    velocity terms, for checking C) of a three-link planar arm, angles from the horizontal.

    Args: m, l, lc, inertia: per-link masses (kg), lengths (m), joint-to-centre-of-mass
    distances (m), moments of inertia about the centre of mass (kg m^2); g in m/s^2.
    """
    q = sp.symbols("q1:4")
    qd = sp.symbols("qd1:4")
    T, V = 0, 0
    x_joint, y_joint, phi = 0, 0, 0
    for i in range(3):
        phi = phi + q[i]
        xc = x_joint + lc[i] * sp.cos(phi)
        yc = y_joint + lc[i] * sp.sin(phi)
        vx = sum(sp.diff(xc, q[j]) * qd[j] for j in range(3))
        vy = sum(sp.diff(yc, q[j]) * qd[j] for j in range(3))
        omega = sum(qd[: i + 1])
        T += sp.Rational(1, 2) * m[i] * (vx**2 + vy**2) + sp.Rational(1, 2) * inertia[i] * omega**2
        V += m[i] * g * yc
        x_joint += l[i] * sp.cos(phi)
        y_joint += l[i] * sp.sin(phi)
    H = sp.Matrix(3, 3, lambda i, j: sp.diff(T, qd[i], qd[j]))
    C = sp.zeros(3, 3)
    for k in range(3):
        for j in range(3):
            C[k, j] = sum(sp.Rational(1, 2) * (sp.diff(H[k, j], q[i]) + sp.diff(H[k, i], q[j])
                                               - sp.diff(H[i, j], q[k])) * qd[i] for i in range(3))
    G = sp.Matrix([sp.diff(V, qi) for qi in q])
    # d/dt dT/dq' - dT/dq - H q'' (the velocity terms of Euler-Lagrange), to check C q'.
    qdd = sp.symbols("qdd1:4")
    el = sp.Matrix([sum(sp.diff(sp.diff(T, qd[k]), v) * dv for v, dv in zip(q + qd, qd + qdd))
                    - sp.diff(T, q[k]) for k in range(3)]) - H * sp.Matrix(qdd)
    el = el.subs({v: 0 for v in qdd})
    args = (q, qd)
    H_f, C_f, G_f, el_f = (sp.lambdify(args, M, "numpy", cse=True) for M in (H, C, G, el))
    return (lambda q_, qd_: np.array(H_f(q_, qd_), dtype=float),
            lambda q_, qd_: np.array(C_f(q_, qd_), dtype=float),
            lambda q_, qd_: np.array(G_f(q_, qd_), dtype=float).ravel(),
            lambda q_, qd_: np.array(el_f(q_, qd_), dtype=float).ravel())


def error_dynamics(rdeg, gains, ref_coeffs):
    """The error dynamics' pieces both closed loops below share, from the gains alone.

    Returns (offsets (m,) int: each output's first row in z; P (n, n): At^T P + P At = -I for the
    block companion matrix At of the gains; last (m,) int: the rows of Bt (each block's last);
    derivs: derivs[i][d] the d-th derivative of y_d,i as a numpy Polynomial, d = 0..r_i).
    """
    n = sum(rdeg)
    offsets = np.concatenate([[0], np.cumsum(rdeg)[:-1]]).astype(int)
    At = np.zeros((n, n))
    for off, r, k in zip(offsets, rdeg, gains):
        At[off:off + r - 1, off + 1:off + r] = np.eye(r - 1)
        At[off + r - 1, off:off + r] = -np.asarray(k, dtype=float)
    P = scipy.linalg.solve_continuous_lyapunov(At.T, -np.eye(n))
    last = offsets + np.asarray(rdeg) - 1
    derivs = [[np.polynomial.Polynomial(c).deriv(d) for d in range(r + 1)] for c, r in zip(ref_coeffs, rdeg)]
    return offsets, P, last, derivs


def iss_closed_loop(model, rdeg, gains, ref_coeffs, W, true_E, E_hat):
    """Right-hand side f(t, [xi, J]) of the ISS closed loop of a system y^(r) = b + A u + E Q.

    ``model(xi, t) -> (b (m,), A (m, m), Q (p,))``; ``gains[i]`` = (k_0, ..., k_{r_i - 1}), the
    error polynomial s^r + k_{r-1} s^{r-1} + ... + k_0; ``ref_coeffs[i]`` = polynomial of y_d,i,
    powers of t ascending; W the (n, n) cost weight on z = xi - xi_ref.
    u = A^-1 (v_s - b) - A^-1 (Bt^T P z ||Q||^2 + E_hat Q), with At^T P + P At = -I.
    """
    n = sum(rdeg)
    offsets, P, last, derivs = error_dynamics(rdeg, gains, ref_coeffs)
    true_E, E_hat, W = (np.asarray(a, dtype=float) for a in (true_E, E_hat, W))

    def f(t, x):
        xi = x[:n]
        b, A, Q = model(xi, t)
        z = np.empty(n)
        v = np.empty(len(rdeg))
        for i, (off, r) in enumerate(zip(offsets, rdeg)):
            yd = [p(t) for p in derivs[i]]
            z[off:off + r] = xi[off:off + r] - yd[:r]
            v[i] = yd[r] - np.dot(gains[i], z[off:off + r])
        robust = (P @ z)[last] * (Q @ Q)
        u = np.linalg.solve(A, v - b) - np.linalg.solve(A, robust + E_hat @ Q)
        acc = b + A @ u + true_E @ Q
        dx = np.empty(n + 1)
        for i, (off, r) in enumerate(zip(offsets, rdeg)):
            dx[off:off + r - 1] = xi[off + 1:off + r]
            dx[off + r - 1] = acc[i]
        dx[n] = z @ W @ z
        return dx

    return f


def radau_cost(model, rdeg, gains, ref_coeffs, W, true_E, E_hat, t_final, xi0, rtol=1e-10, atol=1e-12):
    """J = int_0^tf z^T W z dt of one trial by scipy's Radau (xi0: the initial state)."""
    f = iss_closed_loop(model, rdeg, gains, ref_coeffs, W, true_E, E_hat)
    sol = scipy.integrate.solve_ivp(f, (0.0, t_final), np.append(np.asarray(xi0, float), 0.0), method="Radau",
                                    rtol=rtol, atol=atol)
    assert sol.success, sol.message
    return float(sol.y[-1, -1])


def central_hessian(f, x, h):
    """Hessian of a scalar f at x by central differences of step h (symmetrised), (d, d)."""
    eye = np.eye(len(x)) * h
    H = np.array([[(f(x + a + b) - f(x + a - b) - f(x - a + b) + f(x - a - b)) / (4 * h * h) for b in eye]
                  for a in eye])
    return 0.5 * (H + H.T)


def assert_iss_inequality(sim, true_E, E_hat):
    """The paper's Theorem along a recorded trial of ``sim`` (a TrialSimulator, passed in):
    dV/dt = 2 z^T P z' <= -||z||^2 + ||E - E_hat||^2 / 2 at every recorded step."""
    res = sim.run(true_E, E_hat, record=True)
    e_sq = float(np.sum((np.asarray(true_E) - np.asarray(E_hat)) ** 2))
    P = sim.design.P
    assert len(res.trajectory.t) > 20
    for t, z in zip(res.trajectory.t, res.trajectory.z):
        dz, _, _ = sim.error_derivative(t, z, true_E, E_hat)
        assert 2 * z @ P @ dz <= -z @ z + 0.5 * e_sq + 1e-12


def xswapping_closed_loop(model, plant, rdeg, gains, ref_coeffs, W, true_E, basis, low, high, law, gain,
                          filter_pole, normalisation, viscous, coulomb, coulomb_speed):
    """Right-hand side f(t, x) of the ISS closed loop with the X-swapping identifier, in plain numpy.

    x = [xi (n), J, theta_hat (d), Omega_0 (m), Omega (m, d) row-major, Gamma (d, d) if law is
    "least_squares"]. ``model(xi, t)`` and ``plant(xi, t)`` -> (b, A, Q): the controller's model
    and the plant's; friction tau_f = viscous v + coulomb tanh(v / coulomb_speed) on each input,
    v the top derivative of each output. Written from the equations of iac_gym.adaptation's
    docstring (the filters x' = f + F^T theta, eps = x - Omega_0 - Omega^T theta_hat, the
    normalised gradient / least-squares laws with projection onto [low, high]).
    """
    n, m, d = sum(rdeg), len(rdeg), basis.shape[0]
    offsets, P, last, derivs = error_dynamics(rdeg, gains, ref_coeffs)
    ls = law == "least_squares"

    def f(t, x):
        xi = x[:n]
        theta = np.clip(x[n + 1:n + 1 + d], low, high)
        omega0 = x[n + 1 + d:n + 1 + d + m]
        omega = x[n + 1 + d + m:n + 1 + d + m + m * d].reshape(m, d)
        Gamma = x[n + 1 + d + m + m * d:].reshape(d, d) if ls else gain * np.eye(d)
        b, A, Q = model(xi, t)
        z, v = np.empty(n), np.empty(m)
        for i, (off, r) in enumerate(zip(offsets, rdeg)):
            yd = [p(t) for p in derivs[i]]
            z[off:off + r] = xi[off:off + r] - yd[:r]
            v[i] = yd[r] - np.dot(gains[i], z[off:off + r])
        E_hat = np.tensordot(theta, basis, axes=1)
        u = np.linalg.solve(A, v - b) - np.linalg.solve(A, (P @ z)[last] * (Q @ Q) + E_hat @ Q)
        bp, Ap, Qp = plant(xi, t)
        vel = xi[last]
        tau_f = viscous * vel + coulomb * np.tanh(vel / coulomb_speed)
        acc = bp + Ap @ (u - tau_f) + true_E @ Qp
        fk = b + A @ u
        phi = np.einsum("kij,j->ik", basis, Q)
        eps = vel - omega0 - omega @ theta
        norm = 1.0 + normalisation * np.einsum("ik,kl,il->", omega, Gamma, omega)
        theta_dot = Gamma @ (omega.T @ eps) / norm
        raw = x[n + 1:n + 1 + d]
        theta_dot[((raw >= high) & (theta_dot > 0)) | ((raw <= low) & (theta_dot < 0))] = 0.0
        dx = [np.zeros(n), [z @ W @ z], theta_dot, -filter_pole * (omega0 - vel) + fk,
              (-filter_pole * omega + phi).ravel()]
        for i, (off, r) in enumerate(zip(offsets, rdeg)):
            dx[0][off:off + r - 1] = xi[off + 1:off + r]
            dx[0][off + r - 1] = acc[i]
        if ls:
            GO = omega @ Gamma  # row i: (Gamma Omega_i)^T (Gamma symmetric)
            dx.append((-GO.T @ GO / norm).ravel())
        return np.concatenate(dx)

    return f
