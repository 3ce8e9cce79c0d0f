"""The engine's data layout: option indices, statuses, identifier laws and record types.

Importing this module compiles nothing. Arrays are float64 unless marked int (int64); n states,
m outputs, p regressors, d parameters, N the length of the integrated vector (n + 1 for [z, J]).
A trial's options travel in flat arrays indexed by the constants below (``opts[T_FINAL]``,
``iopts[MAX_STEPS]``, ``sopts[CONTROL_DT]``); statuses are the ``STATUS_*`` integers, mirrored by
``iac_gym.simulate.TrialStatus``.
"""

from collections import namedtuple

# opts (float64, length N_OPTS): the trial's real-valued options.
T_FINAL = 0      # trial length t_f, s
RTOL = 1         # relative tolerance of the error control
ATOL = 2         # absolute tolerance, in the units of z and J
FIRST_STEP = 3   # initial step, s
MAX_STEP = 4     # largest step, s
Z_LIMIT = 5      # divergence threshold: a trial with any |z_j| above it stops (units of z)
NOISE_STD = 6    # standard deviation of the measurement noise on z; 0: no measured cost
SAMPLE_DT = 7    # measurement sampling interval, s (used when NOISE_STD > 0)
TIME_LIMIT = 8   # wall-clock budget of the trial, s (STATUS_TIME_LIMIT when exceeded; inf: none)
N_OPTS = 9

# iopts (int64, length N_IOPTS): the trial's integer options.
MAX_STEPS = 0    # step budget: a trial needing more accepted steps, or more than ATTEMPTS_PER_STEP
                 # times as many step attempts (accepted and rejected), stops (STATUS_MAX_STEPS)
RECORD = 1       # 1: write every accepted step into Records (STATUS_RECORD_FULL when full), 0: no
N_SAMPLES = 2    # measurement samples, at k * SAMPLE_DT for k < N_SAMPLES - 1 and at t_f (>= 2)
NOISE_SEED = 3   # seed of numba's generator for the measurement noise, in [0, 2^32)
N_IOPTS = 4

# Trial statuses (mirrored by iac_gym.simulate.TrialStatus; a test checks that they agree).
STATUS_OK = 0               # reached t_f
STATUS_DIVERGED = 1         # some |z_j| above Z_LIMIT, or the state or the vector field not finite
STATUS_MAX_STEPS = 2        # MAX_STEPS accepted steps, or ATTEMPTS_PER_STEP * MAX_STEPS attempts, before t_f
STATUS_RECORD_FULL = 3      # Records full (the simulator sizes them for MAX_STEPS + 1 rows: never returned)
STATUS_STEP_UNDERFLOW = 4   # steps rejected below STEP_FLOOR * t_f with finite error estimates
STATUS_COST_OVERFLOW = 5    # the running cost J not finite while z is
STATUS_MEASUREMENT_OVERFLOW = 6  # the measured (noisy) cost not finite
STATUS_MODEL_ERROR = 7      # the system's compiled functions raised an exception
STATUS_TIME_LIMIT = 8       # the trial ran longer than TIME_LIMIT s of wall-clock time

ATTEMPTS_PER_STEP = 4  # step attempts (accepted and rejected) allowed per step of the MAX_STEPS budget
TIME_CHECK_EVERY = 16  # the wall clock is read every this many step attempts (and at the first)

STEP_FLOOR = 1e-12  # smallest step, as a fraction of t_f

Model = namedtuple("Model", "params dref rdeg offs K P W true_E")
Model.__doc__ = """The closed loop's constants (all but the controller's estimate E_hat).

params: the system's parameters (any length). dref: (m, r_max + 1, K) reference table, [i, d, k]
the coefficient of t^k in output i's d-th derivative. rdeg, offs: (m,) int relative degrees and
block offsets in z. K: (n,) gains in state order (1/s^r). P: (n, n) Lyapunov matrix. W: (n, n)
cost weight. true_E: (m, p) the plant's E (the controller never reads it)."""

Tableau = namedtuple("Tableau", "a C c d gamma")
Tableau.__doc__ = """A Rosenbrock method in the form used by ``integrate`` (see simulate.py).

a, C: (S, S - 1) stage couplings; c: (S,) nodes; d: (S,) the f_t coefficients; gamma: the
diagonal (float)."""

Records = namedtuple("Records", "t x f u")
Records.__doc__ = """Accepted steps of a trial: t (T,) s, x (T, N) [z, J], f (T, N) their
derivative, u (T, m) control. T = 0 when not recording."""

Output = namedtuple("Output", "J J_measured status steps saturated max_abs_z final")
Output.__doc__ = """Outputs of ``trial_batch`` for B trials: J, J_measured (B,); status, steps (B,)
int; saturated (B,) the fraction of [0, t_f] with some input at its limit; max_abs_z (B, n);
final (B, N) the integrated vector at the end ([z, J] and an adapting trial's states)."""

# sopts (float64, length N_SOPTS): the options of sampled-data control and input limits.
CONTROL_DT = 0     # hold interval, s; 0: continuous control (then only the limits apply)
NOISE_IN_LOOP = 1  # 1.0: the controller samples z + N(0, NOISE_STD^2) noise (needs CONTROL_DT > 0)
N_SOPTS = 2
# u_max (float64, (m,)): the plant's input limits, |u_i| <= u_max[i] (inf: none).

LAW_OFF = 0             # no identifier: theta_hat stays at its initial value (model error only)
LAW_FILTERS = 1         # the swapping filters run, theta_hat stays (data for a batch learner)
LAW_GRADIENT = 2        # normalised gradient update with projection
LAW_LEAST_SQUARES = 3   # normalised least-squares update (Gamma a state) with projection

Identifier = namedtuple("Identifier", "basis low high gain law filter_pole normalisation")
Identifier.__doc__ = """The identifier's constants. basis (d, m, p): E(theta) = sum_k theta_k B_k;
low, high (d,): the parameter box of the projection; gain (d, d): Gamma of the gradient law; law:
a ``LAW_*`` int; filter_pole: a0 > 0 of the swapping filters' A_0 = -a0 I, 1/s; normalisation:
nu >= 0 of the normalising signal 1 + nu tr(Omega^T Gamma Omega)."""

Plant = namedtuple("Plant", "params viscous coulomb coulomb_speed distinct")
Plant.__doc__ = """The plant where it differs from the controller's model: params (the system's
constants of the plant, e.g. with a payload), viscous, coulomb (m,): friction on input i,
tau_f,i = viscous_i v_i + coulomb_i tanh(v_i / coulomb_speed) with v_i = y_i^(r_i - 1) (the
arm's joint velocities, rad/s); distinct: 1 if params differ from the model's (else the model's
b, A, Q are reused)."""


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
