"""The generic ISS controller of the paper (eqs. norm, feedback, tildA, tildB, lyap, case3).

For a system ``y^(r) = b + A u + E Q`` with vector relative degree ``r`` the control is

    u = u_n + u_r,
    u_n = A^-1 (v_s - b),                                 (eq. norm)
    v_s,i = y_id^(r_i) - sum_j K^i_j (y_i^(j-1) - y_id^(j-1)),   (eq. feedback)
    u_r = -A^-1 (Bt^T P z ||Q||^2 + E_hat Q),             (eq. case3)

with ``z`` the stacked tracking errors, ``At`` the block-companion matrix of the gains,
``Bt`` the matrix picking each block's last row, and ``P`` from ``At^T P + P At = -I``.
Nothing here knows a particular system or the true parameters.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg

from ._linalg import lu_factor, lu_solve
from .contract import check_relative_degrees
from .engine.cache import jit
from .validate import check_array, is_real


def block_offsets(relative_degrees: Sequence[int]) -> np.ndarray:
    """Index of the first state of each output block in xi (and z), shape (m,)."""
    return np.concatenate([[0], np.cumsum(relative_degrees)[:-1]]).astype(np.int64)


def companion_matrix(relative_degrees: Sequence[int], gains: Sequence[Sequence[float]]) -> np.ndarray:
    """At of eq. (tildA): block diagonal, block i the companion matrix of K^i_1, ..., K^i_{r_i}.

    ``gains[i][j]`` is K^i_{j+1}, the gain on the error's j-th derivative of output i.
    """
    n = int(sum(relative_degrees))
    At = np.zeros((n, n))
    for off, r, k in zip(block_offsets(relative_degrees), relative_degrees, gains):
        for j in range(r - 1):
            At[off + j, off + j + 1] = 1.0
        At[off + r - 1, off:off + r] = -np.asarray(k, dtype=float)
    return At


def input_matrix(relative_degrees: Sequence[int]) -> np.ndarray:
    """Bt of eq. (tildB): n x m, a 1 at (last row of block i, column i)."""
    m, n = len(relative_degrees), int(sum(relative_degrees))
    Bt = np.zeros((n, m))
    for i, (off, r) in enumerate(zip(block_offsets(relative_degrees), relative_degrees)):
        Bt[off + r - 1, i] = 1.0
    return Bt


def lyapunov_matrix(At: np.ndarray) -> np.ndarray:
    """P > 0 solving At^T P + P At = -I (eq. lyap), via scipy's continuous Lyapunov solver."""
    P = scipy.linalg.solve_continuous_lyapunov(At.T, -np.eye(At.shape[0]))
    return 0.5 * (P + P.T)


class ISSDesign:
    """The fixed matrices of the ISS controller for given relative degrees and gains.

    Args:
        relative_degrees: ``(r_1, ..., r_m)``.
        gains: one sequence of ``r_i`` gains per output, ``K^i_1`` (on the error) first; for a
            second-order output ``(Kp, Kd)``, in 1/s^2 and 1/s.

    Attributes:
        At (n x n), Bt (n x m), P (n x n), gains_flat (n,): gains in state order.
        stiffness_coeffs: ``(||At||_2, ||Bt Bt^T P||_2)``, so that ``||At||_2 + ||Q||^2 ||Bt Bt^T P||_2``
            bounds the spectral radius of the linear part of the closed-loop error dynamics.

    Raises:
        ValueError: naming the argument: relative degrees that are not integers >= 1, gains that
            are not one sequence of r_i finite real numbers per output, or make At non-Hurwitz.
    """

    def __init__(self, relative_degrees: Sequence[int], gains: Sequence[Sequence[float]]):
        rd = check_relative_degrees(relative_degrees)
        if not isinstance(gains, (list, tuple)) or len(gains) != len(rd):
            raise ValueError(f"gains must be {len(rd)} sequences (one per output), got {gains!r}")
        flat = [check_array(f"gains[{i}]", [k] if r == 1 and is_real(k) else k, (r,), f" (relative degree {r})")
                for i, (k, r) in enumerate(zip(gains, rd))]  # a first-order output's gain may be a number
        self.relative_degrees = rd
        self.gains_flat = np.concatenate(flat)
        self.offsets = block_offsets(rd)
        self.At = companion_matrix(rd, flat)
        eig = np.linalg.eigvals(self.At)
        if not np.all(eig.real < 0.0):
            raise ValueError(
                "gains make At non-Hurwitz (the nominal error dynamics would not be stable): "
                f"eigenvalues {np.round(eig, 6).tolist()}; for a second-order output use Kp > 0 and Kd > 0")
        self.Bt = input_matrix(rd)
        self.P = lyapunov_matrix(self.At)
        BBP = self.Bt @ self.Bt.T @ self.P
        self.stiffness_coeffs = (float(np.linalg.norm(self.At, 2)), float(np.linalg.norm(BBP, 2)))


@jit(inline="always")
def iss_control(z, v_s, b, A, Qv, E_hat, P, offsets, rdeg, u, work, piv):
    """The ISS control u = u_n + u_r (eqs. norm and case3), written into ``u``.

    Args:
        z: tracking errors, shape (n,) or longer (only the first n entries are read).
        v_s: virtual input of eq. (feedback), (m,).
        b, A, Qv: the system's b(xi) (m,), A(xi) (m, m), Q(xi, t) (p,).
        E_hat: the estimate of E, (m, p). P: Lyapunov matrix, (n, n).
        offsets, rdeg: block offsets and relative degrees, (m,) int.
        u: output (m,). work: scratch (m, m). piv: scratch (m,) int.

    Returns:
        ||Q||^2, which sets the stiffness of the closed loop.
    """
    m = b.shape[0]
    p = Qv.shape[0]
    n = P.shape[0]  # z may carry extra trailing entries (the simulator's running cost): use n = dim P
    q_sq = 0.0
    for j in range(p):
        q_sq += Qv[j] * Qv[j]
    for i in range(m):
        row = offsets[i] + rdeg[i] - 1  # (Bt^T P z)_i is row `row` of P z
        bpz = 0.0
        for j in range(n):
            bpz += P[row, j] * z[j]
        eq = 0.0
        for j in range(p):
            eq += E_hat[i, j] * Qv[j]
        u[i] = v_s[i] - b[i] - bpz * q_sq - eq
    if m == 2:  # closed form: the common case (two outputs), a third of the cost of the LU below
        r0, r1 = u[0], u[1]
        inv_det = 1.0 / (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0])
        u[0] = (A[1, 1] * r0 - A[0, 1] * r1) * inv_det
        u[1] = (A[0, 0] * r1 - A[1, 0] * r0) * inv_det
        return q_sq
    for i in range(m):
        for j in range(m):
            work[i, j] = A[i, j]
    lu_factor(work, piv)
    lu_solve(work, piv, u)
    return q_sq
