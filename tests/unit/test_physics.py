"""Physics of the two-link arm and the fixed matrices of the ISS design."""

import numpy as np
import pytest
import scipy.integrate

from iac_gym.control import ISSDesign, companion_matrix, input_matrix, lyapunov_matrix
from iac_gym.systems import TwoLinkArm

RNG = np.random.default_rng(42)
STATES = [(RNG.uniform(-np.pi, np.pi, 2), RNG.normal(0, 2, 2)) for _ in range(25)]


@pytest.mark.parametrize("gravity", ["paper", "textbook"])
def test_inertia_symmetric_positive_definite(gravity):
    arm = TwoLinkArm(gravity=gravity)
    for q, _ in STATES:
        H = arm.H(q)
        np.testing.assert_array_equal(H, H.T)
        assert np.linalg.eigvalsh(H).min() > 0


def test_H_dot_minus_2C_is_skew_symmetric():
    arm = TwoLinkArm()
    eps = 1e-6
    for q, qd in STATES:
        H_dot = (arm.H(q + eps * qd) - arm.H(q - eps * qd)) / (2 * eps)
        N = H_dot - 2 * arm.C(q, qd)
        np.testing.assert_allclose(N, -N.T, atol=1e-8)
        assert np.abs(N).max() > 1e-3 or np.abs(qd).max() < 1e-3  # not trivially zero


def passive_dynamics(arm):
    """Uncontrolled, nominal arm (tau = 0, E = 0), through the class form y'' = b + A u with u = 0."""
    def f(t, x):
        b, _, _ = arm.evaluate(np.array([x[0], x[2], x[1], x[3]]))
        return np.array([x[2], x[3], b[0], b[1]])
    return f


def test_energy_conserved_with_textbook_gravity():
    arm = TwoLinkArm(gravity="textbook")
    x0 = np.array([0.3, -0.5, 1.0, -2.0])
    sol = scipy.integrate.solve_ivp(passive_dynamics(arm), (0, 3.0), x0, method="DOP853", rtol=1e-12, atol=1e-12)
    energy = np.array([arm.energy(x[:2], x[2:]) for x in sol.y.T])
    assert np.ptp(energy) < 1e-8 * np.abs(energy).max()
    assert np.ptp(sol.y[0]) > 0.5  # the arm really moved


def test_paper_gravity_is_not_a_potential_field():
    """PAPER-NOTES erratum: with l2 in G1, dG1/dq2 != dG2/dq1, so no energy is conserved."""
    arm = TwoLinkArm(gravity="paper")
    q, eps = np.array([0.4, 0.7]), 1e-6
    dG1_dq2 = (arm.G(q + [0, eps])[0] - arm.G(q - [0, eps])[0]) / (2 * eps)
    dG2_dq1 = (arm.G(q + [eps, 0])[1] - arm.G(q - [eps, 0])[1]) / (2 * eps)
    assert abs(dG1_dq2 - dG2_dq1) > 1.0
    with pytest.raises(ValueError, match="not the gradient of a potential"):
        arm.energy(q, np.zeros(2))
    # The textbook form is a gradient field.
    tb = TwoLinkArm(gravity="textbook")
    d12 = (tb.G(q + [0, eps])[0] - tb.G(q - [0, eps])[0]) / (2 * eps)
    d21 = (tb.G(q + [eps, 0])[1] - tb.G(q - [eps, 0])[1]) / (2 * eps)
    assert d12 == pytest.approx(d21, rel=1e-7)


