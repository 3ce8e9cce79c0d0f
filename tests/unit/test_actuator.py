"""The soft-landing actuator: model against its equations, forces, energy, and J against Radau."""

import numpy as np
import pytest
import scipy.integrate
from reference_models import assert_iss_inequality, central_hessian, radau_cost

from iac_gym.control import ISSDesign
from iac_gym.reference import preset_reference
from iac_gym.simulate import TrialSimulator
from iac_gym.systems.actuator import SoftLandingActuator, actuator_defaults

# The defaults in SI units, written out (Benosman and Atinc's values as documented in the module).
M, K, ETA, X0, A_MAG, B_MAG = 0.3, 160e3, 7.5, 8e-3, 14.9e-6, 5.5e-5
ACT = SoftLandingActuator()


def si_acceleration(x, v, i, errors=(0.0, 0.0, 0.0)):
    """m x'' = k_t (x0_t - x) - eta_t x' - a i^2 / (2 (b + x)^2), m/s^2, with the plant's
    stiffness, damping and preload k_t x0_t off by the relative ``errors``."""
    k_t, eta_t, preload_t = K * (1 + errors[0]), ETA * (1 + errors[1]), K * X0 * (1 + errors[2])
    return (preload_t - k_t * x - eta_t * v - A_MAG * i**2 / (2 * (B_MAG + x) ** 2)) / M


def test_hand_computed_point():
    """x = 2 mm, x' = 1 m/s, i = 20 A: magnetic force 14.9e-6 * 400 / (2 * 2.055e-3^2) = 705.66 N;
    spring 160e3 * 6e-3 = 960 N; damping 7.5 N; x'' = (960 - 7.5 - 705.66) / 0.3 = 822.8 m/s^2."""
    assert ACT.magnetic_force(2e-3, 20.0) == pytest.approx(705.66, abs=0.01)
    assert ACT.acceleration(2e-3, 1.0, 20.0) == pytest.approx(822.8, abs=0.05)
    # Class form in mm and ms: x'' = b + A i^2 (mm/ms^2 = 1e3 m/s^2).
    b, A, Q = ACT.evaluate(np.array([2.0, 1.0]))
    assert b[0] + A[0, 0] * 400.0 == pytest.approx(0.8228, abs=5e-5)
    assert Q.shape == (3,)


@pytest.mark.parametrize("x, v, i", [(0.5e-3, -2.0, 3.0), (4e-3, 0.3, 30.0), (7.9e-3, 1.5, 50.0)])
def test_class_form_matches_the_mechanical_equation_with_uncertain_terms(x, v, i):
    errors = np.array([0.25, -0.5, 0.1])
    b, A, Q = ACT.evaluate(np.array([x * 1e3, v]))
    acc_mm_ms2 = b[0] + A[0, 0] * i**2 + errors @ Q
    assert acc_mm_ms2 * 1e3 == pytest.approx(si_acceleration(x, v, i, errors), rel=1e-12)
    # Each column of E moves the acceleration by its own term: Q is not degenerate.
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1.0
        assert abs(si_acceleration(x, v, i, e) - si_acceleration(x, v, i)) > 1e-3


def test_magnetic_force_is_the_coenergy_gradient_and_the_holding_current_balances_the_spring():
    """F = -dW'/dx with the co-energy W' = L(x) i^2 / 2, L = a / (b + x) (it pulls towards x = 0)."""
    def coenergy(x, i):
        return 0.5 * A_MAG / (B_MAG + x) * i**2

    for x, i in [(1e-4, 2.0), (3e-3, 25.0), (6e-3, 40.0)]:
        h = 1e-8
        dW = (coenergy(x + h, i) - coenergy(x - h, i)) / (2 * h)
        assert ACT.magnetic_force(x, i) == pytest.approx(-dW, rel=1e-6)
        i_hold = ACT.holding_current(x)
        assert ACT.magnetic_force(x, i_hold) == pytest.approx(K * (X0 - x), rel=1e-12)
        assert abs(ACT.acceleration(x, 0.0, i_hold)) < 1e-9
    assert ACT.holding_current(0.0) == pytest.approx(0.7209, abs=1e-4)  # 0.72 A at contact


