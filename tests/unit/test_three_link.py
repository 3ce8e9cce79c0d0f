"""The three-link arm: H, C, G against a sympy derivation, physics identities, and J against Radau."""

import functools

import numpy as np
import pytest
import scipy.integrate
from reference_models import assert_iss_inequality, central_hessian, radau_cost, three_link_symbolic

from iac_gym.control import ISSDesign
from iac_gym.reference import preset_reference
from iac_gym.simulate import TrialSimulator
from iac_gym.systems import ThreeLinkArm
from iac_gym.systems.three_link import three_link_defaults

ARM = ThreeLinkArm()
RNG = np.random.default_rng(3)
STATES = [(RNG.uniform(-np.pi, np.pi, 3), RNG.normal(0, 2, 3)) for _ in range(20)]


@functools.lru_cache(maxsize=None)
def symbolic_model():
    """H, C, G and C q' (Euler-Lagrange) of the default arm from sympy (tests/reference_models.py)."""
    a = ARM
    return three_link_symbolic((a.m1, a.m2, a.m3), (a.l1, a.l2, a.l3), (a.lc1, a.lc2, a.lc3),
                               (a.I1, a.I2, a.I3), a.g)


@pytest.mark.slow
@pytest.mark.parametrize("k", range(8))
def test_H_C_G_match_a_sympy_derivation(k):
    H, C, G, el = symbolic_model()
    q, qd = STATES[k]
    np.testing.assert_allclose(ARM.H(q), H(q, qd), rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(ARM.C(q, qd), C(q, qd), rtol=1e-12, atol=1e-11)
    np.testing.assert_allclose(ARM.G(q), G(q, qd), rtol=1e-13, atol=1e-11)
    np.testing.assert_allclose(ARM.C(q, qd) @ qd, el(q, qd), rtol=1e-11, atol=1e-10)


def test_sympy_derivation_is_sensitive_to_the_parameters():
    """The comparison above can fail: a changed centre of mass changes H, C and G."""
    H, C, G, _ = symbolic_model()
    other = ThreeLinkArm(lc3=0.31)
    q, qd = STATES[0]
    assert np.abs(other.H(q) - H(q, qd)).max() > 1e-3
    assert np.abs(other.C(q, qd) - C(q, qd)).max() > 1e-4
    assert np.abs(other.G(q) - G(q, qd)).max() > 1e-2


def test_inertia_symmetric_positive_definite():
    for q, _ in STATES:
        H = ARM.H(q)
        np.testing.assert_array_equal(H, H.T)
        assert np.linalg.eigvalsh(H).min() > 0


def test_H_dot_minus_2C_is_skew_symmetric():
    eps = 1e-6
    for q, qd in STATES:
        H_dot = (ARM.H(q + eps * qd) - ARM.H(q - eps * qd)) / (2 * eps)
        N = H_dot - 2 * ARM.C(q, qd)
        np.testing.assert_allclose(N, -N.T, atol=1e-8)
        assert np.abs(N).max() > 1e-2  # not trivially zero


def test_class_form_matches_robot_matrices():
    for q, qd in STATES[:6]:
        xi = np.ravel(np.column_stack([q, qd]))
        b, A, Q = ARM.evaluate(xi)
        H, C, G = ARM.H(q), ARM.C(q, qd), ARM.G(q)
        np.testing.assert_allclose(A, np.linalg.inv(H), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(b, -np.linalg.solve(H, C @ qd + G), rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(Q, -G, rtol=1e-15)


@pytest.mark.slow
def test_energy_conserved_without_control():
    """tau = 0 and no E term: q'' = b(xi) (the class form with u = 0) conserves H + V."""
    def f(t, x):
        b, _, _ = ARM.evaluate(np.ravel(np.column_stack([x[:3], x[3:]])))
        return np.concatenate([x[3:], b])

    x0 = np.array([0.3, -0.5, 0.8, 1.0, -2.0, 1.5])
    sol = scipy.integrate.solve_ivp(f, (0, 3.0), x0, method="Radau", rtol=1e-11, atol=1e-11)
    assert sol.success
    energy = np.array([ARM.energy(x[:3], x[3:]) for x in sol.y.T])
    assert np.ptp(energy) < 1e-7 * np.abs(energy).max()
    assert np.ptp(sol.y[0]) > 0.5  # the arm really moved


def test_invalid_parameters_are_rejected():
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="m3"):
            ThreeLinkArm(m3=bad)


def make_simulator(cfg):
    return TrialSimulator(cfg["system"](**cfg["system_kwargs"]), ISSDesign((2, 2, 2), cfg["gains"]),
                          preset_reference(cfg), cfg["cost_weight"], cfg["t_final"])


def symbolic_class_form():
    """(b, A, Q) of the arm from the sympy matrices: the model of the independent closed loop."""
    H, C, G, _ = symbolic_model()

    def model(xi, t):
        q, qd = xi[0::2], xi[1::2]
        Hq, Gq = H(q, qd), G(q, qd)
        return -np.linalg.solve(Hq, C(q, qd) @ qd + Gq), np.linalg.inv(Hq), -Gq

    return model


@pytest.mark.slow
@pytest.mark.parametrize("uncertainty, theta", [
    ("row", np.zeros(3)),
    ("row", np.array([1.0, -1.0, 1.0])),
    ("full", np.array([0.5, -0.2, 0.1, 0.0, 0.3, -0.7, 1.0, 0.2, -0.4])),
])
def test_cost_matches_an_independent_closed_loop_by_radau(uncertainty, theta):
    cfg = three_link_defaults(uncertainty)
    true_E = np.tensordot(cfg["true_theta"], cfg["basis"], 1)
    E_hat = np.tensordot(theta, cfg["basis"], 1)
    J = make_simulator(cfg).run(true_E, E_hat).J
    J_ref = radau_cost(symbolic_class_form(), (2, 2, 2), cfg["gains"], preset_reference(cfg).coeffs,
                       cfg["cost_weight"], true_E, E_hat, cfg["t_final"], np.zeros(6))
    assert J_ref > 1e-2
    assert J == pytest.approx(J_ref, rel=1e-6)


@pytest.mark.parametrize("uncertainty", ["row", "full"])
def test_recommended_problem_is_well_posed(uncertainty):
    """J(0) of order 1; every trial of a random sample and the corners of the box stays bounded;
    J is zero at the truth and larger everywhere else sampled; the Hessian at the truth is
    positive definite."""
    cfg = three_link_defaults(uncertainty)
    sim = make_simulator(cfg)
    basis, truth = cfg["basis"], cfg["true_theta"]
    d = len(truth)
    true_E = np.tensordot(truth, basis, 1)
    rng = np.random.default_rng(1)
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * d)).reshape(d, -1).T
    thetas = np.vstack([np.zeros(d), corners, rng.uniform(cfg["low"], cfg["high"], (100, d))])
    res = sim.run_batch(true_E, np.tensordot(thetas, basis, 1))
    assert set(res.status) == {"ok"} and np.all(np.isfinite(res.J))
    assert res.max_abs_z.max() < 1.0  # rad, rad/s: no divergence anywhere in the box
    assert 0.3 < res.J[0] < 3.0
    assert sim.run(true_E, true_E).J < 1e-12 < res.J.min()
    h = 0.02
    eig = np.linalg.eigvalsh(central_hessian(lambda th: sim.run(true_E, np.tensordot(th, basis, 1)).J, truth, h))
    assert eig.min() > 1e-3 and eig.max() / eig.min() < 1e3


def test_iss_inequality_along_a_trajectory():
    """dV/dt <= -||z||^2 + ||E - E_hat||^2 / 2 with V = z^T P z (the paper's Theorem), full E."""
    cfg = three_link_defaults("full")
    true_E = np.tensordot(cfg["true_theta"], cfg["basis"], 1)
    assert_iss_inequality(make_simulator(cfg), true_E, np.zeros_like(true_E))


def test_defaults_reject_an_unknown_uncertainty():
    with pytest.raises(ValueError, match="uncertainty"):
        three_link_defaults("diagonal")
