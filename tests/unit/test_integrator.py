"""Unit tests of the trial's integrator: Rodas4's coefficients, its observed order, its stiff
accuracy, and the closed-loop Jacobian it uses.

The order conditions are those of Hairer and Wanner, Solving ODEs II, Sec. IV.7 (Table 7.1), for
a Rosenbrock method in its original form k_i = h f(y0 + sum_j alpha_ij k_j) + h J sum_j gamma_ij k_j,
y1 = y0 + sum_j b_j k_j. The kernel stores the transformed form (their eq. (7.25)); the test
undoes the transformation here, with its own numpy code:
Gamma^-1 = I / gamma - C, alpha = a Gamma, b = m Gamma (m the weights of the u_j).
"""

import math

import numpy as np
import pytest
from toy_systems import Bernoulli, ProtheroRobinson, bernoulli_solution, scalar_simulator

from iac_gym.engine.layout import RODAS4


def original_form(weights: np.ndarray):
    """(alpha, Gamma, b) of the stored Rodas4 tableau, with the solution's weights on u_j."""
    S = RODAS4.c.shape[0]
    a = np.zeros((S, S))
    C = np.zeros((S, S))
    a[:, :S - 1] = RODAS4.a
    C[:, :S - 1] = RODAS4.C
    Gamma = np.linalg.inv(np.eye(S) / RODAS4.gamma - C)
    return a @ Gamma, Gamma, weights @ Gamma


def order_conditions(alpha: np.ndarray, Gamma: np.ndarray, b: np.ndarray, gamma: float) -> dict[str, float]:
    """Residuals Phi(t) - 1/gamma(t) of the trees up to order 4.

    A vertex with one child multiplies by beta = alpha + Gamma (the Jacobian's term), a vertex
    with several children by alpha; with the diagonal gamma kept in beta these are the table's
    conditions (e.g. order 2: sum b_j beta'_j = 1/2 - gamma with beta' the strict part).
    """
    one = np.ones(len(b))
    beta = alpha + Gamma
    c = alpha @ one
    return {
        "1: tau": b @ one - 1.0,
        "2: [tau]": b @ beta @ one - 1.0 / 2,
        "3: [tau, tau]": b @ c**2 - 1.0 / 3,
        "3: [[tau]]": b @ beta @ beta @ one - 1.0 / 6,
        "4: [tau, tau, tau]": b @ c**3 - 1.0 / 4,
        "4: [tau, [tau]]": b @ (c * (alpha @ beta @ one)) - 1.0 / 8,
        "4: [[tau, tau]]": b @ beta @ c**2 - 1.0 / 12,
        "4: [[[tau]]]": b @ beta @ beta @ beta @ one - 1.0 / 24,
    }


MAIN = np.append(RODAS4.a[-1], 1.0)  # y1 = y0 + sum_{j<6} a_6j u_j + u_6 (stiffly accurate)
EMBEDDED = np.append(RODAS4.a[-1], 0.0)  # y1 - u_6: the error estimate is u_6


def test_rodas4_satisfies_the_order_conditions_up_to_order_4():
    alpha, Gamma, b = original_form(MAIN)
    residuals = order_conditions(alpha, Gamma, b, RODAS4.gamma)
    assert max(abs(r) for r in residuals.values()) < 1e-12, residuals


def test_the_embedded_method_has_order_3_not_4():
    alpha, Gamma, b = original_form(EMBEDDED)
    residuals = order_conditions(alpha, Gamma, b, RODAS4.gamma)
    assert max(abs(v) for k, v in residuals.items() if k[0] in "123") < 1e-12, residuals
    assert max(abs(v) for k, v in residuals.items() if k[0] == "4") > 1e-3, residuals


def test_stored_nodes_and_f_t_coefficients_match_the_tableau():
    """The non-autonomous terms: c_i = sum_j alpha_ij and d_i = sum_j gamma_ij (HW (7.4'))."""
    alpha, Gamma, _ = original_form(MAIN)
    np.testing.assert_allclose(alpha.sum(axis=1), RODAS4.c, atol=1e-12)
    np.testing.assert_allclose(Gamma.sum(axis=1), RODAS4.d, atol=1e-12)