def test_uncontrolled_armature_loses_spring_energy_to_the_damper():
    """i = 0: d/dt (m v^2 / 2 + k (x - x0)^2 / 2) = -eta v^2, through the class form (mm, ms)."""
    def f(t, s):
        b, _, _ = ACT.evaluate(s[:2])
        return [s[1], b[0], ETA * s[1] ** 2 * 1e-3]  # dissipated power eta v^2 (W), times 1e-3 s/ms

    sol = scipy.integrate.solve_ivp(f, (0.0, 20.0), [1.0, 0.0, 0.0], method="Radau", rtol=1e-11, atol=1e-12)
    assert sol.success

    def energy(s):  # J = kg m^2/s^2 = kg mm^2/ms^2
        return 0.5 * M * s[1] ** 2 + 0.5 * K * 1e-6 * (s[0] - X0 * 1e3) ** 2

    e0, e1, lost = energy(sol.y[:, 0]), energy(sol.y[:, -1]), sol.y[2, -1]
    assert lost > 0.05 * e0  # it really oscillated and damped
    assert e1 == pytest.approx(e0 - lost, rel=1e-8)


def make_simulator(cfg):
    return TrialSimulator(cfg["system"](**cfg["system_kwargs"]), ISSDesign((2,), cfg["gains"]),
                          preset_reference(cfg), cfg["cost_weight"], cfg["t_final"])


def si_model(errors_true):
    """(b, A, Q) from the SI equations converted to mm and ms, for the independent closed loop."""
    def model(xi, t):
        x, v = xi[0] * 1e-3, xi[1]
        b = si_acceleration(x, v, 0.0) * 1e-3
        A = -A_MAG / (2 * M * (B_MAG + x) ** 2) * 1e-3
        Q = np.array([-K * x / M, -ETA * v / M, K * X0 / M]) * 1e-3
        return np.array([b]), np.array([[A]]), Q
    return model


@pytest.mark.parametrize("uncertain, theta", [
    (("stiffness", "preload"), [0.0, 0.0]),
    (("stiffness", "preload"), [-0.3, 0.3]),
    (("stiffness", "damping", "preload"), [0.1, 0.3, -0.25]),
])
def test_cost_matches_an_independent_closed_loop_by_radau(uncertain, theta):
    cfg = actuator_defaults(uncertain)
    true_E = np.tensordot(cfg["true_theta"], cfg["basis"], 1)
    E_hat = np.tensordot(np.asarray(theta), cfg["basis"], 1)
    J = make_simulator(cfg).run(true_E, E_hat).J
    xi0 = [preset_reference(cfg).coeffs[0, 0], 0.0]
    J_ref = radau_cost(si_model(true_E), (2,), cfg["gains"], preset_reference(cfg).coeffs, cfg["cost_weight"],
                       true_E, E_hat, cfg["t_final"], xi0)
    assert J_ref > 1e-2
    assert J == pytest.approx(J_ref, rel=1e-6)


def test_recommended_problem_is_well_posed_and_the_magnet_only_pulls():
    """On a grid of the box: every trial bounded, J finite, zero only at the truth, the squared
    current u = i^2 positive throughout; J(0) of order 1; the Hessian at the truth well conditioned."""
    cfg = actuator_defaults()
    sim = make_simulator(cfg)
    basis, truth = cfg["basis"], cfg["true_theta"]
    true_E = np.tensordot(truth, basis, 1)
    grid = np.linspace(cfg["low"][0], cfg["high"][0], 7)
    u_min, J = np.inf, []
    for a in grid:
        for c in grid:
            res = sim.run(true_E, np.tensordot(np.array([a, c]), basis, 1), record=True)
            assert res.status == "ok" and np.isfinite(res.J) and res.max_abs_z.max() < 1.0  # mm, mm/ms
            u_min = min(u_min, res.trajectory.u.min())
            if np.hypot(a - truth[0], c - truth[1]) > 1e-9:  # the grid holds the truth
                J.append(res.J)
    assert u_min > 0.0
    assert len(J) == 48 and min(J) > 1e-6 and sim.run(true_E, true_E).J < 1e-12
    assert 0.3 < sim.run(true_E, np.zeros((1, 3))).J < 3.0
    h = 0.01
    eig = np.linalg.eigvalsh(central_hessian(lambda th: sim.run(true_E, np.tensordot(th, basis, 1)).J, truth, h))
    assert eig.min() > 0.1 and eig.max() / eig.min() < 100


def test_iss_inequality_along_a_trajectory():
    """dV/dt <= -||z||^2 + ||E - E_hat||^2 / 2 with V = z^T P z (the paper's Theorem), p = 3 > m = 1."""
    cfg = actuator_defaults(("stiffness", "damping", "preload"))
    true_E = np.tensordot(cfg["true_theta"], cfg["basis"], 1)
    assert_iss_inequality(make_simulator(cfg), true_E, np.zeros_like(true_E))


def test_invalid_configuration_is_rejected():
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="eta"):
            SoftLandingActuator(eta=bad)
    for bad in ((), ("stiffness", "stiffness"), ("mass",)):
        with pytest.raises(ValueError, match="uncertain"):
            actuator_defaults(bad)
