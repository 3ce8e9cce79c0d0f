"""E of shape m x p (Q(xi, t) in R^p, p != m): several uncertainties acting on one output.

The paper writes E as m x m, but its Theorem needs only ||E - E_hat|| and ||Q||; these tests
check the controller and the simulator with p > m against the generic law written out in numpy
and solved by scipy's Radau, and the ISS inequality along a trajectory.
"""

import math

import numba
import numpy as np
import pytest
import scipy.integrate

from iac_gym.control import ISSDesign
from iac_gym.reference import PolynomialReference, quintic_coefficients
from iac_gym.simulate import TrialSimulator
from iac_gym.systems import ControlAffineSystem


@numba.njit
def oscillator_affine_terms(xi, t, p, b, A, Q):
    """y'' = -k y - c y' + u / mass + e1 y + e2 y' + e3 sin(y): three uncertainties on one output."""
    y, yd = xi[0], xi[1]
    b[0] = -p[0] * y - p[1] * yd
    A[0, 0] = 1.0 / p[2]
    Q[0] = y
    Q[1] = yd
    Q[2] = math.sin(y)


class Oscillator(ControlAffineSystem):
    relative_degrees = (2,)
    regressor_dim = 3
    affine_terms = oscillator_affine_terms

    def __init__(self):
        self.params = np.array([4.0, 0.5, 2.0])


E_TRUE = np.array([[1.5, -0.8, 2.0]])
GAINS = [(10.0, 5.0)]
REF = quintic_coefficients(0.0, 1.0, 2.0)[None, :]
W = np.diag([100.0, 10.0])


def make_sim():
    return TrialSimulator(Oscillator(), ISSDesign((2,), GAINS), PolynomialReference(REF), W, 2.0)


def generic_closed_loop(E_hat):
    """Eqs. (norm), (feedback), (case3) for this system in numpy, in the state (y, y', J)."""
    P = ISSDesign((2,), GAINS).P
    ref = PolynomialReference(REF)
    k, c, mass = 4.0, 0.5, 2.0

    def f(t, x):
        y, yd = x[0], x[1]
        r = [ref.evaluate(np.array([t]), d)[0, 0] for d in range(3)]
        z = np.array([y - r[0], yd - r[1]])
        Q = np.array([y, yd, math.sin(y)])
        b = -k * y - c * yd
        v = r[2] - GAINS[0][0] * z[0] - GAINS[0][1] * z[1]
        u = mass * (v - b) - mass * ((P @ z)[1] * (Q @ Q) + E_hat @ Q)
        acc = b + u / mass + E_TRUE @ Q
        return np.array([yd, acc[0], z @ W @ z])

    return f


def test_rectangular_E_is_validated_by_shape():
    sim = make_sim()
    with pytest.raises(ValueError, match=r"E_hat must have shape \(1, 3\)"):
        sim.run(E_TRUE, np.zeros((1, 1)))
    with pytest.raises(ValueError, match=r"E_hats must have shape \(B, 1, 3\)"):
        sim.run_batch(E_TRUE, np.zeros((2, 1, 1)))
    assert Oscillator().n_regressors == 3 and Oscillator().evaluate(np.zeros(2))[2].shape == (3,)


@pytest.mark.parametrize("E_hat", [np.zeros((1, 3)), np.array([[1.0, 0.0, 2.5]]), np.array([[-1.0, 1.0, 0.0]])])
def test_cost_matches_radau_of_generic_law(E_hat):
    res = make_sim().run(E_TRUE, E_hat)
    sol = scipy.integrate.solve_ivp(generic_closed_loop(E_hat[0]), (0, 2.0), np.zeros(3), method="Radau",
                                    rtol=1e-10, atol=1e-12)
    assert res.status == "ok" and res.J > 1e-5
    assert res.J == pytest.approx(sol.y[2, -1], rel=1e-6)


def test_batch_equals_single_trials_bitwise():
    sim = make_sim()
    E_hats = np.array([[[0.0, 0.0, 0.0]], [[1.0, -0.5, 2.0]], [[1.5, -0.8, 2.0]]])
    batch = sim.run_batch(E_TRUE, E_hats)
    for k, E_hat in enumerate(E_hats):
        assert batch.J[k] == sim.run(E_TRUE, E_hat).J


def test_exact_estimate_keeps_the_error_at_zero():
    res = make_sim().run(E_TRUE, E_TRUE)
    # Only round-off moves z (A^-1 (A v) != v in floating point): about 1e-17 here.
    assert res.status == "ok" and np.all(res.max_abs_z < 1e-14) and res.J < 1e-28


def test_iss_inequality_along_a_trajectory():
    """2 z^T P z' <= -|z|^2 + ||E - E_hat||^2 / 2 (the paper's Theorem), with a p = 3 regressor."""
    sim = make_sim()
    E_hat = np.array([[0.0, 0.5, -1.0]])
    res = sim.run(E_TRUE, E_hat, record=True)
    P = sim.design.P
    e_sq = float(np.sum((E_TRUE - E_hat) ** 2))
    worst = -np.inf
    for t, z in zip(res.trajectory.t, res.trajectory.z):
        dz, _, _ = sim.error_derivative(t, z, E_TRUE, E_hat)
        worst = max(worst, 2 * z @ P @ dz - (-z @ z + 0.5 * e_sq))
        assert 2 * z @ P @ dz <= -z @ z + 0.5 * e_sq + 1e-12
    assert worst > -0.5 * e_sq  # the inequality is exercised, not trivially slack everywhere
