"""Two-link planar manipulator of the paper (Sec. "Two-link Manipulator Example").

Dynamics (eq. robot): ``H(q) q'' + C(q, q') q' + G(q) = tau``, with the additive uncertainty of
eq. (uncertain_robot): ``q'' = H^-1 tau - H^-1 (C q' + G) - E G(q)``. In the class form
``y^(r) = b + A u + E Q`` this is ``y = q``, ``r = (2, 2)``, ``xi = [q1, q1', q2, q2']``,
``b = -H^-1 (C q' + G)``, ``A = H^-1``, ``Q = -G``.

Angles in rad, angular velocities in rad/s, torques in N m.
"""

from __future__ import annotations

import math

import numpy as np

from ..engine.cache import jit
from ..validate import check_positive_finite
from .base import ControlAffineSystem, entry_basis

GRAVITY_FORMS = ("paper", "textbook")

# Index of each constant in the params array handed to the compiled code.
_M1, _M2, _L1, _L2, _LC1, _LC2, _I1, _I2, _G, _LG = range(10)


@jit(inline="always")
def _inertia(c2: float, p: np.ndarray) -> tuple[float, float, float]:
    """Entries (H11, H12, H22) of the inertia matrix (eq. robot_c) given cos(q2), kg m^2."""
    m2lc2 = p[_M2] * p[_LC2]
    h22 = m2lc2 * p[_LC2] + p[_I2]
    h12 = m2lc2 * p[_L1] * c2 + h22
    h11 = p[_M1] * p[_LC1] ** 2 + p[_I1] + p[_M2] * (p[_L1] ** 2 + p[_LC2] ** 2 + 2.0 * p[_L1] * p[_LC2] * c2) + p[_I2]
    return h11, h12, h22


@jit(inline="always")
def _coriolis_h(s2: float, p: np.ndarray) -> float:
    """The scalar h = m2 l1 lc2 sin(q2) of the Coriolis matrix given sin(q2), kg m^2."""
    return p[_M2] * p[_L1] * p[_LC2] * s2


@jit(inline="always")
def _gravity(c1: float, c12: float, p: np.ndarray) -> tuple[float, float]:
    """Gravity torques (G1, G2) of eq. (robot_g) given cos(q1), cos(q1 + q2), N m.

    p[_LG] is l2 (the paper's G1) or lc2 (the textbook's).
    """
    g = p[_G]
    g1 = (p[_M1] * p[_LC1] + p[_M2] * p[_L1]) * g * c1 + p[_M2] * g * p[_LG] * c12
    g2 = p[_M2] * p[_LC2] * g * c12
    return g1, g2


@jit(error_model="numpy")
def two_link_affine_terms(xi, t, p, b, A, Q):
    """b, A, Q of the two-link arm at xi = [q1, q1', q2, q2'] (see module docstring)."""
    q1, qd1, q2, qd2 = xi[0], xi[1], xi[2], xi[3]
    s1, c1 = math.sin(q1), math.cos(q1)
    s2, c2 = math.sin(q2), math.cos(q2)
    h11, h12, h22 = _inertia(c2, p)
    h = _coriolis_h(s2, p)
    g1, g2 = _gravity(c1, c1 * c2 - s1 * s2, p)
    # C q' with C = [[-h qd2, -h (qd1 + qd2)], [h qd1, 0]].
    cq1 = -h * qd2 * qd1 - h * (qd1 + qd2) * qd2
    cq2 = h * qd1 * qd1
    inv_det = 1.0 / (h11 * h22 - h12 * h12)
    A[0, 0] = h22 * inv_det
    A[0, 1] = -h12 * inv_det
    A[1, 0] = -h12 * inv_det
    A[1, 1] = h11 * inv_det
    r1 = cq1 + g1
    r2 = cq2 + g2
    b[0] = -(A[0, 0] * r1 + A[0, 1] * r2)
    b[1] = -(A[1, 0] * r1 + A[1, 1] * r2)
    Q[0] = -g1
    Q[1] = -g2


