"""The engine's data: the kernel's typed bundles, the trial statuses, the identifier laws, Rodas4.

Importing this module compiles nothing. Arrays are float64 unless marked int (int64); n states,
m outputs, p regressors, d parameters, N the length of the integrated vector (n + 1 for [z, J]),
B the trials of one call. A kernel call takes a few bundles, each a namedtuple (numba types it
by its fields, so a bundle's class and the dimensions of its arrays are its compiled type):

- ``Problem``: the closed loop's constants (``Model``) and the B trials (estimates, initial
  states, noise seeds);
- ``Options``: the integrator's and the measurement's settings, scalars;
- ``Limits`` (or None): sampled-data control and input limits;
- ``Adaptive`` (or None): the identifier (``Identifier``) and the plant (``Plant``) of an
  adapting trial;
- ``Output`` and ``Records``: what the trials write.

A bundle that is None is not compiled in: the kernel's hooks branch on ``limits is None`` and
``adapt is None``, which numba decides at compile time, so a plain trial's compiled code holds
neither the sampled-data nor the identifier's code (each kind of trial compiles on first use).
"""

from collections import namedtuple
from enum import IntEnum

import numpy as np


class TrialStatus(IntEnum):
    """How a trial ended; the kernel writes these integers.

    OK: reached t_final. DIVERGED: some |z_j| above ``divergence_threshold``, or the state or the
    closed loop's vector field not finite (e.g. a singular A(xi)). MAX_STEPS: ``max_steps``
    accepted steps, or ``ATTEMPTS_PER_STEP * max_steps`` step attempts (accepted and rejected),
    before t_final. RECORD_FULL: internal, never returned (records have room for every step).
    STEP_UNDERFLOW: steps rejected below ``STEP_FLOOR * t_final`` with finite error estimates
    (``rtol``/``atol`` out of reach of double precision for the scale of z or J). COST_OVERFLOW:
    the cost J overflowed while z stayed finite (huge ``cost_weight``). MEASUREMENT_OVERFLOW: the
    measured (noisy) cost is not finite (huge ``noise_std``). MODEL_ERROR: the system's compiled
    functions raised an exception. TIME_LIMIT: the trial ran longer than its ``time_limit`` s of
    wall-clock time (a guard against pathological settings; unlike the others it depends on the
    machine).
    """

    OK = 0
    DIVERGED = 1
    MAX_STEPS = 2
    RECORD_FULL = 3
    STEP_UNDERFLOW = 4
    COST_OVERFLOW = 5
    MEASUREMENT_OVERFLOW = 6
    MODEL_ERROR = 7
    TIME_LIMIT = 8


STATUS_NAMES = tuple(s.name.lower() for s in TrialStatus)
"""``TrialResult.status`` is ``STATUS_NAMES[code]``: "ok", "diverged", ..."""

ATTEMPTS_PER_STEP = 4  # step attempts (accepted and rejected) allowed per step of the max_steps budget
TIME_CHECK_EVERY = 16  # the wall clock is read every this many step attempts (and at the first)
STEP_FLOOR = 1e-12  # smallest step, as a fraction of t_f

LAW_OFF = 0             # no identifier: theta_hat stays at its initial value (model error only)
LAW_FILTERS = 1         # the swapping filters run, theta_hat stays (data for a batch learner)
LAW_GRADIENT = 2        # normalised gradient update with projection
LAW_LEAST_SQUARES = 3   # normalised least-squares update (Gamma a state) with projection

Model = namedtuple("Model", "params dref rdeg offs K P W true_E")
Model.__doc__ = """The closed loop's constants (all but the controller's estimate E_hat).

params: the system's parameters (any length). dref: (m, r_max + 1, K) reference table, [i, d, k]
the coefficient of t^k in output i's d-th derivative. rdeg, offs: (m,) int relative degrees and
block offsets in z. K: (n,) gains in state order (1/s^r). P: (n, n) Lyapunov matrix. W: (n, n)
cost weight. true_E: (m, p) the plant's E (the controller never reads it)."""

Problem = namedtuple("Problem", "model E_hat y0 seed")
Problem.__doc__ = """B trials of one closed loop: model (``Model``), E_hat (B, m, p) the controller's
estimates (zeros for an adapting trial, whose estimate is a state), y0 (B, N) the initial
vectors (z(0), J = 0 and an adapting trial's identifier states, see ``adaptive_layout``), seed
(B,) int the measurement noise's seeds, in [0, 2^32)."""

Options = namedtuple("Options", "t_final rtol atol first_step max_step z_limit noise_std sample_dt n_samples "
                                "max_steps time_limit record")
Options.__doc__ = """A trial's settings, scalars (float unless marked): t_final (s); rtol, atol the
error control's tolerances (atol in the units of z and J); first_step, max_step (s); z_limit the
divergence threshold (units of z); noise_std the measurement noise on z (0: no measured cost);
sample_dt the measurement interval (s); n_samples (int, >= 2) samples at k sample_dt for
k < n_samples - 1 and at t_final; max_steps (int) the step budget (at most ATTEMPTS_PER_STEP
times as many attempts); time_limit the wall-clock budget (s, inf: none); record (bool) whether
the first trial of the call writes every accepted step into ``Records``."""

