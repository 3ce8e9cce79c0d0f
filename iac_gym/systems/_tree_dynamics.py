"""The compiled rigid-body algorithms over a kinematic tree held as flat data (``params``).

One set of functions serves every tree: the tree is data (``tree_params`` lays it out), so a new
robot compiles nothing. Featherstone's algorithms (*Rigid Body Dynamics Algorithms*, 2008), in
body coordinates, as Pinocchio computes them:

- the recursive Newton-Euler algorithm (RNEA, Sec. 5.3) with ``q'' = 0`` gives the nonlinear
  effects ``nle = C(q, q') q' + G(q)``;
- the composite-rigid-body algorithm (CRBA, Sec. 6.2) gives the joint-space inertia matrix
  ``H(q)``; its composite inertias also give ``G(q)``: with ``q' = q'' = 0`` every body has the
  same spatial acceleration, the base's ``-g``, so joint i carries ``S_i^T Ic_i (-g)``.

CRBA + RNEA rather than the articulated-body algorithm: the class form needs ``A = H^-1`` itself
(the controller applies ``H = A^-1``), which the ABA does not give without n extra passes, and
``H`` comes with ``G`` at no extra cost. ``A`` is then ``H``'s LU (``iac_gym._linalg``) applied to
the unit vectors.

Frames and conventions are Pinocchio's: each joint's frame is placed in its parent's by a fixed
transform ``(R_p, p_p)`` (``x_parent = R_p x + p_p``) followed by the joint's motion about (or
along) a unit axis of its own frame; a body's inertia is given in its joint's frame (mass, first
moment ``h = m c``, rotational inertia about the frame's origin). Spatial vectors are
``(angular, linear)``; forces ``(moment, force)``.

Scratch memory comes from the stack (``_stack_doubles``, a fixed ``MAX_JOINTS``-sized buffer per
call): the functions allocate nothing, and trials running in parallel threads share nothing.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from .._linalg import lu_factor, lu_solve
from ..engine.cache import jit

MAX_JOINTS = 64
"""Most moving joints of a tree (the stack buffer of one evaluation is sized for it)."""

# --- the layout of params ---------------------------------------------------------------------
HEADER = 8
"""params[0] = n joints, params[1] = p regressor entries, params[2:5] = gravity (m/s^2, base frame)."""
BODY = 27
"""Floats per joint: parent (-1: the base), type (REVOLUTE / PRISMATIC), axis (3), placement
rotation (9, row-major) and translation (3, m) in the parent's frame, mass (kg), first moment
h = m c (3, kg m), rotational inertia about the joint frame's origin (6: xx, xy, xz, yy, yz, zz,
kg m^2)."""
REVOLUTE, PRISMATIC = 0, 1
GRAVITY_TERM, VELOCITY_TERM = 0, 1
"""Kinds of regressor entry: ``Q_k = -G_j(q)`` or ``Q_k = -q'_j``; each entry is (kind, j)."""

_P_PARENT, _P_TYPE, _P_AXIS, _P_ROT, _P_POS, _P_MASS, _P_H, _P_I = 0, 1, 2, 5, 14, 17, 18, 21

# --- scratch: per joint R (9), p (3), v (6), a (6), f (6), Ic (10), g (3); then F (6), nle, G, x (n)
_S_R, _S_P, _S_V, _S_A, _S_F, _S_IC, _S_G = 0, 9, 12, 18, 24, 30, 40
_S_BODY = 43
SCRATCH = _S_BODY * MAX_JOINTS + 6 + 3 * MAX_JOINTS


def _stack_array(count: int, dtype):
    """An intrinsic returning a pointer to ``count`` uninitialised ``dtype`` on the caller's stack
    (one alloca in its entry block: allocated once per call, freed on return)."""

    @intrinsic
    def alloc(typingctx):
        def codegen(context, builder, signature, args):
            return cgutils.alloca_once(builder, context.get_data_type(dtype), size=count)
        return types.CPointer(dtype)(), codegen

    return alloc


