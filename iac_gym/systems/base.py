"""The paper's class of systems, seen through its input-output linearisation.

A system of the class (Benosman, Farahmand, Xia 2016, Sec. "Adaptive Controller Design")
is written in its linearised coordinates ``xi = [xi^1, ..., xi^m]`` with
``xi^i = [y_i, y_i', ..., y_i^(r_i - 1)]`` (so ``n = sum(r_i)`` states) and obeys

    y^(r) = b(xi) + A(xi) u + E Q(xi, t),

where ``E`` (m x p) holds the unknown constant parameters and ``Q(xi, t)`` is in R^p (the
paper writes p = m; its Theorem uses only ``||E - E_hat||`` and ``||Q||``, so any p works, and
p > m admits several uncertainties acting on one output). A system supplies ``b``, ``A`` and
``Q`` through one compiled function; the controller and the simulator need nothing else, so a
new system is a new subclass and no change elsewhere.
"""

from __future__ import annotations

import re
from typing import Callable

import numba
import numpy as np

from ..contract import SYSTEM_SIGNATURE
from ..engine.cache import is_package_function


class ControlAffineSystem:
    """Base class for systems of the paper's class.

    Subclasses set:

    - ``relative_degrees``: tuple of ints ``(r_1, ..., r_m)``, each >= 1.
    - ``affine_terms``: a function ``affine_terms(xi, t, params, b_out, A_out, Q_out) -> None``
      that writes ``b(xi)`` (shape ``(m,)``), ``A(xi)`` (``(m, m)``, non-singular) and
      ``Q(xi, t)`` (``(p,)``) into the output arrays without allocating, in the subset of
      Python that numba compiles (a plain function or a ``numba.njit`` one). ``xi`` may be
      longer than ``n``: read only its first ``n`` entries. The compiled trial calls it
      through a function pointer, so a new system compiles only this function (in memory,
      once per process; see ``system_terms``).
    - ``params``: 1-D float64 array handed to ``affine_terms`` (physical constants).
    - ``regressor_dim`` (optional): the length p of ``Q(xi, t)``; the default None means p = m.

    The true ``E`` is not part of the system object: the plant receives it per trial and the
    controller never sees it.
    """

    relative_degrees: tuple[int, ...] = ()
    regressor_dim: int | None = None
    affine_terms: Callable[..., None]
    params: np.ndarray

    @property
    def n_outputs(self) -> int:
        """Number of outputs m (and of inputs: A is m x m)."""
        return len(self.relative_degrees)

    @property
    def n_regressors(self) -> int:
        """Length p of Q(xi, t), the number of columns of E (m x p)."""
        return self.n_outputs if self.regressor_dim is None else int(self.regressor_dim)

    @property
    def n_states(self) -> int:
        """Dimension n = sum(r_i) of the linearised state xi."""
        return int(sum(self.relative_degrees))

    def with_payload(self, payload: float) -> "ControlAffineSystem":
        """This system carrying a point mass ``payload`` (kg) at its tip (for a plant with model
        error, ``iac_gym.adaptation.ModelError``). Systems that define a payload override this.

        Raises:
            ValueError: always, for a system that has no payload.
        """
        raise ValueError(f"payload is not defined for {type(self).__name__} (it does not override with_payload)")

    def evaluate(self, xi: np.ndarray, t: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(b, A, Q)`` at one point (a convenience for tests and plots, not the hot path)."""
        m = self.n_outputs
        xi = np.ascontiguousarray(xi, dtype=np.float64)
        if xi.shape != (self.n_states,):
            raise ValueError(f"xi must have shape ({self.n_states},), got {xi.shape}")
        b, A, Q = np.zeros(m), np.zeros((m, m)), np.zeros(self.n_regressors)
        system_terms(type(self).affine_terms)(xi, float(t), self.params, b, A, Q)
        return b, A, Q


def entry_basis(shape: tuple[int, int], entries) -> np.ndarray:
    """Basis matrices that each select one entry of E: ``B_k[entries[k]] = 1``, shape (d, m, p), so
    that ``E(theta) = sum_k theta_k B_k`` puts theta_k at ``entries[k]`` = (i, j)."""
    basis = np.zeros((len(entries), *shape))
    for k, (i, j) in enumerate(entries):
        basis[k, i, j] = 1.0
    return basis


_SYSTEM_FUNCTIONS: dict = {}


def compile_failure(exc: BaseException) -> str:
    """Why numba could not compile a system's function for ``SYSTEM_SIGNATURE``: its message's first
    two lines, without numba's terminal colours."""
    lines = [line.strip() for line in re.sub(r"\x1b\[[0-9;]*m", "", str(exc)).splitlines() if line.strip()]
    return (f"numba cannot compile it for float64 arrays xi, params, b, Q (1-d, C order), A (2-d) and a float t: "
            f"{' '.join(lines[:2]) if lines else type(exc).__name__}")


def system_terms(func):
    """The function the engine calls for a system's ``affine_terms``.

    The package's own systems' functions (made by ``iac_gym.engine.cache.jit``, cached under its
    checked rule) as they are; any other, a plain Python function or a numba dispatcher, is
    compiled here from its Python source, in memory, once per process, with numpy's error model:
    it is never read from a cache (so never stale after an edit to a helper it calls, and never
    loaded from a folder others can write), and compiling it is all a new system costs. It is
    compiled here, for ``SYSTEM_SIGNATURE``: what numba cannot compile (an undefined name, a call
    of a plain Python function, a wrong number of arguments) raises a ``ValueError`` naming
    ``affine_terms`` with numba's own reason, not a typing error from inside the kernel.

    Raises:
        ValueError: ``func`` is not a function, or numba cannot compile it for ``SYSTEM_SIGNATURE``.
    """
    py_func = getattr(func, "py_func", func)
    if not callable(py_func):
        raise ValueError(f"affine_terms must be a function, got {func!r:.100}")
    if is_package_function(func):
        return func
    if py_func not in _SYSTEM_FUNCTIONS:
        dispatcher = numba.njit(error_model="numpy")(py_func)
        try:
            dispatcher.compile(SYSTEM_SIGNATURE)
        except (numba.core.errors.NumbaError, TypeError) as exc:  # numba's typing errors, a wrong signature
            raise ValueError(f"affine_terms ({getattr(py_func, '__qualname__', py_func)!s}): {compile_failure(exc)}; "
                             f"expected a function affine_terms(xi, t, params, b, A, Q) in the subset of Python "
                             f"numba compiles that writes b (m,), A (m, m) and Q (p,) in place and returns "
                             f"nothing") from exc
        _SYSTEM_FUNCTIONS[py_func] = dispatcher
    return _SYSTEM_FUNCTIONS[py_func]