Limits = namedtuple("Limits", "u_max control_dt noise_in_loop")
Limits.__doc__ = """Sampled-data control and input limits: u_max (m,) the plant's limits on |u_i|
(inf: none); control_dt the hold interval, s (0: continuous control, only the limits apply);
noise_in_loop (bool) whether the controller's samples carry the measurement noise."""

Identifier = namedtuple("Identifier", "basis low high gain law filter_pole normalisation")
Identifier.__doc__ = """The identifier's constants. basis (d, m, p): E(theta) = sum_k theta_k B_k;
low, high (d,): the parameter box of the projection; gain (d, d): Gamma of the gradient law; law:
a ``LAW_*`` int; filter_pole: a0 > 0 of the swapping filters' A_0 = -a0 I, 1/s; normalisation:
nu >= 0 of the normalising signal 1 + nu tr(Omega^T Gamma Omega)."""

Plant = namedtuple("Plant", "params viscous coulomb coulomb_speed distinct")
Plant.__doc__ = """The plant where it differs from the controller's model: params (the system's
constants of the plant, e.g. with a payload), viscous, coulomb (m,): friction on input i,
tau_f,i = viscous_i v_i + coulomb_i tanh(v_i / coulomb_speed) with v_i = y_i^(r_i - 1) (the
arm's joint velocities, rad/s); distinct: whether params differ from the model's (else the
model's b, A, Q are reused)."""

Adaptive = namedtuple("Adaptive", "ident plant")
Adaptive.__doc__ = """An adapting trial's bundle: the ``Identifier`` and the ``Plant``."""

Records = namedtuple("Records", "t x f u")
Records.__doc__ = """Accepted steps of a trial: t (T,) s, x (T, N) [z, J, ...], f (T, N) their
derivative, u (T, m) control. T = 0 when not recording."""

Output = namedtuple("Output", "J J_measured status steps saturated max_abs_z final nrec")
Output.__doc__ = """What B trials write: J, J_measured (B,); status, steps (B,) int; saturated (B,)
the fraction of [0, t_f] with some input at its limit; max_abs_z (B, n) (zeros on entry); final
(B, N) the integrated vector at the end; nrec (B,) int the rows written into ``Records``."""

Tableau = namedtuple("Tableau", "a C c d gamma")
Tableau.__doc__ = """A Rosenbrock method in the form used by the kernel's driver, ``integrate``:
(I/(h gamma) - J) k_i = f(t + c_i h, y + sum_j a_ij k_j) + sum_j (C_ij / h) k_j + d_i h f_t;
y_new = y + sum_{j<S-1} a_(S-1)j k_j + k_(S-1) + k_S; error = k_S. a, C: (S, S - 1) stage
couplings; c: (S,) nodes; d: (S,) the f_t coefficients; gamma: the diagonal (float)."""

RODAS4 = Tableau(
    a=np.array([
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [1.544, 0.0, 0.0, 0.0, 0.0],
        [0.9466785280815826, 0.2557011698983284, 0.0, 0.0, 0.0],
        [3.314825187068521, 2.896124015972201, 0.9986419139977817, 0.0, 0.0],
        [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 0.0],
        [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 1.0],
    ]),
    C=np.array([
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [-5.6688, 0.0, 0.0, 0.0, 0.0],
        [-2.430093356833875, -0.2063599157091915, 0.0, 0.0, 0.0],
        [-0.1073529058151375, -9.594562251023355, -20.47028614809616, 0.0, 0.0],
        [7.496443313967647, -10.24680431464352, -33.99990352819905, 11.7089089320616, 0.0],
        [8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136, -6.058818238834054],
    ]),
    c=np.array([0.0, 0.386, 0.21, 0.63, 1.0, 1.0]),
    d=np.array([0.25, -0.1043, 0.1035, -0.0362, 0.0, 0.0]),
    gamma=0.25,
)
"""Rodas4 (Hairer and Wanner, Solving ODEs II, Sec. IV.7): L-stable, stiffly accurate, order 4
with an embedded order-3 error estimate. The kernel's one method (compiled in as constants)."""


def adaptive_layout(n, m, d, law):
    """Offsets of theta_hat, Omega_0, Omega and Gamma in the adapting trial's vector, and its length N.

    The vector is [z (n), J, theta_hat (d), Omega_0 (m), Omega (m d), Gamma (d d)], the filters
    present from LAW_FILTERS on and Gamma with LAW_LEAST_SQUARES only."""
    i_theta = n + 1
    i_omega0 = i_theta + d
    n_filters = m + m * d if law >= LAW_FILTERS else 0
    i_gamma = i_omega0 + n_filters
    N = i_gamma + (d * d if law == LAW_LEAST_SQUARES else 0)
    return i_theta, i_omega0, i_omega0 + m, i_gamma, N
