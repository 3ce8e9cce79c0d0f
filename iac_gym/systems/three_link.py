"""Three-link planar arm in a vertical plane: the paper's two-link example with a third link.

Dynamics (Lagrangian, revolute joints, relative angles; Spong, Hutchinson, Vidyasagar, *Robot
Modeling and Control*, Ch. 7): ``H(q) q'' + C(q, q') q' + G(q) = tau``, angles from the
horizontal as in the paper (``G`` carries ``cos``), link ``i`` at absolute angle
``phi_i = q_1 + ... + q_i``. With ``S`` the lower-triangular matrix of ones (``phi = S q``):

- absolute-angle inertia ``M_aa = m_a lc_a^2 + I_a + l_a^2 sum_{i>a} m_i`` and, for ``a < b``,
  ``M_ab = mu_ab cos(phi_a - phi_b)`` with ``mu_ab = l_a (m_b lc_b + l_b sum_{i>b} m_i)``;
  ``H = S^T M S``;
- ``C = S^T C_phi S`` with ``(C_phi)_ab = mu_ab sin(phi_a - phi_b) phi_b'`` (``mu`` symmetric,
  zero diagonal): the Christoffel-symbol form, so ``H' - 2C`` is skew-symmetric;
- ``G = S^T G_phi``, ``(G_phi)_a = g cos(phi_a) (m_a lc_a + l_a sum_{i>a} m_i)``: the gradient of
  the potential energy ``g sum_i m_i y_ci`` (the textbook form; energy is conserved at tau = 0).

As in the paper's example (eq. uncertain_robot), the plant carries an additive uncertainty
``q'' = H^-1 tau - H^-1 (C q' + G) - E G(q)``. In the class form ``y^(r) = b + A u + E Q``:
``y = q``, ``r = (2, 2, 2)``, ``xi = [q1, q1', q2, q2', q3, q3']``, ``u = tau``,
``b = -H^-1 (C q' + G)``, ``A = H^-1``, ``Q = -G`` (the sign of eq. uncertain_robot, as in
``TwoLinkArm``).

Default parameters: links 1 and 2 are the paper's (``m = 10.5, 5.5 kg``, ``l = 1.1, 1.1 m``,
``lc = 0.5, 0.5 m``, ``I = 11/12, 5.5/12 kg m^2``); link 3 is a lighter forearm/wrist link,
``m3 = 2.5 kg``, ``l3 = 0.6 m``, ``lc3 = 0.3 m`` (mid-link) and ``I3 = m3 l3^2 / 12 = 0.075 kg m^2``
(a uniform rod), ``g = 9.8 m/s^2``. Angles in rad, angular velocities in rad/s, torques in N m.
"""

from __future__ import annotations

import math

import numpy as np

from ..engine.cache import jit
from ..validate import check_positive_finite
from .base import ControlAffineSystem, entry_basis

# Index of each constant in the params array handed to the compiled code.
_M1, _M2, _M3, _L1, _L2, _L3, _LC1, _LC2, _LC3, _I1, _I2, _I3, _G = range(13)


@jit(inline="always")
def _couplings(p):
    """Diagonal inertias (M11, M22, M33), kg m^2, couplings (mu12, mu13, mu23), kg m^2, and
    gravity levers (w1, w2, w3), kg m, of the absolute-angle form (module docstring)."""
    m1, m2, m3 = p[_M1], p[_M2], p[_M3]
    l1, l2 = p[_L1], p[_L2]
    lc1, lc2, lc3 = p[_LC1], p[_LC2], p[_LC3]
    d1 = m1 * lc1 * lc1 + p[_I1] + l1 * l1 * (m2 + m3)
    d2 = m2 * lc2 * lc2 + p[_I2] + l2 * l2 * m3
    d3 = m3 * lc3 * lc3 + p[_I3]
    mu12 = l1 * (m2 * lc2 + l2 * m3)
    mu13 = l1 * m3 * lc3
    mu23 = l2 * m3 * lc3
    w1 = m1 * lc1 + l1 * (m2 + m3)
    w2 = m2 * lc2 + l2 * m3
    w3 = m3 * lc3
    return d1, d2, d3, mu12, mu13, mu23, w1, w2, w3


@jit(inline="always")
def _congruence_with_ones(X):
    """X <- S^T X S in place, S the 3x3 lower-triangular matrix of ones (suffix sums)."""
    for j in range(3):
        X[1, j] += X[2, j]
        X[0, j] += X[1, j]
    for i in range(3):
        X[i, 1] += X[i, 2]
        X[i, 0] += X[i, 1]


