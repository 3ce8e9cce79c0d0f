"""The reference model: a plain-numpy implementation of the paper's two-link closed loop.

Written straight from the paper's equations (robot, robot_c, robot_g, tau_nominal_robot,
tau_robust_robot, uncertain_robot, cost) and sharing no code with the compiled simulator: it is
what a user would write with scipy. The tests check the environment against its Radau solution
at tight tolerances, and ``benchmarks/sim_speed.py`` times it as the baseline.
"""

from __future__ import annotations

import numpy as np
import scipy.integrate
import scipy.linalg

PAPER = dict(m1=10.5, m2=5.5, l1=1.1, l2=1.1, lc1=0.5, lc2=0.5, I1=11 / 12, I2=5.5 / 12, g=9.8)


def robot_matrices(q, qd, p, gravity="paper"):
    """H, C, G of eqs. (robot_c), (robot_g)."""
    m1, m2, l1, l2, lc1, lc2, I1, I2, g = (p[k] for k in ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g"))
    H11 = m1 * lc1**2 + I1 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * np.cos(q[1])) + I2
    H12 = m2 * l1 * lc2 * np.cos(q[1]) + m2 * lc2**2 + I2
    H22 = m2 * lc2**2 + I2
    H = np.array([[H11, H12], [H12, H22]])
    h = m2 * l1 * lc2 * np.sin(q[1])
    C = np.array([[-h * qd[1], -h * qd[0] - h * qd[1]], [h * qd[0], 0.0]])
    lever = l2 if gravity == "paper" else lc2
    G = np.array([m1 * lc1 * g * np.cos(q[0]) + m2 * g * (lever * np.cos(q[0] + q[1]) + l1 * np.cos(q[0])),
                  m2 * lc2 * g * np.cos(q[0] + q[1])])
    return H, C, G


def quintic(t, qf, tf):
    """q_ref, q_ref', q_ref'' of the rest-to-rest quintic from 0 to qf in tf."""
    s = t / tf
    return (qf * (10 * s**3 - 15 * s**4 + 6 * s**5),
            qf * (30 * s**2 - 60 * s**3 + 30 * s**4) / tf,
            qf * (60 * s - 180 * s**2 + 120 * s**3) / tf**2)


def lyapunov_P(Kp, Kd):
    At = np.zeros((4, 4))
    At[0, 1] = At[2, 3] = 1.0
    At[1, :2] = [-Kp[0], -Kd[0]]
    At[3, 2:] = [-Kp[1], -Kd[1]]
    return scipy.linalg.solve_continuous_lyapunov(At.T, -np.eye(4))


def uncertainty_matrix(delta) -> np.ndarray:
    """E from its unknown entries: (D1, D2) is the paper's ``[[D1, D2], [0, 0]]``; (D1, D2, D3, D4) is
    the full ``[[D1, D2], [D3, D4]]``."""
    delta = np.asarray(delta, dtype=float)
    if delta.shape == (2,):
        return np.array([[delta[0], delta[1]], [0.0, 0.0]])
    if delta.shape == (4,):
        return delta.reshape(2, 2).copy()
    raise ValueError(f"need 2 or 4 entries of E, got {delta.tolist()}")


def closed_loop(theta_hat, true_theta=(0.3, 0.6), Kp=(10.0, 10.0), Kd=(5.0, 5.0), Q1=None, Q2=None,
                qf=1.5, tf=2.0, params=None, gravity="paper", robust=True):
    """Right-hand side f(t, [q1, q2, q1', q2', J]) of the paper's closed loop.

    ``theta_hat`` and ``true_theta`` hold 2 entries (E's first row, the paper's example) or 4 (the
    whole of E, row-major: the paper's general law).

    ``robust=False`` drops the term ``Bt^T P z ||G||^2`` (keeping the certainty-equivalence part
    ``E_hat G``), which voids the ISS guarantee; the tests use it to show that their checks can fail.
    """
    p = dict(PAPER if params is None else params)
    Q1 = 100 * np.eye(2) if Q1 is None else np.asarray(Q1, float)
    Q2 = 100 * np.eye(2) if Q2 is None else np.asarray(Q2, float)
    E, E_hat = uncertainty_matrix(true_theta), uncertainty_matrix(theta_hat)
    P = lyapunov_P(Kp, Kd)
    BtT = np.array([[0, 1, 0, 0], [0, 0, 0, 1.0]])
    Kp, Kd = np.diag(Kp), np.diag(Kd)

    def f(t, x):
        q, qd = x[0:2], x[2:4]
        qr, qrd, qrdd = (np.array([v, v]) for v in quintic(t, qf, tf))
        H, C, G = robot_matrices(q, qd, p, gravity)
        e, ed = q - qr, qd - qrd
        z = np.array([e[0], ed[0], e[1], ed[1]])
        tau_n = C @ qd + G + H @ (qrdd - Kd @ ed - Kp @ e)
        tau_r = -H @ (BtT @ P @ z * (G @ G) * robust - E_hat @ G)
        tau = tau_n + tau_r
        qdd = np.linalg.solve(H, tau) - np.linalg.solve(H, C @ qd + G) - E @ G
        dJ = e @ Q1 @ e + ed @ Q2 @ ed
        return np.concatenate([qd, qdd, [dJ]])

    f.P = P
    f.E_error = E - E_hat
    return f


def state_to_z(q, qd, t, qf=1.5, tf=2.0):
    """z = [e1, e1', e2, e2'] from angles and velocities (T, 2) at times t (T,)."""
    qr, qrd, _ = quintic(t, qf, tf)
    e, ed = q - qr[:, None], qd - qrd[:, None]
    return np.stack([e[:, 0], ed[:, 0], e[:, 1], ed[:, 1]], axis=1)


def error_derivative(f, t, q, qd, qf=1.5, tf=2.0):
    """z' = [e1', e1'', e2', e2''] of the closed loop f at time t, angles q and velocities qd."""
    _, qrd, qrdd = quintic(t, qf, tf)
    out = f(t, np.concatenate([q, qd, [0.0]]))
    return np.array([out[0] - qrd, out[2] - qrdd, out[1] - qrd, out[3] - qrdd])


def radau_cost(theta_hat, rtol=1e-10, atol=1e-12, dense=False, **kw):
    """J of one trial by scipy's Radau (and the solution object when ``dense``)."""
    f = closed_loop(theta_hat, **kw)
    tf = kw.get("tf", 2.0)
    sol = scipy.integrate.solve_ivp(f, (0.0, tf), np.zeros(5), method="Radau", rtol=rtol, atol=atol,
                                    dense_output=dense)
    assert sol.success, sol.message
    return (sol.y[4, -1], sol) if dense else sol.y[4, -1]