_stack_doubles = _stack_array(SCRATCH, types.float64)
_stack_matrix = _stack_array(MAX_JOINTS * MAX_JOINTS, types.float64)
_stack_pivots = _stack_array(MAX_JOINTS, types.int64)


@jit(inline="always")
def _joint_transform(params, i, q, s, o):
    """R (joint frame -> parent frame) and p (m) of joint i at q into s[o:o+9], s[o+9:o+12]."""
    base = HEADER + BODY * i
    ax, ay, az = params[base + _P_AXIS], params[base + _P_AXIS + 1], params[base + _P_AXIS + 2]
    rp = base + _P_ROT
    pp = base + _P_POS
    if params[base + _P_TYPE] == REVOLUTE:
        c, sn = math.cos(q), math.sin(q)
        t = 1.0 - c
        j00, j01, j02 = c + t * ax * ax, t * ax * ay - sn * az, t * ax * az + sn * ay
        j10, j11, j12 = t * ay * ax + sn * az, c + t * ay * ay, t * ay * az - sn * ax
        j20, j21, j22 = t * az * ax - sn * ay, t * az * ay + sn * ax, c + t * az * az
        for r in range(3):
            a0, a1, a2 = params[rp + 3 * r], params[rp + 3 * r + 1], params[rp + 3 * r + 2]
            s[o + 3 * r] = a0 * j00 + a1 * j10 + a2 * j20
            s[o + 3 * r + 1] = a0 * j01 + a1 * j11 + a2 * j21
            s[o + 3 * r + 2] = a0 * j02 + a1 * j12 + a2 * j22
            s[o + 9 + r] = params[pp + r]
    else:
        for r in range(3):
            a0, a1, a2 = params[rp + 3 * r], params[rp + 3 * r + 1], params[rp + 3 * r + 2]
            s[o + 3 * r] = a0
            s[o + 3 * r + 1] = a1
            s[o + 3 * r + 2] = a2
            s[o + 9 + r] = params[pp + r] + (a0 * ax + a1 * ay + a2 * az) * q


