"""Numerical correctness against an independent Radau solution of the paper's equations."""

import numpy as np
import pytest
import scipy.integrate
from conftest import delta_matrix

from iac_gym.envs import TwoLinkISSEnv
from iac_gym.paper_model import PAPER, closed_loop, error_derivative, quintic, radau_cost, state_to_z

NON_DEFAULT = dict(true_theta=(-0.2, 0.45), gains=[(15.0, 6.0), (8.0, 4.0)],
                   cost_weight=[[50.0, 0.0, 10.0, 0.0], [0.0, 5.0, 0.0, 0.0], [10.0, 0.0, 20.0, 0.0],
                                [0.0, 0.0, 0.0, 30.0]], t_final=3.0, y_final=1.0,
                   m1=8.0, m2=4.0, l1=1.0, l2=0.8, lc1=0.45, lc2=0.35, I1=0.7, I2=0.3, g=9.81, gravity="textbook")


def reference_kwargs(kw):
    """The paper model's arguments (its own notation: per-joint Kp, Kd; angle and velocity weights
    Q1, Q2 on z = [e1, e1', e2, e2']) for the environment's arguments ``kw``."""
    params = dict(PAPER)
    params.update({k: kw[k] for k in PAPER if k in kw})
    gains = np.asarray(kw.get("gains", [(10.0, 5.0), (10.0, 5.0)]), dtype=float)
    W = np.asarray(kw["cost_weight"], dtype=float) if "cost_weight" in kw else None
    assert W is None or not W[0::2, 1::2].any()  # no angle-velocity cross weights: the model has none
    return dict(true_theta=kw.get("true_theta", (0.3, 0.6)), Kp=gains[:, 0], Kd=gains[:, 1],
                Q1=None if W is None else W[0::2, 0::2], Q2=None if W is None else W[1::2, 1::2],
                qf=kw.get("y_final", 1.5), tf=kw.get("t_final", 2.0), params=params,
                gravity=kw.get("gravity", "paper"))


@pytest.mark.parametrize("kwargs", [{}, NON_DEFAULT], ids=["default", "non-default"])
@pytest.mark.parametrize("action", [(0.0, 0.0), (1.0, -1.0), (-0.7, 0.9), (0.25, 0.65), (0.301, 0.598)])
def test_cost_matches_radau(kwargs, action):
    """Relative error of J at the default rtol 1e-6, atol 1e-8, set a small factor above what the
    method delivers. Measured (2026-12-14): at most 1.3e-7 where J >= 1e-2 (worst: default,
    (0.25, 0.65)); 1.03e-6 at default (0.301, 0.598), where J = 1.3e-5 and atol, not rtol, sets
    the step size. Dropping the kernel Jacobian's (E - E_hat) dQ term gives 9e-7 to 1.3e-5."""
    env = TwoLinkISSEnv(**kwargs)
    J = env.simulate(np.array(action))["J"]
    J_ref = radau_cost(action, **reference_kwargs(kwargs))
    assert J_ref > 1e-6  # every case has a non-zero J: the tolerance is relative only
    rel = 3e-7 if J_ref >= 1e-3 else 2e-6
    assert abs(J - J_ref) <= rel * J_ref, (J, J_ref, abs(J - J_ref) / J_ref)