@jit(inline="always")
def inertia_into(q2, q3, p, H):
    """Inertia matrix H(q) (3x3, kg m^2) at joint angles q2, q3 (rad) written into H."""
    d1, d2, d3, mu12, mu13, mu23, _, _, _ = _couplings(p)
    H[0, 0], H[1, 1], H[2, 2] = d1, d2, d3
    H[0, 1] = H[1, 0] = mu12 * math.cos(q2)
    H[0, 2] = H[2, 0] = mu13 * math.cos(q2 + q3)
    H[1, 2] = H[2, 1] = mu23 * math.cos(q3)
    _congruence_with_ones(H)
    H[1, 0], H[2, 0], H[2, 1] = H[0, 1], H[0, 2], H[1, 2]  # exactly symmetric (sums differ in rounding)


@jit(inline="always")
def coriolis_into(q2, q3, qd1, qd2, qd3, p, C):
    """Coriolis/centrifugal matrix C(q, q') (3x3, kg m^2/s, Christoffel form) at joint angles
    q2, q3 (rad) and joint velocities qd1..qd3 (rad/s) written into C."""
    _, _, _, mu12, mu13, mu23, _, _, _ = _couplings(p)
    w1 = qd1
    w2 = w1 + qd2
    w3 = w2 + qd3
    s12 = -math.sin(q2)          # sin(phi1 - phi2)
    s13 = -math.sin(q2 + q3)     # sin(phi1 - phi3)
    s23 = -math.sin(q3)          # sin(phi2 - phi3)
    C[0, 0] = C[1, 1] = C[2, 2] = 0.0
    C[0, 1] = mu12 * s12 * w2
    C[1, 0] = -mu12 * s12 * w1
    C[0, 2] = mu13 * s13 * w3
    C[2, 0] = -mu13 * s13 * w1
    C[1, 2] = mu23 * s23 * w3
    C[2, 1] = -mu23 * s23 * w2
    _congruence_with_ones(C)


@jit(inline="always")
def gravity_into(q1, q2, q3, p, G):
    """Gravity torques G(q) (shape (3,), N m) at joint angles q1..q3 (rad) written into G."""
    _, _, _, _, _, _, w1, w2, w3 = _couplings(p)
    g = p[_G]
    phi1 = q1
    phi2 = phi1 + q2
    phi3 = phi2 + q3
    G[2] = g * w3 * math.cos(phi3)
    G[1] = g * w2 * math.cos(phi2) + G[2]
    G[0] = g * w1 * math.cos(phi1) + G[1]


@jit(error_model="numpy")
def three_link_affine_terms(xi, t, p, b, A, Q):
    """b, A, Q of the three-link arm at xi = [q1, q1', q2, q2', q3, q3'] (see module docstring).

    A serves as scratch for C and then H; H is inverted in place (adjugate; H is SPD).
    """
    q1, qd1, q2, qd2, q3, qd3 = xi[0], xi[1], xi[2], xi[3], xi[4], xi[5]
    coriolis_into(q2, q3, qd1, qd2, qd3, p, A)
    r0 = A[0, 0] * qd1 + A[0, 1] * qd2 + A[0, 2] * qd3
    r1 = A[1, 0] * qd1 + A[1, 1] * qd2 + A[1, 2] * qd3
    r2 = A[2, 0] * qd1 + A[2, 1] * qd2 + A[2, 2] * qd3
    gravity_into(q1, q2, q3, p, Q)
    r0 += Q[0]
    r1 += Q[1]
    r2 += Q[2]
    inertia_into(q2, q3, p, A)
    a, bb, c, d, e, f = A[0, 0], A[0, 1], A[0, 2], A[1, 1], A[1, 2], A[2, 2]
    k00 = d * f - e * e
    k01 = c * e - bb * f
    k02 = bb * e - c * d
    k11 = a * f - c * c
    k12 = bb * c - a * e
    k22 = a * d - bb * bb
    inv_det = 1.0 / (a * k00 + bb * k01 + c * k02)
    A[0, 0] = k00 * inv_det
    A[0, 1] = A[1, 0] = k01 * inv_det
    A[0, 2] = A[2, 0] = k02 * inv_det
    A[1, 1] = k11 * inv_det
    A[1, 2] = A[2, 1] = k12 * inv_det
    A[2, 2] = k22 * inv_det
    for i in range(3):
        b[i] = -(A[i, 0] * r0 + A[i, 1] * r1 + A[i, 2] * r2)
        Q[i] = -Q[i]


