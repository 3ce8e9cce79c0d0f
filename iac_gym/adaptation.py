"""Classical model-based adaptation inside a trial: the X-swapping identifier, and plant model error.

**The identifier** (Krstic, Kanellakopoulos and Kokotovic, *Nonlinear and Adaptive Control
Design*, Wiley 1995: the modular design's x-swapping identifier with the normalised gradient and
least-squares update laws and parameter projection; the chapter on modular design, its section
on swapping identifiers. The book's equation numbers could not be checked from where this was
written, so the equations are written out in full here.) For the class
``y^(r) = b(xi) + A(xi) u + E(theta) Q(xi, t)`` with ``E(theta) = sum_k theta_k B_k``, the rows
where theta enters are those of the top derivatives: with ``x = [y_1^(r_1 - 1), ..., y_m^(r_m - 1)]``
(m,) they read ``x' = f + F^T theta`` with the known part ``f = b + A u`` (m,) and the
regressor ``F^T[i, k] = (B_k Q)_i`` (m, d). The swapping filters, with ``A_0 = -a0 I``:

    Omega_0' = A_0 (Omega_0 - x) + f,       Omega_0(0) = x(0)        (m,)
    Omega^T' = A_0 Omega^T + F^T,           Omega(0) = 0             (m, d)

make ``x - Omega_0 - Omega^T theta`` obey ``e' = A_0 e``, ``e(0) = 0``: so ``x - Omega_0 =
Omega^T theta`` exactly, a static linear regression in the filtered signals with no derivative
of the measured x. The prediction error and the update laws (normalising signal
``1 + nu tr(Omega^T Gamma Omega)``):

    eps = x - Omega_0 - Omega^T theta_hat
    gradient:       theta_hat' = Proj(Gamma Omega eps / (1 + nu tr(Omega^T Gamma Omega)))
    least squares:  theta_hat' = Proj(Gamma Omega eps / (1 + nu tr(Omega^T Gamma Omega))),
                    Gamma'     = -Gamma Omega Omega^T Gamma / (1 + nu tr(Omega^T Gamma Omega))

``Proj`` keeps theta_hat in the box: a component at a bound whose update points outwards is set
to zero (for the gradient law with ``Gamma = gamma I`` this is the Gamma-metric projection of the
book; for least squares it is the Euclidean one on the box's faces, which still keeps the
estimate in the box). The integrator also puts theta_hat back on the box after every step (it
can overshoot by the local error), and the controller always uses the estimate on the box.
KKK's nonlinear-damping term ``-lambda F^T F P`` in the filters' matrix is not used
(``lambda = 0``): the ISS controller already bounds the state, hence F.

The controller is the paper's ISS law with ``E_hat(t) = E(theta_hat(t))``; the filters, the
estimate and Gamma are extra states of the compiled trial, integrated by the same Rodas4 with
error control on every state (``iac_gym.engine.kernel.integrate``). The filters restart at each trial;
theta_hat and Gamma are the identifier's memory and carry over from one trial to the next
(``ISSBanditEnv`` does that), so that the online identifier is comparable trial for trial with
the iteration-domain learners.

**Model error** (``ModelError``): the plant may differ from the controller's model by joint
friction, ``tau_f = F_v q' + F_c tanh(q' / v_c)`` subtracted from each input (viscous and a
smoothed Coulomb term: an exact sign function would make the vector field discontinuous at
q' = 0), and by a point payload at the tip of the last link (for systems that define
``with_payload``: the two-link arm). The controller
and the identifier keep the nominal model; the true theta is then no longer what a model-based
fit converges to.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .validate import check_nonnegative_finite, check_positive_finite

LAWS = ("filters", "gradient", "least_squares")
"""The identifier's update laws: ``filters`` runs the swapping filters with theta_hat held (the
data for a batch learner), ``gradient`` and ``least_squares`` adapt theta_hat during the trial."""


@dataclass(frozen=True)
class XSwapping:
    """The X-swapping identifier's design constants (see the module docstring for the equations).

    Args:
        law: one of ``LAWS``.
        gain: gamma > 0: ``Gamma = gamma I`` for the gradient law, ``Gamma(0) = gamma I`` for
            least squares at the first trial (units of theta^2 s / (units of x)^2).
        filter_pole: a0 > 0, the filters' ``A_0 = -a0 I``, 1/s.
        normalisation: nu >= 0 of the normalising signal ``1 + nu tr(Omega^T Gamma Omega)``.

    Raises:
        ValueError: naming the argument.
    """

    law: str = "least_squares"
    gain: float = 100.0
    filter_pole: float = 1.0
    normalisation: float = 1.0

    def __post_init__(self):
        if not isinstance(self.law, str) or self.law not in LAWS:
            raise ValueError(f"law must be one of {LAWS}, got {self.law!r}")
        object.__setattr__(self, "gain", check_positive_finite("gain", self.gain))
        object.__setattr__(self, "filter_pole", check_positive_finite("filter_pole", self.filter_pole, "1/s"))
        object.__setattr__(self, "normalisation", check_nonnegative_finite("normalisation", self.normalisation))

    @property
    def law_code(self) -> int:
        """The kernel's ``LAW_*`` integer (1 filters, 2 gradient, 3 least squares)."""
        return 1 + LAWS.index(self.law)


@dataclass(frozen=True)
class ModelError:
    """What the plant has and the controller's model has not.

    Args:
        viscous: (m,) or a scalar for every input: viscous friction F_v >= 0, N m s/rad for the arm.
        coulomb: (m,) or a scalar: Coulomb friction F_c >= 0, N m.
        coulomb_speed: v_c > 0 of the smoothed Coulomb term ``F_c tanh(q' / v_c)``, rad/s.
        payload: a point mass >= 0 at the tip of the last link, kg (for a system that defines
            ``with_payload``, such as ``TwoLinkArm``).

    Raises:
        ValueError: naming the argument.
    """

    viscous: Any = 0.0
    coulomb: Any = 0.0
    coulomb_speed: float = 0.01
    payload: float = 0.0

    def __post_init__(self):
        for name in ("viscous", "coulomb"):
            value = np.atleast_1d(np.asarray(getattr(self, name), dtype=object))
            if value.ndim != 1:
                raise ValueError(f"{name} must be a number or a vector, got {getattr(self, name)!r}")
            arr = np.array([check_nonnegative_finite(name, v) for v in value], dtype=np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "coulomb_speed", check_positive_finite("coulomb_speed", self.coulomb_speed, "rad/s"))
        object.__setattr__(self, "payload", check_nonnegative_finite("payload", self.payload, "kg"))

    def friction(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """(viscous, coulomb), each (m,), for a system with m inputs."""
        out = []
        for name in ("viscous", "coulomb"):
            value = getattr(self, name)
            if value.size not in (1, m):
                raise ValueError(f"{name} must be a number or {m} numbers (one per input), got {value.tolist()}")
            out.append(np.broadcast_to(value, (m,)).astype(np.float64))
        return out[0], out[1]

    def plant_params(self, system) -> np.ndarray:
        """The plant's constants: the system's, with the payload added (``system.with_payload``)."""
        if self.payload == 0.0:
            return system.params
        try:
            return system.with_payload(self.payload).params
        except ValueError as err:
            if "payload" in str(err):
                raise
            raise ValueError(f"payload = {self.payload!r} kg gives a plant whose constants are invalid: "
                             f"{err}") from None
