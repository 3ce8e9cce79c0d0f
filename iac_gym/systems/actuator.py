"""Electromagnetic "soft-landing" actuator: an armature on a spring and damper pulled by a magnet.

Model (K. S. Peterson and A. G. Stefanopoulou, "Extremum seeking control for soft landing of
an electromechanical valve actuator", Automatica, 2004; used by M. Benosman and G. M. Atinc,
"Nonlinear adaptive control for electromagnetic actuators", IET Control Theory &
Applications, 2015, also MERL technical report TR2015-024, January 2015, in its model section,
and by their 2013 ECC/ACC papers; the equation numbers could not be checked, see "Parameter
values"):

    m x'' = k (x0 - x) - eta x' - a i^2 / (2 (b + x)^2),                          (mechanical)
    V = R i + a / (b + x) i' - a i x' / (b + x)^2,                                 (electrical)

with ``x`` the armature position (the air gap; ``x = 0`` is contact with the magnet's face),
``m`` the armature mass, ``k`` the spring stiffness, ``x0`` the spring's rest position,
``eta`` the damping coefficient, ``a``, ``b`` the constants of the magnetic force (inductance
``L(x) = a / (b + x)``), ``i`` the coil current, ``R`` the coil resistance and ``V`` the
voltage.

**Input and relative degree.** With the voltage as input, ``x`` has relative degree 3 and the
mechanical parameters enter the jerk through the flux ``lambda = sqrt(2 a F)``, i.e.
nonlinearly and multiplying ``V``: that is outside the class ``y^(r) = b + A u + E Q``. This
module therefore uses the mechanical equation with a current-driven coil (the electrical
equation replaced by an ideal current source), and takes the squared current ``u = i^2`` (A^2)
as the input, in which the model is affine: relative degree 2, ``xi = [x, x']``,

    x'' = (k/m) (x0 - x) - (eta/m) x' - a / (2 m (b + x)^2) u + E Q(xi),
    b(xi) = (k/m) (x0 - x) - (eta/m) x',   A(xi) = -a / (2 m (b + x)^2)   (never zero).

A physical current needs ``u >= 0``, i.e. a magnet that pulls; the model does not enforce it.
The recommended reference and parameter box keep the controller's ``u`` positive (checked in
the tests on a grid of the box).

**Uncertainty (p = 3 regressors, one output).** The plant's spring stiffness, damping and
spring preload force ``k x0`` differ from the nominal ones by the relative errors
``E = [dk/k, deta/eta, d(k x0)/(k x0)]``, which enter the same acceleration linearly and exactly:
``E Q`` with ``Q = [-(k/m) x, -(eta/m) x', (k/m) x0]``. At every instant the three terms are one
number (linearly dependent: the paper's Remark 1, Benosman and Atinc's case where model-based
estimators fail); only their time courses over a trial differ.

**Units.** Position in mm, time in ms (velocity mm/ms = m/s, acceleration mm/ms^2 = 1e3 m/s^2),
``u`` in A^2. The ISS law's robust term ``Bt^T P z ||Q||^2`` is not invariant under a change
of units; in mm and ms all quantities of a millisecond stroke are of order one (the paper's
gains 10 and 5 are then 10 ms^-2 and 5 ms^-1). The constructor takes SI values.

**Parameter values.** The search available to this project retrieved only the title page and
abstract of TR2015-024, not its model section or parameter table, nor the other papers' text.
The equations above are the standard form of this model (its magnetic force is the
co-energy gradient of the inductance ``a / (b + x)``, checked in the tests); the defaults are
the values of Benosman and Atinc's simulations as recalled, NOT verified against the text:
``m = 0.3 kg``, ``k = 160 N/mm``, ``eta = 7.5 kg/s``, ``x0 = 8 mm``, ``a = 14.9e-6 N m^2/A^2``, ``b = 5.5e-5 m`` (and
``R = 6 Ohm``, unused here). They are physically consistent for an automotive valve actuator:
an 8 mm stroke, a spring/mass frequency of 116 Hz (a 4 ms transition), and a holding current of
0.72 A at contact (where the spring pulls 1280 N) and 38 A at mid-stroke.
"""

from __future__ import annotations

import math

import numpy as np

from ..engine.cache import jit
from ..validate import check_positive_finite
from .base import ControlAffineSystem

# Index of each constant (mm, ms units) in the params array handed to the compiled code.
_K_M, _ETA_M, _X0, _A_2M, _B = range(5)


@jit(error_model="numpy")
def actuator_affine_terms(xi, t, p, b, A, Q):
    """b, A, Q of the actuator at xi = [x (mm), x' (mm/ms)] (see module docstring)."""
    x, xd = xi[0], xi[1]
    spring = p[_K_M] * (p[_X0] - x)
    damping = p[_ETA_M] * xd
    b[0] = spring - damping
    gap = p[_B] + x
    A[0, 0] = -p[_A_2M] / (gap * gap)
    Q[0] = -p[_K_M] * x
    Q[1] = -damping
    Q[2] = p[_K_M] * p[_X0]


