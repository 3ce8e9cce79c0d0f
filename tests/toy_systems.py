"""Small systems of the paper's class for the tests.

``ToySystem`` (with ``E_TRUE``, ``GAINS``, ``REF``, ``W`` and ``make_sim``): two outputs with
relative degrees (1, 2) and a full 2x2 uncertainty E, the second system the controller and the
simulator serve unchanged.

The scalar systems below it have a closed loop known in closed form (for the integrator's unit
tests).

Both have one output of relative degree 1, b = 0 and A = 1, and are run with the zero
reference, so xi = z and the ISS closed loop is exactly

    z' = -K z - P z ||Q||^2 + (E - E_hat) Q(z, t),   P = 1 / (2 K).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from iac_gym.control import ISSDesign
from iac_gym.reference import PolynomialReference, quintic_coefficients
from iac_gym.simulate import TrialSimulator
from iac_gym.systems import ControlAffineSystem


@numba.njit
def toy_affine_terms(xi, t, p, b, A, Q):
    y1, y2, y2d = xi[0], xi[1], xi[2]
    b[0] = -p[0] * y1 + math.sin(y2)
    b[1] = -0.5 * y2d - math.sin(y2)
    A[0, 0] = 2.0 + math.cos(y1)
    A[0, 1] = 0.3
    A[1, 0] = 0.1
    A[1, 1] = 1.5
    Q[0] = math.cos(y2) + 1.5
    Q[1] = math.sin(y1) * math.cos(t)


class ToySystem(ControlAffineSystem):
    """Two outputs with relative degrees (1, 2) and a full 2x2 uncertainty E."""

    relative_degrees = (1, 2)
    affine_terms = toy_affine_terms

    def __init__(self):
        self.params = np.array([1.0])


E_TRUE = np.array([[0.4, -0.2], [0.1, 0.3]])
GAINS = [(3.0,), (4.0, 4.0)]
REF = np.stack([np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0]), quintic_coefficients(0.0, 1.0, 2.0)])
W = np.diag([10.0, 10.0, 1.0])


def make_sim():
    return TrialSimulator(ToySystem(), ISSDesign((1, 2), GAINS), PolynomialReference(REF), W, 2.0)


def toy_spec(**changes):
    """An ``ISSBanditSpec`` of ``ToySystem`` with all four entries of E unknown, in [-1, 1]^4."""
    from iac_gym.envs import ISSBanditSpec, entry_basis

    kwargs = dict(system=ToySystem(), basis=entry_basis((2, 2), [(0, 0), (0, 1), (1, 0), (1, 1)]), low=-np.ones(4),
                  high=np.ones(4), true_theta=E_TRUE.ravel(), reference=PolynomialReference(REF), gains=GAINS,
                  cost_weight=W, t_final=2.0, output_names=("y1", "y2"), output_units=("m", "rad"))
    kwargs.update(changes)
    return ISSBanditSpec(**kwargs)



@numba.njit
def bernoulli_terms(xi, t, p, b, A, Q):
    b[0] = 0.0
    A[0, 0] = 1.0
    Q[0] = xi[0]


class Bernoulli(ControlAffineSystem):
    """Q = z: z' = a z - P z^3 with a = (E - E_hat) - K, a Bernoulli equation (smooth, non-stiff).

    With u = z^2: u' = 2 a u - 2 P u^2, so u(t) = a u0 e^{2at} / (a + P u0 (e^{2at} - 1)) and
    int_0^t u = ln(1 + P u0 (e^{2at} - 1) / a) / (2 P).
    """

    relative_degrees = (1,)
    affine_terms = bernoulli_terms
    params = np.zeros(1)


def bernoulli_solution(t: float, z0: float, a: float, P: float, w: float) -> tuple[float, float]:
    """(z(t), J(t) = w int_0^t z^2) of z' = a z - P z^3, z(0) = z0 (closed form, a != 0)."""
    u0, e = z0 * z0, math.exp(2.0 * a * t)
    z = math.copysign(math.sqrt(a * u0 * e / (a + P * u0 * (e - 1.0))), z0)
    return z, w * math.log1p(P * u0 * math.expm1(2.0 * a * t) / a) / (2.0 * P)


@numba.njit
def prothero_robinson_terms(xi, t, p, b, A, Q):
    # ||Q||^2 = 2 at every (xi, t), and E Q = (Lambda, 0) Q = cos t + Lambda sin t.
    if xi[0] > p[1]:
        raise ValueError("model failure requested by the test")
    b[0] = 0.0
    A[0, 0] = 1.0
    Q[0] = (math.cos(t) + p[0] * math.sin(t)) / p[0]
    Q[1] = math.sqrt(2.0 - Q[0] * Q[0])


class ProtheroRobinson(ControlAffineSystem):
    """z' = -Lambda (z - sin t) + cos t with Lambda = K + 2 P = K + 1 / K, E = (Lambda, 0), E_hat = 0.

    Prothero and Robinson's test problem y' = lambda (y - phi) + phi' with phi = sin, lambda =
    -Lambda; from z(0) = 0 the solution is z = sin t. ``fail_above``: affine_terms raises where
    z exceeds it (to test how a model's exception ends a trial).
    """

    relative_degrees = (1,)
    affine_terms = prothero_robinson_terms
    regressor_dim = 2

    def __init__(self, K: float, fail_above: float = math.inf):
        self.Lambda = K + 1.0 / K
        self.params = np.array([self.Lambda, fail_above])


def scalar_simulator(system: ControlAffineSystem, K: float, t_final: float, w: float = 1.0, **kwargs) -> TrialSimulator:
    """A TrialSimulator of a scalar toy system with gain K (1/s), zero reference and weight w."""
    return TrialSimulator(system, ISSDesign((1,), [(K,)]), PolynomialReference([[0.0]]), np.array([[w]]), t_final,
                          **kwargs)


@numba.njit
def excitation_terms(xi, t, p, b, A, Q):
    b[0] = -p[0] * xi[0]
    A[0, 0] = 1.0
    Q[0] = 1.0
    Q[1] = p[1] + p[2] * math.sin(p[3] * t)


class Excitation(ControlAffineSystem):
    """y' = -a y + u + E Q with E = (theta_1, theta_2) and Q = (1, c + s sin(omega t)): a
    persistently exciting regressor when s != 0, the constant (1, c) (one direction only) when s = 0.
    """

    relative_degrees = (1,)
    affine_terms = excitation_terms
    regressor_dim = 2

    def __init__(self, a: float = 1.0, c: float = 0.0, s: float = 1.0, omega: float = 2.0):
        self.params = np.array([a, c, s, omega])
