"""``ThreeLinkISS-v0`` and ``ThreeLinkISSFull-v0``: a three-link arm, presets of ``ISSBanditEnv``."""

from __future__ import annotations

from ..systems.three_link import three_link_defaults
from .presets import ConfiguredISSEnv
from .vector import ISSBanditVectorEnv

_LABELS = dict(output_names=("q1", "q2", "q3"), output_units="rad", system_name="three-link planar arm")


class ThreeLinkISSEnv(ConfiguredISSEnv):
    """The paper's controller on a three-link planar arm, E's first row unknown (d = 3).

    ## Description

    ``H(q) q'' + C(q, q') q' + G(q) = tau`` (Lagrangian, Spong, Hutchinson and Vidyasagar, *Robot
    Modeling and Control*, Ch. 7; see ``iac_gym.systems.three_link``), links 1 and 2 the paper's
    and a lighter third link, with the uncertainty of the paper's eq. (uncertain_robot):
    ``q'' = H^-1 (tau - C q' - G) - E G(q)``, ``E = [[D1, D2, D3], 0, 0]``: three gravity-like
    uncertainties in the first joint's acceleration, linearly dependent at every instant
    (Remark 1). True ``(D1, D2, D3) = (0.3, 0.6, -0.5)``. Controller: the ISS law of eq. (case3)
    with ``Kp = 10 1/s^2``, ``Kd = 5 1/s``; reference: rest-to-rest quintics from 0 to
    ``(1.5, 2.0, 2.5)`` rad in 2 s (``three_link_defaults`` says why).

    ## Action Space

    ``Box(-1, 1, (3,), float32)``: ``theta_hat``, the estimate of ``(D1, D2, D3)``, in 1/(kg m^2);
    clipped to the box.

    ## Observation Space

    ``Box(-1, 1, (1,), float32)``, always ``[0.0]``.

    ## Rewards

    ``-J``, ``J = int_0^2 z^T (100 I) z dt`` (z: angle and rate errors); about 0.89 at 0.

    ## Starting State / Episode End

    At rest on the reference; one step, ``terminated = True``.

    ## Arguments

    The arm's constants (``m1, m2, m3`` kg; ``l1, l2, l3, lc1, lc2, lc3`` m; ``I1, I2, I3``
    kg m^2; ``g`` m/s^2), ``y_final`` (the three final reference angles, rad; the quintic takes
    ``t_final``), and any ``ISSBanditSpec`` field: ``true_theta``, ``noise_std`` (rad, rad/s),
    ``measurement_rate`` (Hz), ``rtol``, ``atol``, ``max_steps``, ``time_limit`` (s),
    ``divergence_threshold``, ``divergence_penalty``, ``t_final`` (s), ``gains``, ``cost_weight``;
    ``render_mode``, ``record_trajectory``. Info keys: those of ``ISSBanditEnv`` (``theta_hat``, ``max_abs_e``, ...).

    ## Version History

    * v0: initial version.
    """

    config = staticmethod(lambda: three_link_defaults("row"))
    labels = dict(_LABELS, parameter_names=("D1", "D2", "D3"), parameter_units="1/(kg m^2)")


class ThreeLinkISSFullEnv(ConfiguredISSEnv):
    """``ThreeLinkISS-v0`` with all nine entries of E unknown (d = 9), the paper's general law.

    Action ``Box(-1, 1, (9,), float32)``: E_hat row-major, ``D11 ... D33``; true E row-major
    ``(0.3, 0.6, -0.5, 0.2, -0.3, 0.4, -0.1, 0.5, 0.3)``; J is about 1.40 at 0. Everything else
    as ``ThreeLinkISS-v0``.

    ## Version History

    * v0: initial version.
    """

    config = staticmethod(lambda: three_link_defaults("full"))
    labels = dict(_LABELS, parameter_names=tuple(f"D{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)),
                  parameter_units="1/(kg m^2)")


class ThreeLinkISSVectorEnv(ISSBanditVectorEnv):
    """The batched ``ThreeLinkISS-v0``."""

    env_class = ThreeLinkISSEnv


class ThreeLinkISSFullVectorEnv(ISSBanditVectorEnv):
    """The batched ``ThreeLinkISSFull-v0``."""

    env_class = ThreeLinkISSFullEnv