class SoftLandingActuator(ControlAffineSystem):
    """Current-driven electromagnetic actuator (armature, spring, damper, magnet), SI arguments.

    Args:
        m: armature mass, kg.
        k: spring stiffness, N/m.
        eta: damping coefficient, kg/s (N s/m).
        x0: spring rest position, m.
        a: magnetic force constant, N m^2/A^2 (force ``a i^2 / (2 (b + x)^2)``).
        b: magnetic force offset, m.
    """

    relative_degrees = (2,)
    regressor_dim = 3
    affine_terms = actuator_affine_terms

    def __init__(self, m: float = 0.3, k: float = 160e3, eta: float = 7.5, x0: float = 8e-3,
                 a: float = 14.9e-6, b: float = 5.5e-5):
        for name, value in dict(m=m, k=k, eta=eta, x0=x0, a=a, b=b).items():
            setattr(self, name, check_positive_finite(name, value))
        # mm/ms units: k/m in 1/ms^2, eta/m in 1/ms, x0 and b in mm, a/(2m) in mm^3/(ms^2 A^2).
        self.params = np.array([self.k / self.m * 1e-6, self.eta / self.m * 1e-3, self.x0 * 1e3,
                                self.a / (2 * self.m) * 1e3, self.b * 1e3])

    def magnetic_force(self, x: float, current: float) -> float:
        """Magnetic force pulling the armature towards x = 0, N (x in m, current in A)."""
        return self.a * current**2 / (2.0 * (self.b + x) ** 2)

    def acceleration(self, x: float, x_dot: float, current: float) -> float:
        """Nominal armature acceleration from the mechanical equation, m/s^2 (SI arguments)."""
        return (self.k * (self.x0 - x) - self.eta * x_dot - self.magnetic_force(x, current)) / self.m

    def holding_current(self, x: float) -> float:
        """Current that holds the armature at rest at x (m), A (zero beyond the rest position)."""
        return math.sqrt(max(self.k * (self.x0 - x), 0.0) * 2.0 * (self.b + x) ** 2 / self.a)


UNCERTAIN_TERMS = ("stiffness", "damping", "preload")  # the columns of E, in Q's order
_TRUE_ERRORS = dict(stiffness=0.2, damping=-0.2, preload=-0.1)


def actuator_defaults(uncertain: tuple[str, ...] = ("stiffness", "preload")) -> dict:
    """Recommended configuration of the actuator's learning problem (fresh arrays each call).

    ``theta`` holds the relative errors of the ``uncertain`` terms (columns of E; the others are
    known, their true error is zero); ``E_hat = sum_k theta_k basis[k]``, basis (d, 1, 3).

    Choices (measured; see the tests): a soft-landing stroke, the rest-to-rest quintic from
    ``x = 4 mm`` to ``0.5 mm`` in 4 ms (the spring/mass time scale); the paper's gains in ms
    units (``Kp = 10 ms^-2``, ``Kd = 5 ms^-1``); ``W = diag(100, 10)`` on the position (mm) and
    velocity (mm/ms) errors, so that ``J(theta = 0)`` is about 1.2; the box ``[-0.3, 0.3]^d``
    (errors up to 30% of each nominal term) and the truth ``stiffness +20%, preload -10%``
    (``damping -20%`` when uncertain). The box is where the controller's squared current stays
    positive (a magnet can only pull): on a 9 x 9 grid of the default box ``u >= 18 A^2``;
    with a box of +-0.4 some estimates make the controller push (``u < 0``), and a start at
    5 mm or more does too. The default estimates stiffness and preload (d = 2): J's Hessian at
    the truth then has condition number about 60. The damping regressor ``(eta/m) x'`` is
    about 40 times smaller than the spring's terms along the stroke, so with
    ``"damping"`` uncertain J is nearly flat along it (condition number about 1.6e5):
    available, not recommended. Figures: ``python benchmarks/system_configs.py``.
    """
    if (not isinstance(uncertain, (tuple, list)) or not uncertain or len(set(map(str, uncertain))) != len(uncertain)
            or any(u not in UNCERTAIN_TERMS for u in uncertain)):
        raise ValueError(f"uncertain must be distinct names among {UNCERTAIN_TERMS}, got {uncertain!r}")
    cols = [UNCERTAIN_TERMS.index(u) for u in uncertain]
    basis = np.zeros((len(cols), 1, 3))
    for k, c in enumerate(cols):
        basis[k, 0, c] = 1.0
    d = len(cols)
    return dict(system=SoftLandingActuator, system_kwargs={}, gains=[(10.0, 5.0)], cost_weight=np.diag([100.0, 10.0]),
                t_final=4.0, y_start=np.array([4.0]), y_final=np.array([0.5]), basis=basis, low=np.full(d, -0.3),
                high=np.full(d, 0.3), true_theta=np.array([_TRUE_ERRORS[u] for u in uncertain]))
