"""``TwoLinkISS-v0`` and ``TwoLinkISSFull-v0``: the paper's two-link arm as presets of ``ISSBanditEnv``."""

from __future__ import annotations

import numpy as np

from ..reference import PolynomialReference, quintic_coefficients
from ..systems.two_link import TwoLinkArm
from ..validate import check_array, check_finite, check_positive_finite, check_psd_matrix
from .adapt import ISSAdaptEnv, ISSAdaptVectorEnv
from .presets import ConfiguredISSEnv
from .spec import ISSBanditSpec, entry_basis
from .vector import ISSBanditVectorEnv

ARM_CONSTANTS = ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g")
TRUE_E = ((0.3, 0.6), (0.2, -0.4))
"""The plant's E when no truth is given: the paper's first row ``(D1, D2)``, and a second row
of the same size that is not proportional to it (this package's choice: the paper has none)."""


class _Unset:
    """The default of ``true_theta`` and of its alias ``true_delta``: not given."""

    def __repr__(self) -> str:
        return "<not given: the preset's truth>"


UNSET = _Unset()


def two_link_truth(entries, true_theta=UNSET, true_delta=UNSET) -> np.ndarray:
    """The plant's true theta for the unknown ``entries`` of E, given as ``true_theta`` or as its
    alias ``true_delta`` (the paper's D1, D2); ``TRUE_E``'s entries when neither is given.

    Raises:
        ValueError: both are given, or the one given is not ``len(entries)`` finite real numbers
            (the message names the argument as it was passed).
    """
    if true_theta is not UNSET and true_delta is not UNSET:
        raise ValueError("true_theta and true_delta are the same argument (true_delta is an alias of "
                         "true_theta): pass only one of them")
    name, value = ("true_delta", true_delta) if true_delta is not UNSET else ("true_theta", true_theta)
    if value is UNSET:
        value = [TRUE_E[i][j] for i, j in entries]
    return check_array(name, value, (len(entries),), f" (one per unknown entry of E: {list(entries)})")


def two_link_spec(entries, true_theta=UNSET, Kp=(10.0, 10.0), Kd=(5.0, 5.0), Q1=None, Q2=None,
                  t_final: float = 2.0, q_final: float = 1.5, gravity: str = "paper",
                  divergence_threshold: float = 1e3, divergence_penalty: float = 1e6, rtol: float = 1e-6,
                  atol: float = 1e-8, max_steps: int | None = None, noise_std: float = 0.0,
                  measurement_rate: float = 1000.0, control_rate=None, noise_in_loop: bool = False, tau_max=None,
                  truth_schedule=None, adaptation=None, model_error=None, true_delta=UNSET, time_limit=None,
                  **arm) -> ISSBanditSpec:
    """The spec of the paper's arm with the entries ``entries`` ((i, j) of E, row-major) unknown.

    Arguments as for ``TwoLinkISSEnv`` (``true_theta``, or its alias ``true_delta``, defaults to
    ``TRUE_E``'s entries); ``arm`` holds the physical constants (m1, ..., g).
    """
    d = len(entries)
    true_theta = two_link_truth(entries, true_theta, true_delta)
    Kp = check_array("Kp", Kp, (2,), " (one per joint)")
    Kd = check_array("Kd", Kd, (2,), " (one per joint)")
    Q1 = 100.0 * np.eye(2) if Q1 is None else check_psd_matrix("Q1", Q1, (2, 2))
    Q2 = 100.0 * np.eye(2) if Q2 is None else check_psd_matrix("Q2", Q2, (2, 2))
    t_final = check_positive_finite("t_final", t_final)
    q_final = check_finite("q_final", q_final)
    constants = {name: check_positive_finite(name, value) for name, value in arm.items()}
    W = np.zeros((4, 4))
    W[0::2, 0::2] = Q1  # z = [e1, e1', e2, e2']
    W[1::2, 1::2] = Q2
    try:
        coeffs = quintic_coefficients(0.0, q_final, t_final)
    except OverflowError:  # t_final^5 beyond a float: the cost-sample bound would refuse it anyway
        raise ValueError(f"t_final must be a positive finite number of seconds small enough for the reference, "
                         f"got {t_final!r}") from None
    return ISSBanditSpec(
        system=TwoLinkArm(**constants, gravity=gravity), basis=entry_basis((2, 2), entries),
        low=-np.ones(d), high=np.ones(d), true_theta=true_theta,
        reference=PolynomialReference(np.stack([coeffs, coeffs])), gains=[(Kp[0], Kd[0]), (Kp[1], Kd[1])],
        cost_weight=W, t_final=t_final, rtol=rtol, atol=atol, max_steps=max_steps,
        divergence_threshold=divergence_threshold, divergence_penalty=divergence_penalty, noise_std=noise_std,
        measurement_rate=measurement_rate, parameter_names=[f"D{k + 1}" for k in range(d)],
        parameter_units="1/(kg m^2)", output_names=("q1", "q2"), output_units="rad",
        system_name="two-link planar arm (paper)", control_rate=control_rate, noise_in_loop=noise_in_loop,
        input_limit=tau_max, truth_schedule=truth_schedule, adaptation=adaptation, model_error=model_error,
        time_limit=time_limit)


