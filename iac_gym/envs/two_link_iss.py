"""``TwoLinkISS-v0``, ``TwoLinkISSFull-v0`` and ``TwoLinkISSAdapt-v0``: the paper's two-link arm as presets."""

from __future__ import annotations

from ..systems.two_link import ALL_ENTRIES, PAPER_ENTRIES, two_link_defaults
from .adapt import ISSAdaptEnv, ISSAdaptVectorEnv
from .presets import ConfiguredISSEnv
from .vector import ISSBanditVectorEnv

LABELS = dict(parameter_units="1/(kg m^2)", output_names=("q1", "q2"), output_units="rad",
              system_name="two-link planar arm (paper)")


class TwoLinkISSEnv(ConfiguredISSEnv):
    """One closed-loop trial of the two-link arm under the ISS adaptive controller, as a bandit.

    A preset like the others (``ConfiguredISSEnv``): ``build_spec`` makes its ``ISSBanditSpec``
    from the keyword arguments below (``two_link_spec``), and the info has the generic keys and
    this environment's names (``max_abs_e_dot``, the trajectory's ``q``, ``tau``, ...) as well.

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

    Each ``step`` is one learning iteration: the action is the estimate ``theta_hat`` of ``(D1, D2)``, the
    arm tracks the reference for ``t_final`` seconds from rest at ``q = 0``, and the reward is the
    negative tracking cost (eq. cost). The episode then ends: a learner (extremum seeking, GP-UCB,
    an RL agent) improves its estimate across episodes. The controller only ever sees the
    estimate; the true parameters act in the plant alone.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: ``theta_hat``, the estimate of ``(D1, D2)``, so
    ``E_hat = [[theta_hat_1, theta_hat_2], [0, 0]]`` (in 1/(kg m^2): ``E G(q)`` is an angular
    acceleration and ``G`` a torque; the paper gives no unit). Actions outside the box are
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

    ``J`` (float, the cost; the penalty if diverged), ``theta_hat`` (2,) (the estimate applied,
    after clipping), ``clipped``, ``diverged``, ``status``
    ("ok" or why the trial stopped: "diverged", "max_steps", "time_limit", ...; see
    ``iac_gym.simulate.TrialStatus``), ``max_abs_e`` and ``final_e`` (rad, per joint),
    ``max_abs_e_dot`` and ``final_e_dot`` (rad/s, per joint), ``max_abs_z`` and ``final_z`` (4,)
    (all errors, ``z = [e1, e1', e2, e2']``), ``n_steps`` (integrator steps); with noise
    ``J_noiseless``, with ``input_limit`` ``saturated_fraction``, with ``adaptation`` or
    ``model_error`` ``theta_final`` (and, recorded, ``estimates``; see ``ISSBanditEnv``). When
    ``record_trajectory=True`` or ``render_mode="rgb_array"``, ``trajectory``: a dict of arrays
    ``t`` (T,) s, ``q``, ``q_dot``, ``q_ref``, ``q_dot_ref`` (T, 2) rad and rad/s, ``tau`` (T, 2)
    N m, ``cost`` (T,), and the generic ``xi``, ``xi_ref`` (T, 4), ``y``, ``y_ref``, ``u`` (T, 2).

    ## Arguments

    ```python
    gym.make("TwoLinkISS-v0", true_theta=(0.3, 0.6), gains=[(10.0, 5.0), (10.0, 5.0)],
             cost_weight=100 * np.eye(4), t_final=2.0, y_final=1.5)
    ```

    Any field of ``ISSBanditSpec`` (the table in the environments guide), the arm's constants and
    the reference's end; the defaults are the paper's where it gives them:

    - ``true_theta``: the plant's (D1, D2). Default (0.3, 0.6), the paper's.
    - ``gains``: one ``(Kp, Kd)`` per joint, 1/s^2 and 1/s, both > 0 for a Hurwitz ``At``.
      Default ``[(10, 5), (10, 5)]`` (the paper gives none).
    - ``cost_weight``: the 4x4 symmetric PSD weight of ``z = [e1, e1', e2, e2']`` (rad, rad/s).
      Default ``100 I``, which puts J near 1 at ``E_hat = 0`` so that the paper's MES gains work.
    - ``t_final``: trial length tf, s (> 0). Default 2.0. ``y_final``: both joints' final
      reference angle, rad (a number, or one per joint). Default 1.5. The reference is the
      rest-to-rest quintic from 0 to ``y_final`` in ``t_final``; ``reference=`` replaces it.
    - ``m1``, ``m2`` (kg), ``l1``, ``l2``, ``lc1``, ``lc2`` (m), ``I1``, ``I2`` (kg m^2),
      ``g`` (m/s^2): the arm, default the paper's 10.5, 5.5, 1.1, 1.1, 0.5, 0.5, 11/12, 5.5/12,
      9.8. All must be positive. ``gravity``: ``"paper"`` (G1 as printed, with l2) or
      ``"textbook"`` (with lc2).
    - ``render_mode``: None or ``"rgb_array"`` (a plot of the last trial).
      ``record_trajectory``: put the time series in ``info`` (default False: faster steps).
    - ``noise_std``: standard deviation of the measurement noise on q (rad) and q' (rad/s)
      used for the cost; default 0 (exact J). ``measurement_rate``: its sampling rate, Hz,
      default 1000.
    - ``control_rate``, ``noise_in_loop``: sampled-data control (Hz; default None, continuous)
      and measurement noise in its samples. ``input_limit``: None (default) or the joints'
      torque limits, N m (a number or two): the torque is clipped to them;
      ``info["saturated_fraction"]`` is the fraction of the trial with a joint at its limit.
    - ``truth_schedule``: None (default) or an ``iac_gym.envs.drift`` schedule
      (``StepChange``, ``RandomWalk``, ``RandomDraw``) that changes the true ``(D1, D2)``
      from trial to trial; ``reset(options={"true_theta": ...})`` sets it explicitly.
    - ``adaptation``: None (default, the paper's bandit) or an ``iac_gym.adaptation.XSwapping``:
      the classical X-swapping identifier adapts E_hat during the trial from the action.
      ``model_error``: None (default) or an ``iac_gym.adaptation.ModelError``: joint friction
      (viscous, Coulomb) and a payload at the tip of link 2 that the controller's model lacks.
    - ``divergence_threshold`` (rad, rad/s; 1e3), ``divergence_penalty`` (1e6), ``rtol``,
      ``atol``, ``max_steps``, ``time_limit`` (s): as in ``ISSBanditSpec``.

    ## Version History

    * v0: initial version (``noise_std`` added, default 0, without changing noiseless results;
      a preset of ``ISSBanditEnv`` with bitwise the same rewards).
    """

    config = staticmethod(lambda: two_link_defaults(PAPER_ENTRIES))
    labels = dict(LABELS, parameter_names=("D1", "D2"))
    info_views = {"max_abs_e_dot": ("max_abs_z", slice(1, None, 2)),  # z = [e1, e1', e2, e2']: the rates at 1::2
                  "final_e_dot": ("final_z", slice(1, None, 2))}
    trajectory_views = {"q": ("xi", slice(0, None, 2)), "q_dot": ("xi", slice(1, None, 2)),
                        "q_ref": ("xi_ref", slice(0, None, 2)), "q_dot_ref": ("xi_ref", slice(1, None, 2)),
                        "tau": ("u", slice(None))}  # u is tau for the arm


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

    ``Box(-1, 1, (4,), float32)``: ``theta_hat``, the estimate of ``(D1, D2, D3, D4)``, ``E_hat`` row-major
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

    As ``TwoLinkISS-v0``: ``J``, ``theta_hat`` (4,), ``clipped``, ``diverged``,
    ``status``, ``max_abs_e``, ``final_e`` (rad), ``max_abs_e_dot``, ``final_e_dot`` (rad/s) per
    joint, ``max_abs_z``, ``final_z`` (4,), ``n_steps``, and the ``trajectory`` on request.

    ## Arguments

    Those of ``TwoLinkISS-v0``, except ``true_theta``: four entries ``(D1, D2, D3, D4)``, default
    ``(0.3, 0.6, 0.2, -0.4)``.

    ## Version History

    * v0: initial version.
    """

    config = staticmethod(lambda: two_link_defaults(ALL_ENTRIES))
    labels = dict(LABELS, parameter_names=("D1", "D2", "D3", "D4"))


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
    tanh(max|e2| / s), tanh(e1(tf) / s), tanh(e2(tf) / s), theta_hat_1, theta_hat_2, diverged, k / K]``
    (s = ``error_scale``, rad), each clipped to [-1, 1].

    ## Arguments

    - ``n_trials``: K, trials per episode (default 10).
    - ``truth_draw``: None (the box ``[-1, 1]^2``) or a ``RandomDraw(low, high)``: the box of
      (D1, D2)'s draw at each reset.
    - ``error_scale``: rad, default 0.1 (see the observation).
    - every argument of ``TwoLinkISS-v0`` that configures the trial (gains, weights, arm,
      integrator, noise, ``control_rate``, ``noise_in_loop``, ``input_limit``); ``true_theta`` is the fallback truth
      only (each reset draws one).
    """

    preset = TwoLinkISSEnv


class TwoLinkISSAdaptVectorEnv(ISSAdaptVectorEnv):
    """The vector ``TwoLinkISSAdapt-v0``."""

    env_class = TwoLinkISSAdaptEnv