@jit(inline="always")
def _cross_into(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@jit(inline="always")
def _inertia_times(s, o, wx, wy, wz, ux, uy, uz):
    """The spatial inertia at s[o:o+10] (m, h, I_o) times the motion (w, u): (n, f)."""
    m = s[o]
    hx, hy, hz = s[o + 1], s[o + 2], s[o + 3]
    ixx, ixy, ixz, iyy, iyz, izz = s[o + 4], s[o + 5], s[o + 6], s[o + 7], s[o + 8], s[o + 9]
    cx, cy, cz = _cross_into(hx, hy, hz, ux, uy, uz)
    nx = ixx * wx + ixy * wy + ixz * wz + cx
    ny = ixy * wx + iyy * wy + iyz * wz + cy
    nz = ixz * wx + iyz * wy + izz * wz + cz
    dx, dy, dz = _cross_into(hx, hy, hz, wx, wy, wz)
    return nx, ny, nz, m * ux - dx, m * uy - dy, m * uz - dz


@jit(inline="always")
def _force_to_parent(s, o, nx, ny, nz, fx, fy, fz):
    """The force (n, f) of a joint frame with transform s[o:o+12] expressed in its parent's frame."""
    Rfx = s[o] * fx + s[o + 1] * fy + s[o + 2] * fz
    Rfy = s[o + 3] * fx + s[o + 4] * fy + s[o + 5] * fz
    Rfz = s[o + 6] * fx + s[o + 7] * fy + s[o + 8] * fz
    px, py, pz = s[o + 9], s[o + 10], s[o + 11]
    cx, cy, cz = _cross_into(px, py, pz, Rfx, Rfy, Rfz)
    Rnx = s[o] * nx + s[o + 1] * ny + s[o + 2] * nz + cx
    Rny = s[o + 3] * nx + s[o + 4] * ny + s[o + 5] * nz + cy
    Rnz = s[o + 6] * nx + s[o + 7] * ny + s[o + 8] * nz + cz
    return Rnx, Rny, Rnz, Rfx, Rfy, Rfz


@jit(inline="always")
def _motion_from_parent(s, o, wx, wy, wz, ux, uy, uz):
    """The motion (w, u) of the parent's frame expressed in the joint frame with transform s[o:o+12]."""
    px, py, pz = s[o + 9], s[o + 10], s[o + 11]
    cx, cy, cz = _cross_into(wx, wy, wz, px, py, pz)
    ux, uy, uz = ux + cx, uy + cy, uz + cz
    return (s[o] * wx + s[o + 3] * wy + s[o + 6] * wz, s[o + 1] * wx + s[o + 4] * wy + s[o + 7] * wz,
            s[o + 2] * wx + s[o + 5] * wy + s[o + 8] * wz, s[o] * ux + s[o + 3] * uy + s[o + 6] * uz,
            s[o + 1] * ux + s[o + 4] * uy + s[o + 7] * uz, s[o + 2] * ux + s[o + 5] * uy + s[o + 8] * uz)


@jit(inline="always")
def _add_inertia_to_parent(s, oc, ot, op):
    """Ic at s[op:op+10] += the inertia at s[oc:oc+10] of a frame with transform s[ot:ot+12]:
    m' = m, h' = R h + m p, I' = R I R^T - m [p]x^2 - [p]x[R h]x - [R h]x[p]x."""
    m = s[oc]
    hx = s[ot] * s[oc + 1] + s[ot + 1] * s[oc + 2] + s[ot + 2] * s[oc + 3]
    hy = s[ot + 3] * s[oc + 1] + s[ot + 4] * s[oc + 2] + s[ot + 5] * s[oc + 3]
    hz = s[ot + 6] * s[oc + 1] + s[ot + 7] * s[oc + 2] + s[ot + 8] * s[oc + 3]
    px, py, pz = s[ot + 9], s[ot + 10], s[ot + 11]
    ixx, ixy, ixz, iyy, iyz, izz = s[oc + 4], s[oc + 5], s[oc + 6], s[oc + 7], s[oc + 8], s[oc + 9]
    # M = R I (3x3), then R I R^T's upper triangle
    m00 = s[ot] * ixx + s[ot + 1] * ixy + s[ot + 2] * ixz
    m01 = s[ot] * ixy + s[ot + 1] * iyy + s[ot + 2] * iyz
    m02 = s[ot] * ixz + s[ot + 1] * iyz + s[ot + 2] * izz
    m10 = s[ot + 3] * ixx + s[ot + 4] * ixy + s[ot + 5] * ixz
    m11 = s[ot + 3] * ixy + s[ot + 4] * iyy + s[ot + 5] * iyz
    m12 = s[ot + 3] * ixz + s[ot + 4] * iyz + s[ot + 5] * izz
    m20 = s[ot + 6] * ixx + s[ot + 7] * ixy + s[ot + 8] * ixz
    m21 = s[ot + 6] * ixy + s[ot + 7] * iyy + s[ot + 8] * iyz
    m22 = s[ot + 6] * ixz + s[ot + 7] * iyz + s[ot + 8] * izz
    rxx = m00 * s[ot] + m01 * s[ot + 1] + m02 * s[ot + 2]
    rxy = m00 * s[ot + 3] + m01 * s[ot + 4] + m02 * s[ot + 5]
    rxz = m00 * s[ot + 6] + m01 * s[ot + 7] + m02 * s[ot + 8]
    ryy = m10 * s[ot + 3] + m11 * s[ot + 4] + m12 * s[ot + 5]
    ryz = m10 * s[ot + 6] + m11 * s[ot + 7] + m12 * s[ot + 8]
    rzz = m20 * s[ot + 6] + m21 * s[ot + 7] + m22 * s[ot + 8]
    # -m [p]^2 = m (|p|^2 I - p p^T); -([p][h] + [h][p]) = 2 (p.h) I - (h p^T + p h^T)
    pp = px * px + py * py + pz * pz
    ph = px * hx + py * hy + pz * hz
    s[op] += m
    s[op + 1] += hx + m * px
    s[op + 2] += hy + m * py
    s[op + 3] += hz + m * pz
    s[op + 4] += rxx + m * (pp - px * px) + 2.0 * ph - 2.0 * hx * px
    s[op + 5] += rxy - m * px * py - (hx * py + px * hy)
    s[op + 6] += rxz - m * px * pz - (hx * pz + px * hz)
    s[op + 7] += ryy + m * (pp - py * py) + 2.0 * ph - 2.0 * hy * py
    s[op + 8] += ryz - m * py * pz - (hy * pz + py * hz)
    s[op + 9] += rzz + m * (pp - pz * pz) + 2.0 * ph - 2.0 * hz * pz


@jit(inline="always")
def _subspace_dot(params, i, nx, ny, nz, fx, fy, fz):
    """S_i^T (n, f): the joint's axis against the moment (revolute) or the force (prismatic)."""
    base = HEADER + BODY * i
    ax, ay, az = params[base + _P_AXIS], params[base + _P_AXIS + 1], params[base + _P_AXIS + 2]
    if params[base + _P_TYPE] == REVOLUTE:
        return ax * nx + ay * ny + az * nz
    return ax * fx + ay * fy + az * fz


@jit(error_model="numpy")
def tree_dynamics(q, qd, stride, params, s, H, nle, G):
    """H(q) (n, n, into H), nle = C(q, q') q' + G(q) (n,) and G(q) (n,) of the tree in ``params``.

    q and q' are read as ``q[stride * i]``, ``qd[stride * i]`` (stride 2 reads them from the
    class's xi = [q1, q1', q2, ...]). s: scratch of at least ``SCRATCH`` floats.
    """
    n = int(params[0])
    gx, gy, gz = params[2], params[3], params[4]
    for i in range(n):  # joints on different branches are not coupled: those entries stay 0
        for j in range(n):
            H[i, j] = 0.0
    # forward: transforms, velocities, accelerations (q'' = 0, the base accelerating at -g), forces
    for i in range(n):
        o = _S_BODY * i
        base = HEADER + BODY * i
        lam = int(params[base + _P_PARENT])
        _joint_transform(params, i, q[stride * i], s, o + _S_R)
        if lam < 0:
            wx, wy, wz, ux, uy, uz = _motion_from_parent(s, o + _S_R, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            ax_, ay_, az_, bx, by, bz = _motion_from_parent(s, o + _S_R, 0.0, 0.0, 0.0, -gx, -gy, -gz)
            grx, gry, grz = gx, gy, gz
        else:
            ol = _S_BODY * lam
            wx, wy, wz, ux, uy, uz = _motion_from_parent(s, o + _S_R, s[ol + _S_V], s[ol + _S_V + 1],
                                                         s[ol + _S_V + 2], s[ol + _S_V + 3], s[ol + _S_V + 4],
                                                         s[ol + _S_V + 5])
            ax_, ay_, az_, bx, by, bz = _motion_from_parent(s, o + _S_R, s[ol + _S_A], s[ol + _S_A + 1],
                                                            s[ol + _S_A + 2], s[ol + _S_A + 3], s[ol + _S_A + 4],
                                                            s[ol + _S_A + 5])
            grx, gry, grz = s[ol + _S_G], s[ol + _S_G + 1], s[ol + _S_G + 2]
        # gravity in this frame: R^T g_parent
        s[o + _S_G] = s[o] * grx + s[o + 3] * gry + s[o + 6] * grz
        s[o + _S_G + 1] = s[o + 1] * grx + s[o + 4] * gry + s[o + 7] * grz
        s[o + _S_G + 2] = s[o + 2] * grx + s[o + 5] * gry + s[o + 8] * grz
        # the joint's velocity S q'; a += v x (S q') with v the parent's velocity in this frame
        kx = params[base + _P_AXIS] * qd[stride * i]
        ky = params[base + _P_AXIS + 1] * qd[stride * i]
        kz = params[base + _P_AXIS + 2] * qd[stride * i]
        if params[base + _P_TYPE] == REVOLUTE:
            c1x, c1y, c1z = _cross_into(wx, wy, wz, kx, ky, kz)
            c2x, c2y, c2z = _cross_into(ux, uy, uz, kx, ky, kz)
            ax_, ay_, az_ = ax_ + c1x, ay_ + c1y, az_ + c1z
            bx, by, bz = bx + c2x, by + c2y, bz + c2z
            wx, wy, wz = wx + kx, wy + ky, wz + kz
        else:
            c1x, c1y, c1z = _cross_into(wx, wy, wz, kx, ky, kz)
            bx, by, bz = bx + c1x, by + c1y, bz + c1z
            ux, uy, uz = ux + kx, uy + ky, uz + kz
        s[o + _S_V], s[o + _S_V + 1], s[o + _S_V + 2] = wx, wy, wz
        s[o + _S_V + 3], s[o + _S_V + 4], s[o + _S_V + 5] = ux, uy, uz
        s[o + _S_A], s[o + _S_A + 1], s[o + _S_A + 2] = ax_, ay_, az_
        s[o + _S_A + 3], s[o + _S_A + 4], s[o + _S_A + 5] = bx, by, bz
        # the body's inertia starts its composite inertia
        oi = o + _S_IC
        s[oi] = params[base + _P_MASS]
        for k in range(3):
            s[oi + 1 + k] = params[base + _P_H + k]
        for k in range(6):
            s[oi + 4 + k] = params[base + _P_I + k]
        # f = I a + v x* (I v)
        n1, n2, n3, f1, f2, f3 = _inertia_times(s, oi, ax_, ay_, az_, bx, by, bz)
        m1, m2, m3, l1, l2, l3 = _inertia_times(s, oi, wx, wy, wz, ux, uy, uz)
        c1x, c1y, c1z = _cross_into(wx, wy, wz, m1, m2, m3)
        c2x, c2y, c2z = _cross_into(ux, uy, uz, l1, l2, l3)
        c3x, c3y, c3z = _cross_into(wx, wy, wz, l1, l2, l3)
        s[o + _S_F] = n1 + c1x + c2x
        s[o + _S_F + 1] = n2 + c1y + c2y
        s[o + _S_F + 2] = n3 + c1z + c2z
        s[o + _S_F + 3] = f1 + c3x
        s[o + _S_F + 4] = f2 + c3y
        s[o + _S_F + 5] = f3 + c3z
    # backward: joint forces (RNEA), composite inertias, G and the columns of H (CRBA)
    for i in range(n - 1, -1, -1):
        o = _S_BODY * i
        oi = o + _S_IC
        lam = int(params[HEADER + BODY * i + _P_PARENT])
        nle[i] = _subspace_dot(params, i, s[o + _S_F], s[o + _S_F + 1], s[o + _S_F + 2], s[o + _S_F + 3],
                               s[o + _S_F + 4], s[o + _S_F + 5])
        n1, n2, n3, f1, f2, f3 = _inertia_times(s, oi, 0.0, 0.0, 0.0, -s[o + _S_G], -s[o + _S_G + 1],
                                                -s[o + _S_G + 2])
        G[i] = _subspace_dot(params, i, n1, n2, n3, f1, f2, f3)
        base = HEADER + BODY * i
        ax, ay, az = params[base + _P_AXIS], params[base + _P_AXIS + 1], params[base + _P_AXIS + 2]
        if params[base + _P_TYPE] == REVOLUTE:
            n1, n2, n3, f1, f2, f3 = _inertia_times(s, oi, ax, ay, az, 0.0, 0.0, 0.0)
        else:
            n1, n2, n3, f1, f2, f3 = _inertia_times(s, oi, 0.0, 0.0, 0.0, ax, ay, az)
        H[i, i] = _subspace_dot(params, i, n1, n2, n3, f1, f2, f3)
        j = i
        while True:
            lj = int(params[HEADER + BODY * j + _P_PARENT])
            if lj < 0:
                break
            n1, n2, n3, f1, f2, f3 = _force_to_parent(s, _S_BODY * j + _S_R, n1, n2, n3, f1, f2, f3)
            j = lj
            h = _subspace_dot(params, j, n1, n2, n3, f1, f2, f3)
            H[i, j] = h
            H[j, i] = h
        if lam >= 0:
            ol = _S_BODY * lam
            n1, n2, n3, f1, f2, f3 = _force_to_parent(s, o + _S_R, s[o + _S_F], s[o + _S_F + 1], s[o + _S_F + 2],
                                                      s[o + _S_F + 3], s[o + _S_F + 4], s[o + _S_F + 5])
            s[ol + _S_F] += n1
            s[ol + _S_F + 1] += n2
            s[ol + _S_F + 2] += n3
            s[ol + _S_F + 3] += f1
            s[ol + _S_F + 4] += f2
            s[ol + _S_F + 5] += f3
            _add_inertia_to_parent(s, oi, o + _S_R, ol + _S_IC)


@jit(error_model="numpy")
def rigid_body_affine_terms(xi, t, params, b, A, Q):
    """b, A, Q of a kinematic tree at xi = [q1, q1', ..., qn, qn'] (see ``iac_gym.systems.rigid_body``):
    A = H^-1, b = -H^-1 (C q' + G), Q_k = -G_j or -q'_j by the regressor's entries in params.

    H is built in A by the CRBA, factorised in a stack copy (LU with partial pivoting) and A
    overwritten by its inverse, column by column.
    """
    n = int(params[0])
    p = int(params[1])
    s = numba.carray(_stack_doubles(), (SCRATCH,))
    LU = numba.carray(_stack_matrix(), (n, n))
    piv = numba.carray(_stack_pivots(), (n,))
    o = _S_BODY * n + 6
    nle = s[o:o + n]
    G = s[o + n:o + 2 * n]
    x = s[o + 2 * n:o + 3 * n]
    tree_dynamics(xi, xi[1:], 2, params, s, A, nle, G)
    for i in range(n):
        for j in range(n):
            LU[i, j] = A[i, j]
    lu_factor(LU, piv)
    for c in range(n):
        for i in range(n):
            x[i] = 0.0
        x[c] = 1.0
        lu_solve(LU, piv, x)
        for i in range(n):
            A[i, c] = x[i]
    lu_solve(LU, piv, nle)
    for i in range(n):
        b[i] = -nle[i]
    r = HEADER + BODY * n
    for k in range(p):
        j = int(params[r + 2 * k + 1])
        if params[r + 2 * k] == GRAVITY_TERM:
            Q[k] = -G[j]
        else:
            Q[k] = -xi[2 * j + 1]


@jit(error_model="numpy")
def dynamics_at(q, qd, params):
    """H(q) (n, n), nle = C(q, q') q' + G(q) (n,) and G(q) (n,) as new arrays (for Python)."""
    n = int(params[0])
    s = np.empty(SCRATCH)
    H = np.empty((n, n))
    nle = np.empty(n)
    G = np.empty(n)
    tree_dynamics(q, qd, 1, params, s, H, nle, G)
    return H, nle, G


def tree_params(parents, types_, axes, rotations, translations, masses, first_moments, inertias_origin, gravity,
                regressor) -> np.ndarray:
    """The flat ``params`` of a tree (arrays over its n joints, see ``BODY``) and a regressor
    (a sequence of (kind, joint) pairs, ``GRAVITY_TERM`` or ``VELOCITY_TERM``)."""
    n = len(parents)
    out = np.zeros(HEADER + BODY * n + 2 * len(regressor))
    out[0], out[1] = n, len(regressor)
    out[2:5] = gravity
    for i in range(n):
        row = out[HEADER + BODY * i:HEADER + BODY * (i + 1)]
        row[_P_PARENT], row[_P_TYPE] = parents[i], types_[i]
        row[_P_AXIS:_P_AXIS + 3] = axes[i]
        row[_P_ROT:_P_ROT + 9] = np.asarray(rotations[i]).ravel()
        row[_P_POS:_P_POS + 3] = translations[i]
        row[_P_MASS] = masses[i]
        row[_P_H:_P_H + 3] = first_moments[i]
        I = inertias_origin[i]
        row[_P_I:_P_I + 6] = (I[0, 0], I[0, 1], I[0, 2], I[1, 1], I[1, 2], I[2, 2])
    r = HEADER + BODY * n
    for k, (kind, j) in enumerate(regressor):
        out[r + 2 * k], out[r + 2 * k + 1] = kind, j
    return out