def test_rodas4_is_l_stable():
    """R(z) = 1 + z b^T (I - z beta)^-1 1: R(inf) = 0 and |R| <= 1 on the imaginary axis."""
    alpha, Gamma, b = original_form(MAIN)
    beta = alpha + Gamma
    one = np.ones(len(b))
    assert abs(1.0 - b @ np.linalg.solve(beta, one)) < 1e-12
    for y in np.logspace(-3, 6, 400):
        R = 1.0 + 1j * y * b @ np.linalg.solve(np.eye(len(b)) - 1j * y * beta, one)
        assert abs(R) <= 1.0 + 1e-12, (y, abs(R))


def test_observed_order_is_4_on_a_smooth_problem():
    """Fixed steps h = 2^-4 .. 2^-8 (tolerances so loose that every step is accepted at max_step)
    on the Bernoulli closed loop z' = a z - P z^3 against its closed form."""
    K, dE, z0, t_final = 1.0, 0.5, 0.8, 2.0
    z_exact, J_exact = bernoulli_solution(t_final, z0, dE - K, 1.0 / (2.0 * K), 1.0)
    hs, errors = [], []
    for k in range(4, 9):
        h = 2.0**-k
        sim = scalar_simulator(Bernoulli(), K, t_final, xi0=[z0], rtol=1e10, atol=1e10, first_step=h, max_step=h)
        res = sim.run(np.array([[dE]]), np.zeros((1, 1)))
        assert res.status == "ok" and res.n_steps == round(t_final / h)
        hs.append(h)
        errors.append((abs(res.final_z[0] - z_exact), abs(res.J - J_exact)))
    orders = np.polyfit(np.log(hs), np.log(np.array(errors)), 1)[0]
    assert np.all((3.8 < orders) & (orders < 4.6)), orders


@pytest.mark.parametrize("tol", [1e-4, 1e-6, 1e-8])
def test_prothero_robinson_stays_accurate_with_few_steps(tol):
    """lambda = -1e6: explicit methods would need about 1e6 steps over 2 s; the error stays O(tol)."""
    system = ProtheroRobinson(K=1e6)
    sim = scalar_simulator(system, 1e6, 2.0, rtol=tol, atol=tol)
    res = sim.run(np.array([[system.Lambda, 0.0]]), np.zeros((1, 2)), record=True)
    assert res.status == "ok" and res.n_steps <= 200
    z = res.trajectory.z[:, 0]
    assert np.max(np.abs(z - np.sin(res.trajectory.t))) <= tol
    assert abs(res.J - (1.0 - math.sin(4.0) / 4.0)) <= 10 * tol  # int_0^2 sin^2


def central_differences(sim, t, z, true_E, E_hat, step=1e-6):
    """d[z', J']/d[z, J] and d/dt by central differences of the compiled vector field."""
    n = z.size

    def f(zz, tt):
        return np.append(sim.error_derivative(tt, zz, true_E, E_hat)[0], zz @ sim.cost_weight @ zz)

    jac = np.zeros((n + 1, n + 1))  # the J column stays 0: nothing depends on J
    for k in range(n):
        e = np.zeros(n)
        e[k] = step * max(1.0, abs(z[k]))
        jac[:, k] = (f(z + e, t) - f(z - e, t)) / (2 * e[k])
    return jac, (f(z, t + step) - f(z, t - step)) / (2 * step)


def second_system():
    import toy_systems as t2

    return t2.make_sim(), t2.E_TRUE


def two_link():
    from iac_gym.envs import TwoLinkISSEnv

    env = TwoLinkISSEnv()
    return env.core.simulator, env.iss_spec.E(env.true_theta)


@pytest.mark.slow
@pytest.mark.parametrize("make", [two_link, second_system])
def test_closed_loop_jacobian_matches_finite_differences(make):
    sim, true_E = make()
    m, n, p = sim.system.n_outputs, sim.system.n_states, sim.system.n_regressors
    rng = np.random.default_rng(1)
    for _ in range(8):
        t, z, E_hat = rng.uniform(0.0, 2.0), rng.normal(0.0, 0.2, n), rng.uniform(-1.0, 1.0, (m, p))
        jac, f_t = sim.error_jacobian(t, z, true_E, E_hat)
        jac_fd, f_t_fd = central_differences(sim, t, z, true_E, E_hat)
        assert np.abs(jac - jac_fd).max() <= 1e-6 * np.abs(jac_fd).max(), (t, z, jac - jac_fd)
        assert np.abs(f_t - f_t_fd).max() <= 1e-6 * max(1.0, np.abs(f_t_fd).max()), (t, z, f_t - f_t_fd)