class ThreeLinkArm(ControlAffineSystem):
    """Three-link planar arm under gravity (defaults: the paper's two links plus a third).

    Args:
        m1, m2, m3: link masses, kg.
        l1, l2, l3: link lengths, m (``l3`` enters nothing: no link follows the third).
        lc1, lc2, lc3: distance from each joint to its link's centre of mass, m.
        I1, I2, I3: link moments of inertia about the centre of mass, kg m^2.
        g: gravitational acceleration, m/s^2.
    """

    relative_degrees = (2, 2, 2)
    affine_terms = three_link_affine_terms

    def __init__(self, m1: float = 10.5, m2: float = 5.5, m3: float = 2.5, l1: float = 1.1, l2: float = 1.1,
                 l3: float = 0.6, lc1: float = 0.5, lc2: float = 0.5, lc3: float = 0.3,
                 I1: float = 11.0 / 12.0, I2: float = 5.5 / 12.0, I3: float = 0.075, g: float = 9.8):
        values = dict(m1=m1, m2=m2, m3=m3, l1=l1, l2=l2, l3=l3, lc1=lc1, lc2=lc2, lc3=lc3,
                      I1=I1, I2=I2, I3=I3, g=g)
        for name, value in values.items():
            setattr(self, name, check_positive_finite(name, value))
        self.params = np.array([getattr(self, k) for k in values], dtype=np.float64)

    def H(self, q) -> np.ndarray:
        """Inertia matrix H(q), 3x3, kg m^2."""
        out = np.empty((3, 3))
        inertia_into(float(q[1]), float(q[2]), self.params, out)
        return out

    def C(self, q, q_dot) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, q'), 3x3, kg m^2/s."""
        out = np.empty((3, 3))
        coriolis_into(float(q[1]), float(q[2]), float(q_dot[0]), float(q_dot[1]), float(q_dot[2]), self.params, out)
        return out

    def G(self, q) -> np.ndarray:
        """Gravity vector G(q), N m."""
        out = np.empty(3)
        gravity_into(float(q[0]), float(q[1]), float(q[2]), self.params, out)
        return out

    def potential_energy(self, q) -> float:
        """Gravitational potential energy, J (zero with all links horizontal)."""
        phi = np.cumsum(q)
        y, total = 0.0, 0.0
        for m, l, lc, ph in zip((self.m1, self.m2, self.m3), (self.l1, self.l2, self.l3),
                                (self.lc1, self.lc2, self.lc3), phi):
            total += m * self.g * (y + lc * math.sin(ph))
            y += l * math.sin(ph)
        return float(total)

    def energy(self, q, q_dot) -> float:
        """Kinetic plus potential energy, J."""
        q_dot = np.asarray(q_dot, dtype=float)
        return float(0.5 * q_dot @ self.H(q) @ q_dot) + self.potential_energy(q)


def three_link_defaults(uncertainty: str = "row") -> dict:
    """Recommended configuration of the three-link learning problem (fresh arrays each call).

    ``uncertainty="row"`` (``ThreeLinkISS-v0``, d = 3): the unknown entries are E's first row,
    the paper's choice extended to three links: three gravity-like uncertainties in the first
    joint's acceleration, linearly dependent at every instant (Remark 1), so that only a
    learner of the closed loop's cost can separate them. ``uncertainty="full"`` (d = 9): all
    entries, the paper's general law. ``E_hat = sum_k theta_k basis[k]``.

    Choices (the paper is silent; measured on a grid and a random sample of the box, see the
    tests): the paper's gains ``Kp = 10 1/s^2``, ``Kd = 5 1/s``, weights ``W = 100 I``, trial
    length 2 s; rest-to-rest quintics from q = 0 to ``(1.5, 2.0, 2.5)`` rad. Large, different
    joint motions make the three gravity regressors ``cos(phi_a(t))`` of the absolute link
    angles as independent as a single sweep allows: with the paper's ``1.5`` rad on every
    joint the Hessian of J at the truth has condition number about 950, with these about 260
    (with (1.5, 1.0, 0.5) about 5e4). ``J(theta = 0)`` is 0.89 (row) and 1.40 (full); every
    trial of the box [-1, 1]^d (corners and 200 random points) stays bounded (|z| < 0.4).
    Figures: ``python benchmarks/system_configs.py``.
    """
    if not isinstance(uncertainty, str) or uncertainty not in ("row", "full"):
        raise ValueError(f"uncertainty must be 'row' or 'full', got {uncertainty!r}")
    if uncertainty == "row":
        basis = entry_basis((3, 3), [(0, k) for k in range(3)])
        truth = np.array([0.3, 0.6, -0.5])
    else:
        basis = np.eye(9).reshape(9, 3, 3)
        truth = np.array([0.3, 0.6, -0.5, 0.2, -0.3, 0.4, -0.1, 0.5, 0.3])
    d = basis.shape[0]
    return dict(system=ThreeLinkArm, system_kwargs={}, gains=[(10.0, 5.0)] * 3, cost_weight=100.0 * np.eye(6),
                t_final=2.0, y_start=np.zeros(3), y_final=np.array([1.5, 2.0, 2.5]), basis=basis, low=-np.ones(d),
                high=np.ones(d), true_theta=truth)