@pytest.mark.slow
def test_vector_field_matches_paper_formula():
    """The compiled plant + controller equals the paper's tau_n + tau_r and eq. (uncertain_robot)."""
    rng = np.random.default_rng(0)
    for kwargs in ({}, NON_DEFAULT):
        env = TwoLinkISSEnv(**kwargs)
        ref = reference_kwargs(kwargs)
        true_E = delta_matrix(ref["true_theta"])
        for _ in range(20):
            d_hat = rng.uniform(-1, 1, 2)
            t = rng.uniform(0, ref["tf"])
            z = rng.normal(0, 0.2, 4)
            dz, tau, _ = env.core.simulator.error_derivative(t, z, true_E, delta_matrix(d_hat))
            f = closed_loop(d_hat, **ref)
            qr, qrd, _ = quintic(t, ref["qf"], ref["tf"])
            q = np.array([qr + z[0], qr + z[2]])
            qd = np.array([qrd + z[1], qrd + z[3]])
            expected = error_derivative(f, t, q, qd, ref["qf"], ref["tf"])
            np.testing.assert_allclose(dz, expected, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("kwargs", [{}, NON_DEFAULT], ids=["default", "non-default"])
def test_exact_estimate_gives_perfect_tracking(kwargs):
    """With E_hat = E, z = 0 is invariant: z' at z = 0 is the round-off of terms (b, A u, E Q) that
    cancel exactly, of size |E Q| <= 1e2 rad/s^2, so the errors stay within a few ulps of the
    largest terms (measured: |e| <= 1.1e-16 rad, |e'| <= 1.7e-15 rad/s, J <= 6e-29), where a
    drift of the integrator would show at its tolerance (1e-8)."""
    env = TwoLinkISSEnv(**kwargs)
    info = env.simulate(np.array(reference_kwargs(kwargs)["true_theta"], dtype=np.float64))
    eps = np.finfo(float).eps
    assert np.all(info["max_abs_e"] <= 16 * eps), info["max_abs_e"]  # |q_ref| <= 1.5 rad
    assert np.all(info["max_abs_e_dot"] <= 16 * eps * 1e2), info["max_abs_e_dot"]
    assert 0.0 <= info["J"] <= 1e-24  # t_f tr(W) |z|^2 with |z| <= 4e-13


def iss_margin(env, action, true_E):
    """min over the trajectory of (-|z|^2 + 0.5 |e_Delta|^2) - dV/dt, with V = z^T P z (Theorem case3)."""
    info = env.simulate(np.asarray(action, dtype=np.float64), record=True)
    tr = info["trajectory"]
    E_hat = delta_matrix(info["theta_hat"])
    e_delta_sq = float(np.sum((true_E - E_hat) ** 2))
    P = env.core.design.P
    margins = []
    for t, q, qd, qr, qdr in zip(tr["t"], tr["q"], tr["q_dot"], tr["q_ref"], tr["q_dot_ref"]):
        z = np.array([q[0] - qr[0], qd[0] - qdr[0], q[1] - qr[1], qd[1] - qdr[1]])
        dz, _, _ = env.core.simulator.error_derivative(t, z, true_E, E_hat)
        V_dot = 2.0 * z @ P @ dz
        margins.append(-z @ z + 0.5 * e_delta_sq - V_dot)
    return np.array(margins), e_delta_sq


@pytest.mark.parametrize("action", [(0.0, 0.0), (1.0, -1.0), (-1.0, -1.0), (0.35, 0.5)])
def test_iss_inequality_along_trajectory(env, action):
    margins, e_delta_sq = iss_margin(env, action, delta_matrix((0.3, 0.6)))
    assert margins.size > 50
    assert np.all(margins >= -1e-9 * max(1.0, e_delta_sq))


def test_iss_check_can_fail_without_robust_term():
    """Without Bt^T P z ||G||^2 the same inequality is violated somewhere: the check discriminates."""
    f = closed_loop((0.0, 0.0), robust=False)
    sol = scipy.integrate.solve_ivp(f, (0.0, 2.0), np.zeros(5), method="Radau", rtol=1e-9, atol=1e-11)
    z = state_to_z(sol.y[0:2].T, sol.y[2:4].T, sol.t)
    e_delta_sq = float(np.sum(f.E_error ** 2))
    margins = []
    for t, x, zi in zip(sol.t, sol.y.T, z):
        dz = error_derivative(f, t, x[0:2], x[2:4])
        margins.append(-zi @ zi + 0.5 * e_delta_sq - 2 * zi @ f.P @ dz)
    assert min(margins) < -1e-3