class TwoLinkISSEnv(ConfiguredISSEnv):
    """One closed-loop trial of the two-link arm under the ISS adaptive controller, as a bandit.

    A preset like the others (``ConfiguredISSEnv``): ``build_spec`` makes its ``ISSBanditSpec``
    from the keyword arguments below (``two_link_spec``), and the info has the generic keys and
    this environment's names (``delta_hat``, ``max_abs_e_dot``, ...) as well.

    ## Description

    The environment of Benosman, Farahmand and Xia, "Learning-Based Modular Indirect Adaptive
    Control for a Class of Nonlinear Systems" (ACC 2016). A two-link planar arm,
    ``H(q) q'' + C(q, q') q' + G(q) = tau``, carries an additive uncertainty on the first joint's
    acceleration, ``q'' = H^-1 (tau - C q' - G) - E G(q)`` with ``E = [[D1, D2], [0, 0]]``: two
    gravity coefficients in one equation, which the paper says model-based estimators cannot
    separate (along this reference the regressor is persistently exciting and the X-swapping
    identifier does separate them: ``benchmarks/model_based_vs_model_free.py``). The
    controller is the paper's feedback linearisation plus Lyapunov-reconstruction robust term
    (eq. case3), ``tau = C q' + G + H (q_ref'' - Kd e' - Kp e) - H (Bt^T P z ||G||^2 - E_hat G)``,
    which keeps the tracking error input-to-state stable with respect to ``E - E_hat``.

    Each ``step`` is one learning iteration: the action is the estimate ``(D_hat1, D_hat2)``, the
    arm tracks the reference for ``t_final`` seconds from rest at ``q = 0``, and the reward is the
    negative tracking cost (eq. cost). The episode then ends: a learner (extremum seeking, GP-UCB,
    an RL agent) improves its estimate across episodes. The controller only ever sees the
    estimate; the true parameters act in the plant alone.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: ``(D_hat1, D_hat2)``, so ``E_hat = [[D_hat1, D_hat2], [0, 0]]``
    (in 1/(kg m^2): ``E G(q)`` is an angular acceleration and ``G`` a torque; the paper gives no
    unit). Actions outside the box are
    clipped to it (``info["clipped"]``); anything but two finite real numbers (NaN/inf, a wrong
    shape, complex, strings, booleans, dates) raises ``ValueError``.

    ## Observation Space

    ``Box(-1, 1, (1,), float32)``, always ``[0.0]``: a bandit has no state.

    ## Rewards

    ``-J`` with ``J = int_0^tf (q - q_ref)^T Q1 (q - q_ref) + (q' - q_ref')^T Q2 (q' - q_ref') dt``
    (rad^2 s, weighted). With the defaults ``J`` is about 1.25 at ``E_hat = 0`` and 0 at the true
    value. A trial whose state leaves ``|e| <= divergence_threshold`` (or becomes non-finite) stops
    and returns ``-divergence_penalty`` with ``info["diverged"] = True``; rewards are never NaN.

    With ``noise_std > 0`` the cost is computed from noisy measurements: the angle and velocity
    errors are sampled at ``measurement_rate`` Hz (cubic Hermite interpolation between the
    integrator's steps), each sample gets independent Gaussian noise of standard deviation
    ``noise_std`` (rad, rad/s), and J is the trapezoid sum of the noisy samples' weighted
    squares (``info["J_noiseless"]`` keeps the exact J). Each step draws the trial's noise seed
    from ``self.np_random``. The controller's
    feedback is unaffected: it uses the true state (the noise models the learner's measurement
    of performance; noise inside the loop would need a stochastic integrator).

    ## Starting State

    Every trial starts at rest, ``q = q' = 0``, on the reference. The measurement noise is the
    only randomness; it comes from ``self.np_random``, seeded by ``reset(seed=...)``.

    ## Episode End

    ``terminated = True`` after the single step; never truncated.

    ## Info

    ``J`` (float, the cost; the penalty if diverged), ``theta_hat`` and ``delta_hat`` (2,) (the
    estimate applied, after clipping, under both names), ``clipped``, ``diverged``, ``status``
    ("ok" or why the trial stopped: "diverged", "max_steps", "time_limit", ...; see
    ``iac_gym.simulate.TrialStatus``), ``max_abs_e`` and ``final_e`` (rad, per joint),
    ``max_abs_e_dot`` and ``final_e_dot`` (rad/s, per joint), ``max_abs_z`` and ``final_z`` (4,)
    (all errors, ``z = [e1, e1', e2, e2']``), ``n_steps`` (integrator steps); with noise
    ``J_noiseless``, with ``tau_max`` ``saturated_fraction``, with ``adaptation`` or
    ``model_error`` ``theta_final`` (and, recorded, ``estimates``; see ``ISSBanditEnv``). When
    ``record_trajectory=True`` or ``render_mode="rgb_array"``, ``trajectory``: a dict of arrays
    ``t`` (T,) s, ``q``, ``q_dot``, ``q_ref``, ``q_dot_ref`` (T, 2) rad and rad/s, ``tau`` (T, 2)
    N m, ``cost`` (T,), and the generic ``xi``, ``xi_ref`` (T, 4), ``y``, ``y_ref``, ``u`` (T, 2).

    ## Arguments

    ```python
    gym.make("TwoLinkISS-v0", true_theta=(0.3, 0.6), Kp=(10.0, 10.0), Kd=(5.0, 5.0),
             Q1=100 * np.eye(2), Q2=100 * np.eye(2), t_final=2.0, q_final=1.5)
    ```

    - ``true_theta`` (alias ``true_delta``, the paper's name): the plant's (D1, D2). Default
      (0.3, 0.6), the paper's. Pass one of the two names, not both.
    - ``Kp``, ``Kd``: per-joint proportional (1/s^2) and derivative (1/s) gains; both > 0 for
      a Hurwitz ``At``. Defaults (10, 10) and (5, 5) (the paper gives none).
    - ``Q1``, ``Q2``: 2x2 symmetric PSD cost weights on the angle and velocity errors. Default
      ``100 I``, which puts J near 1 at ``E_hat = 0`` so that the paper's MES gains work.
    - ``t_final``: trial length tf, s (> 0). Default 2.0. ``q_final``: both joints' final
      reference angle, rad. Default 1.5. The reference is the rest-to-rest quintic.
    - ``m1``, ``m2`` (kg), ``l1``, ``l2``, ``lc1``, ``lc2`` (m), ``I1``, ``I2`` (kg m^2),
      ``g`` (m/s^2): the arm, default the paper's 10.5, 5.5, 1.1, 1.1, 0.5, 0.5, 11/12, 5.5/12,
      9.8. All must be positive.
    - ``gravity``: ``"paper"`` (G1 as printed, with l2) or ``"textbook"`` (with lc2).
    - ``render_mode``: None or ``"rgb_array"`` (a plot of the last trial).
    - ``record_trajectory``: put the time series in ``info`` (default False: faster steps).
    - ``divergence_threshold``: bound on every |error| (rad, rad/s), default 1e3.
    - ``divergence_penalty``: cost reported for a diverged trial, default 1e6.
    - ``rtol``, ``atol``, ``max_steps``: integrator tolerances and step budget (see
      ``iac_gym.simulate.TrialSimulator``); defaults 1e-6, 1e-8 and None: 100000 steps, plus one
      per hold interval with a ``control_rate``.
    - ``time_limit``: the wall-clock budget of a trial, s; default None (60 s), inf for none. A
      trial running longer stops with status "time_limit" (a diverged trial).
    - ``noise_std``: standard deviation of the measurement noise on q (rad) and q' (rad/s)
      used for the cost; default 0 (exact J). ``measurement_rate``: its sampling rate, Hz,
      default 1000.
    - ``control_rate``: None (default, continuous control) or the sampled-data controller's
      rate, Hz: it measures the state at that rate and holds its torque in between.
      ``noise_in_loop``: with a control rate, the controller's samples carry the
      ``noise_std`` noise too (default False).
    - ``tau_max``: None (default) or the joints' torque limits, N m (a number or two): the
      torque is clipped to them; ``info["saturated_fraction"]`` is the fraction of the trial
      with a joint at its limit.
    - ``truth_schedule``: None (default) or an ``iac_gym.envs.drift`` schedule
      (``StepChange``, ``RandomWalk``, ``RandomDraw``) that changes the true ``(D1, D2)``
      from trial to trial; ``reset(options={"true_theta": ...})`` sets it explicitly.
    - ``adaptation``: None (default, the paper's bandit) or an ``iac_gym.adaptation.XSwapping``:
      the classical X-swapping identifier adapts E_hat during the trial from the action; the
      info adds ``theta_final``, and ``estimates`` when recorded (see ``ISSBanditEnv``).
    - ``model_error``: None (default) or an ``iac_gym.adaptation.ModelError``: joint friction
      (viscous, Coulomb) and a payload at the tip of link 2 that the controller's model lacks.

    ## Version History

    * v0: initial version (``noise_std`` added, default 0, without changing noiseless results;
      a preset of ``ISSBanditEnv`` with bitwise the same rewards).
    """

    UNKNOWN_ENTRIES = ((0, 0), (0, 1))
    """The entries of E the action estimates, in the action's order (row-major); the default truth
    is ``TRUE_E`` at these entries."""

    info_views = {"delta_hat": ("theta_hat", slice(None)),  # z = [e1, e1', e2, e2']: the rates at 1::2
                  "max_abs_e_dot": ("max_abs_z", slice(1, None, 2)), "final_e_dot": ("final_z", slice(1, None, 2))}
    trajectory_views = {"q": ("xi", slice(0, None, 2)), "q_dot": ("xi", slice(1, None, 2)),
                        "q_ref": ("xi_ref", slice(0, None, 2)), "q_dot_ref": ("xi_ref", slice(1, None, 2)),
                        "tau": ("u", slice(None))}  # u is tau for the arm

    @classmethod
    def build_spec(cls, true_theta=UNSET, Kp=(10.0, 10.0), Kd=(5.0, 5.0), Q1=None, Q2=None, t_final: float = 2.0,
                   q_final: float = 1.5, m1: float = 10.5, m2: float = 5.5, l1: float = 1.1, l2: float = 1.1,
                   lc1: float = 0.5, lc2: float = 0.5, I1: float = 11.0 / 12.0, I2: float = 5.5 / 12.0,
                   g: float = 9.8, gravity: str = "paper", divergence_threshold: float = 1e3,
                   divergence_penalty: float = 1e6, rtol: float = 1e-6, atol: float = 1e-8, max_steps=None,
                   noise_std: float = 0.0, measurement_rate: float = 1000.0, control_rate=None,
                   noise_in_loop: bool = False, tau_max=None, truth_schedule=None, adaptation=None, model_error=None,
                   true_delta=UNSET, time_limit=None) -> ISSBanditSpec:
        """The spec of these arguments (see the class docstring), for the entries ``UNKNOWN_ENTRIES``."""
        return two_link_spec(cls.UNKNOWN_ENTRIES, true_theta, Kp=Kp, Kd=Kd, Q1=Q1, Q2=Q2, t_final=t_final,
                             q_final=q_final, gravity=gravity, divergence_threshold=divergence_threshold,
                             divergence_penalty=divergence_penalty, rtol=rtol, atol=atol, max_steps=max_steps,
                             noise_std=noise_std, measurement_rate=measurement_rate, m1=m1, m2=m2, l1=l1, l2=l2,
                             lc1=lc1, lc2=lc2, I1=I1, I2=I2, g=g, control_rate=control_rate,
                             noise_in_loop=noise_in_loop, tau_max=tau_max, truth_schedule=truth_schedule,
                             adaptation=adaptation, model_error=model_error, true_delta=true_delta,
                             time_limit=time_limit)


