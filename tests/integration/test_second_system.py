"""A second system of the paper's class plugs into the same controller and simulator unchanged."""

import math

import numba
import numpy as np
import pytest
import scipy.integrate
from toy_systems import E_TRUE, GAINS, REF, W, make_sim, toy_affine_terms

from iac_gym.control import ISSDesign
from iac_gym.reference import PolynomialReference
from iac_gym.simulate import TrialSimulator
from iac_gym.systems import ControlAffineSystem


def generic_closed_loop(E_hat):
    """The paper's generic law (eqs. norm, feedback, case3) written out in numpy for this system."""
    P = ISSDesign((1, 2), GAINS).P
    ref = PolynomialReference(REF)

    def f(t, x):
        xi = x[:3]
        b, A, Q = np.zeros(2), np.zeros((2, 2)), np.zeros(2)
        toy_affine_terms(xi, t, np.array([1.0]), b, A, Q)
        r1 = [ref.evaluate(np.array([t]), d)[0] for d in range(3)]
        z = np.array([xi[0] - r1[0][0], xi[1] - r1[0][1], xi[2] - r1[1][1]])
        v = np.array([r1[1][0] - 3.0 * z[0], r1[2][1] - 4.0 * z[1] - 4.0 * z[2]])
        BtPz = np.array([(P @ z)[0], (P @ z)[2]])
        u = np.linalg.solve(A, v - b) - np.linalg.solve(A, BtPz * (Q @ Q) + E_hat @ Q)
        acc = b + A @ u + E_TRUE @ Q
        return np.array([acc[0], xi[2], acc[1], z @ W @ z])

    return f


def test_exact_estimate_tracks_perfectly():
    res = make_sim().run(E_TRUE, E_TRUE)
    assert res.status == "ok"
    assert np.all(res.max_abs_z < 1e-8) and abs(res.J) < 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("E_hat", [np.zeros((2, 2)), np.array([[-0.5, 0.5], [0.5, -0.5]])])
def test_cost_matches_radau_of_generic_law(E_hat):
    res = make_sim().run(E_TRUE, E_hat)
    sol = scipy.integrate.solve_ivp(generic_closed_loop(E_hat), (0, 2.0), np.zeros(4), method="Radau",
                                    rtol=1e-10, atol=1e-12)
    assert res.J > 1e-4
    assert res.J == pytest.approx(sol.y[3, -1], rel=1e-6)


def test_iss_inequality_holds_for_second_system():
    sim = make_sim()
    E_hat = np.zeros((2, 2))
    res = sim.run(E_TRUE, E_hat, record=True)
    P = sim.design.P
    e_sq = float(np.sum((E_TRUE - E_hat) ** 2))
    for t, z in zip(res.trajectory.t, res.trajectory.z):
        dz, _, _ = sim.error_derivative(t, z, E_TRUE, E_hat)
        assert 2 * z @ P @ dz <= -z @ z + 0.5 * e_sq + 1e-12


@numba.njit
def cliff_affine_terms(xi, t, p, b, A, Q):
    b[0] = 0.0
    A[0, 0] = 1.0
    Q[0] = math.sqrt(1.0 - xi[0] * xi[0])  # NaN beyond |y| = 1: the model has no solution there


class Cliff(ControlAffineSystem):
    relative_degrees = (1,)
    affine_terms = cliff_affine_terms
    params = np.zeros(1)


def test_a_model_without_solution_ends_as_diverged_instead_of_hanging():
    """The reference, 20 t (1 - t)(1 - 2 t), leaves the model's domain at t = 0.06 s (inside it at
    t = 0, 0.5 and 1 s, where the dry run tries the system): steps are rejected down to nothing."""
    sim = TrialSimulator(Cliff(), ISSDesign((1,), [(2.0,)]), PolynomialReference([[0.0, 20.0, -60.0, 40.0]]),
                         np.eye(1), 1.0)
    res = sim.run(np.array([[0.5]]), np.zeros((1, 1)))
    assert res.status == "diverged" and res.n_steps < 1000


def test_a_reference_outside_the_models_domain_is_refused_before_any_trial():
    """y_ref = 2 t reaches |y| = 2 at t_final = 1 s, where Q = sqrt(1 - y^2) has no value."""
    with pytest.raises(ValueError, match=r"affine_terms of Cliff .*t = 1 s on the reference.*math domain error"):
        TrialSimulator(Cliff(), ISSDesign((1,), [(2.0,)]), PolynomialReference([[0.0, 2.0]]), np.eye(1), 1.0)