def test_class_form_matches_robot_matrices():
    arm = TwoLinkArm()
    for q, qd in STATES[:5]:
        b, A, Q = arm.evaluate(np.array([q[0], qd[0], q[1], qd[1]]))
        H, C, G = arm.H(q), arm.C(q, qd), arm.G(q)
        np.testing.assert_allclose(A, np.linalg.inv(H), rtol=1e-12)
        np.testing.assert_allclose(b, -np.linalg.solve(H, C @ qd + G), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(Q, -G, rtol=1e-15)


def test_paper_parameter_values():
    arm = TwoLinkArm()
    assert (arm.m1, arm.m2, arm.l1, arm.l2, arm.lc1, arm.lc2, arm.g) == (10.5, 5.5, 1.1, 1.1, 0.5, 0.5, 9.8)
    assert arm.I1 == pytest.approx(11 / 12) and arm.I2 == pytest.approx(5.5 / 12)
    # PAPER-NOTES: ||G||^2 is about 3e4 at q = 0.
    assert float(arm.G(np.zeros(2)) @ arm.G(np.zeros(2))) == pytest.approx(2.96e4, rel=0.01)


def test_lyapunov_matrix_closed_form_for_second_order_blocks():
    # For a block [[0, 1], [-Kp, -Kd]]: P = [[Kp p3 + Kd p2, p2], [p2, p3]], p2 = 1/(2 Kp), p3 = (1 + 2 p2)/(2 Kd).
    for Kp, Kd in [(10.0, 5.0), (3.0, 0.7), (100.0, 20.0)]:
        P = lyapunov_matrix(companion_matrix((2,), [(Kp, Kd)]))
        p2 = 1 / (2 * Kp)
        p3 = (1 + 2 * p2) / (2 * Kd)
        np.testing.assert_allclose(P, [[Kp * p3 + Kd * p2, p2], [p2, p3]], rtol=1e-12)


def test_design_matrices_for_mixed_relative_degrees():
    d = ISSDesign((1, 3), [(2.0,), (6.0, 11.0, 6.0)])  # (s + 2), (s + 1)(s + 2)(s + 3)
    At = np.array([[-2.0, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, -6.0, -11.0, -6.0]])
    np.testing.assert_array_equal(d.At, At)
    np.testing.assert_array_equal(d.Bt, input_matrix((1, 3)))
    np.testing.assert_array_equal(d.Bt, [[1, 0], [0, 0], [0, 0], [0, 1]])
    np.testing.assert_allclose(d.At.T @ d.P + d.P @ d.At, -np.eye(4), atol=1e-12)
    assert np.linalg.eigvalsh(d.P).min() > 0
    np.testing.assert_allclose(sorted(np.linalg.eigvals(d.At).real), [-3, -2, -2, -1], atol=1e-9)


@pytest.mark.parametrize("rdeg, p", [((2,), 1), ((2, 2), 2), ((1, 2, 1), 3), ((2,), 3), ((2, 1), 4)])
def test_iss_control_matches_the_formula(rdeg, p):
    """u = A^-1 (v_s - b - Bt^T P z ||Q||^2 - E_hat Q) (eqs. norm + case3), for m = 1, 2, 3, E m x p."""
    from iac_gym.control import iss_control

    rng = np.random.default_rng(len(rdeg) + 10 * p)
    d = ISSDesign(rdeg, [tuple(rng.uniform(1, 3, r)) for r in rdeg])
    m, n = len(rdeg), sum(rdeg)
    for _ in range(10):
        z, v_s, b, Q = rng.normal(size=n), rng.normal(size=m), rng.normal(size=m), rng.normal(size=p)
        A = rng.normal(size=(m, m)) + 3 * np.eye(m)
        E_hat = rng.normal(size=(m, p))
        u = np.empty(m)
        q_sq = iss_control(np.append(z, 123.0), v_s, b, A, Q, E_hat, d.P, d.offsets, np.array(rdeg), u,
                           np.empty((m, m)), np.empty(m, dtype=np.int64))
        expected = np.linalg.solve(A, v_s - b - d.Bt.T @ d.P @ z * (Q @ Q) - E_hat @ Q)
        np.testing.assert_allclose(u, expected, rtol=1e-10, atol=1e-12)
        assert q_sq == pytest.approx(Q @ Q)


@pytest.mark.parametrize("payload", [0.7, 3.0])
def test_a_payload_adds_a_point_mass_at_the_tip(payload):
    # The loaded arm's inertia and gravity (textbook form: the gradient of the potential) against
    # the unloaded arm's plus a point mass p at the tip, x = (l1 c1 + l2 c12, l1 s1 + l2 s12), by
    # hand: H += p J^T J (J the tip's Jacobian), G += p g (l1 c1 + l2 c12, l2 c12).
    from iac_gym.adaptation import ModelError

    arm = TwoLinkArm(gravity="textbook")
    names = ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g")
    params = ModelError(payload=payload).plant_params(arm)
    loaded = TwoLinkArm(**dict(zip(names, params[:9])), gravity="textbook")
    assert loaded.m2 == pytest.approx(arm.m2 + payload) and loaded.l2 == arm.l2
    for q, _ in STATES:
        s1, c1, s12, c12 = np.sin(q[0]), np.cos(q[0]), np.sin(q.sum()), np.cos(q.sum())
        J = np.array([[-arm.l1 * s1 - arm.l2 * s12, -arm.l2 * s12], [arm.l1 * c1 + arm.l2 * c12, arm.l2 * c12]])
        np.testing.assert_allclose(loaded.H(q), arm.H(q) + payload * J.T @ J, rtol=1e-12, atol=1e-12)
        G_tip = payload * arm.g * np.array([arm.l1 * c1 + arm.l2 * c12, arm.l2 * c12])
        np.testing.assert_allclose(loaded.G(q), arm.G(q) + G_tip, rtol=1e-12, atol=1e-12)