class TwoLinkISSFullEnv(TwoLinkISSEnv):
    """The paper's two-link arm with all four entries of E unknown (``TwoLinkISSFull-v0``, d = 4).

    ## Description

    The arm of ``TwoLinkISS-v0`` (Benosman, Farahmand and Xia, ACC 2016, Sec. "Two-link
    Manipulator Example"), ``H(q) q'' + C(q, q') q' + G(q) = tau``, with the uncertainty of
    their eq. (uncertain_robot) on both joints' accelerations,
    ``q'' = H^-1 (tau - C q' - G) - E G(q)``, ``E = [[D1, D2], [D3, D4]]``: the general law of the
    paper's Sec. "Adaptive Controller Design" estimates every entry of E (m^2 = 4 parameters),
    while its example fixes the second row at 0. The controller is the same ISS law,
    ``tau = C q' + G + H (q_ref'' - Kd e' - Kp e) - H (Bt^T P z ||G||^2 - E_hat G)``.

    True values: ``(D1, D2) = (0.3, 0.6)``, the paper's; ``(D3, D4) = (0.2, -0.4)`` is this
    package's choice (the paper has no second row): of the first row's magnitude, so that both
    joints' errors matter in J, inside the box, and not proportional to the first row, so that
    the second joint's uncertainty is not a rescaled copy of the first's.

    ## Action Space

    ``Box(-1, 1, (4,), float32)``: ``(D_hat1, D_hat2, D_hat3, D_hat4)``, ``E_hat`` row-major
    (in 1/(kg m^2): E multiplies the gravity torques G, N m, to give accelerations, rad/s^2).
    Clipped to the box (``info["clipped"]``); anything but four finite real numbers raises
    ``ValueError``.

    ## Observation Space

    ``Box(-1, 1, (1,), float32)``, always ``[0.0]``.

    ## Rewards

    ``-J``, ``J = int_0^tf e^T Q1 e + e'^T Q2 e' dt`` as in ``TwoLinkISS-v0`` (about 1.78 at
    ``E_hat = 0`` with the defaults; 0 at the truth); a diverged trial gives
    ``-divergence_penalty``.

    ## Starting State

    At rest on the reference, ``q = q' = 0``; measurement noise (if any) from ``self.np_random``.

    ## Episode End

    ``terminated = True`` after the single step; never truncated.

    ## Info

    As ``TwoLinkISS-v0``: ``J``, ``theta_hat`` and ``delta_hat`` (4,), ``clipped``, ``diverged``,
    ``status``, ``max_abs_e``, ``final_e`` (rad), ``max_abs_e_dot``, ``final_e_dot`` (rad/s) per
    joint, ``max_abs_z``, ``final_z`` (4,), ``n_steps``, and the ``trajectory`` on request.

    ## Arguments

    Those of ``TwoLinkISS-v0`` (gains ``Kp``, ``Kd`` in 1/s^2, 1/s; weights ``Q1``, ``Q2``;
    ``t_final`` s; ``q_final`` rad; the arm's ``m1, m2`` kg, ``l1, l2, lc1, lc2`` m,
    ``I1, I2`` kg m^2, ``g`` m/s^2; ``gravity``; ``render_mode``; ``record_trajectory``;
    ``divergence_threshold`` rad, rad/s; ``divergence_penalty``; ``rtol``, ``atol``,
    ``max_steps``; ``noise_std`` rad, rad/s; ``measurement_rate`` Hz), except ``true_theta``
    (alias ``true_delta``): four entries ``(D1, D2, D3, D4)``, default ``(0.3, 0.6, 0.2, -0.4)``.

    ## Version History

    * v0: initial version.
    """

    UNKNOWN_ENTRIES = ((0, 0), (0, 1), (1, 0), (1, 1))