class TwoLinkArm(ControlAffineSystem):
    """The paper's two-link arm with its physical constants (defaults: the paper's values).

    Args:
        m1, m2: link masses, kg.
        l1, l2: link lengths, m.
        lc1, lc2: distance from each joint to its link's centre of mass, m.
        I1, I2: link moments of inertia about the centre of mass, kg m^2.
        g: gravitational acceleration, m/s^2.
        gravity: ``"paper"`` uses G1 exactly as printed (``m2 g l2 cos(q1 + q2)``), which is
            not the gradient of a potential; ``"textbook"`` uses ``lc2`` there (Spong), for
            which the uncontrolled arm conserves energy.
    """

    relative_degrees = (2, 2)
    affine_terms = two_link_affine_terms

    def __init__(self, m1: float = 10.5, m2: float = 5.5, l1: float = 1.1, l2: float = 1.1,
                 lc1: float = 0.5, lc2: float = 0.5, I1: float = 11.0 / 12.0, I2: float = 5.5 / 12.0,
                 g: float = 9.8, gravity: str = "paper"):
        values = dict(m1=m1, m2=m2, l1=l1, l2=l2, lc1=lc1, lc2=lc2, I1=I1, I2=I2, g=g)
        for name, value in values.items():
            values[name] = check_positive_finite(name, value)
        if gravity not in GRAVITY_FORMS:
            raise ValueError(f"gravity must be one of {GRAVITY_FORMS}, got {gravity!r}")
        self.m1, self.m2, self.l1, self.l2 = values["m1"], values["m2"], values["l1"], values["l2"]
        self.lc1, self.lc2, self.I1, self.I2, self.g = (values["lc1"], values["lc2"], values["I1"],
                                                        values["I2"], values["g"])
        self.gravity = gravity
        lever = self.l2 if gravity == "paper" else self.lc2
        self.params = np.array([self.m1, self.m2, self.l1, self.l2, self.lc1, self.lc2,
                                self.I1, self.I2, self.g, lever], dtype=np.float64)

    def with_payload(self, payload: float) -> "TwoLinkArm":
        """This arm with a point mass ``payload`` (kg) at the tip of link 2: link 2's mass,
        centre of mass and inertia about it change (parallel-axis theorem); link lengths do not."""
        m2 = self.m2 + payload
        lc2 = (self.m2 * self.lc2 + payload * self.l2) / m2
        I2 = self.I2 + self.m2 * (lc2 - self.lc2) ** 2 + payload * (self.l2 - lc2) ** 2
        return TwoLinkArm(m1=self.m1, m2=m2, l1=self.l1, l2=self.l2, lc1=self.lc1, lc2=lc2, I1=self.I1, I2=I2,
                          g=self.g, gravity=self.gravity)

    def H(self, q) -> np.ndarray:
        """Inertia matrix H(q), 2x2, kg m^2."""
        h11, h12, h22 = _inertia(math.cos(q[1]), self.params)
        return np.array([[h11, h12], [h12, h22]])

    def C(self, q, q_dot) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, q'), 2x2, kg m^2/s."""
        h = _coriolis_h(math.sin(q[1]), self.params)
        return np.array([[-h * q_dot[1], -h * (q_dot[0] + q_dot[1])], [h * q_dot[0], 0.0]])

    def G(self, q) -> np.ndarray:
        """Gravity vector G(q), N m."""
        return np.array(_gravity(math.cos(q[0]), math.cos(q[0] + q[1]), self.params))

    def potential_energy(self, q) -> float:
        """Gravitational potential energy, J (angles from the horizontal; ``gravity="textbook"`` only)."""
        if self.gravity != "textbook":
            raise ValueError("the paper's G1 is not the gradient of a potential; use gravity='textbook'")
        return float((self.m1 * self.lc1 + self.m2 * self.l1) * self.g * math.sin(q[0])
                     + self.m2 * self.lc2 * self.g * math.sin(q[0] + q[1]))

    def energy(self, q, q_dot) -> float:
        """Kinetic plus potential energy, J (``gravity="textbook"`` only)."""
        q_dot = np.asarray(q_dot, dtype=float)
        return float(0.5 * q_dot @ self.H(q) @ q_dot) + self.potential_energy(q)


TRUE_E = ((0.3, 0.6), (0.2, -0.4))
"""The plant's E in the presets: the paper's first row ``(D1, D2)``, and a second row of the same
size that is not proportional to it (this package's choice: the paper has none)."""
PAPER_ENTRIES = ((0, 0), (0, 1))
"""The paper's unknowns: E's first row, ``(D1, D2)`` (``TwoLinkISS-v0``)."""
ALL_ENTRIES = ((0, 0), (0, 1), (1, 0), (1, 1))
"""Every entry of E, row-major (``TwoLinkISSFull-v0``)."""


def two_link_defaults(entries=PAPER_ENTRIES) -> dict:
    """The paper's learning problem on this arm, with the entries ``entries`` ((i, j) of E,
    row-major) unknown (fresh arrays each call; see ``iac_gym.envs.spec_from_config``).

    The paper fixes the arm, the reference (both joints from 0 to 1.5 rad in 2 s) and the truth
    ``(D1, D2) = (0.3, 0.6)``; it is silent on the gains and the weights: ``Kp = 10 1/s^2``,
    ``Kd = 5 1/s`` per joint and ``W = 100 I``, which puts J near 1 at ``theta = 0`` so that the
    paper's MES settings work (see the paper notes). The box is ``[-1, 1]^d``.
    """
    entries = tuple(tuple(e) for e in entries)
    d = len(entries)
    return dict(system=TwoLinkArm, system_kwargs={}, gains=[(10.0, 5.0), (10.0, 5.0)], cost_weight=100.0 * np.eye(4),
                t_final=2.0, y_start=np.zeros(2), y_final=np.full(2, 1.5), basis=entry_basis((2, 2), entries),
                low=-np.ones(d), high=np.ones(d), true_theta=np.array([TRUE_E[i][j] for i, j in entries]))