class TwoLinkISSVectorEnv(ISSBanditVectorEnv):
    """The batched ``TwoLinkISS-v0`` (``gym.make_vec("TwoLinkISS-v0", num_envs=N, **kwargs)``)."""

    env_class = TwoLinkISSEnv


class TwoLinkISSFullVectorEnv(ISSBanditVectorEnv):
    """The batched ``TwoLinkISSFull-v0``."""

    env_class = TwoLinkISSFullEnv


class TwoLinkISSAdaptEnv(ISSAdaptEnv):
    """``TwoLinkISSAdapt-v0``: K trials of the paper's arm with (D1, D2) drawn at every reset.

    The arm, controller, action, reward and trial of ``TwoLinkISS-v0``; the episode, observation
    and truth of ``ISSAdaptEnv``. Observation (9,): ``[log10(J) / 6, tanh(max|e1| / s),
    tanh(max|e2| / s), tanh(e1(tf) / s), tanh(e2(tf) / s), D_hat1, D_hat2, diverged, k / K]``
    (s = ``error_scale``, rad), each clipped to [-1, 1].

    ## Arguments

    - ``n_trials``: K, trials per episode (default 10).
    - ``truth_low``, ``truth_high``: the box of (D1, D2)'s draw, default ``(-1, -1)``, ``(1, 1)``.
    - ``error_scale``: rad, default 0.1 (see the observation).
    - every argument of ``TwoLinkISS-v0`` that configures the trial (gains, weights, arm,
      integrator, noise, ``control_rate``, ``noise_in_loop``, ``tau_max``); ``true_theta`` (alias
      ``true_delta``) is the fallback truth only (each reset draws one).
    """

    def __init__(self, n_trials: int = 10, truth_low=None, truth_high=None, error_scale: float = 0.1,
                 true_theta=UNSET, **kwargs):
        for name in ("render_mode", "record_trajectory", "truth_schedule"):
            if kwargs.get(name):
                raise ValueError(f"{name} is not supported by the episodic env")
            kwargs.pop(name, None)
        spec = TwoLinkISSEnv.spec_of({"true_theta": true_theta, **kwargs}, ("n_trials", "truth_low", "truth_high",
                                                                            "error_scale"), type(self).__name__)
        super().__init__(spec, n_trials=n_trials, truth_low=truth_low, truth_high=truth_high,
                         error_scale=error_scale)


class TwoLinkISSAdaptVectorEnv(ISSAdaptVectorEnv):
    """The vector ``TwoLinkISSAdapt-v0``."""

    env_class = TwoLinkISSAdaptEnv
