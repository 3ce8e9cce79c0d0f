"""``SoftLandingISS-v0``: an electromagnetic soft-landing actuator, a preset of ``ISSBanditEnv``."""

from __future__ import annotations

from ..systems.actuator import actuator_defaults
from .presets import ConfiguredISSEnv
from .vector import ISSBanditVectorEnv


class SoftLandingISSEnv(ConfiguredISSEnv):
    """The paper's controller on an electromagnetic actuator, two spring uncertainties (d = 2).

    ## Description

    An armature on a spring and damper pulled by a magnet (Peterson and Stefanopoulou,
    "Extremum seeking control for soft landing of an electromechanical valve actuator",
    Automatica, 2004; Benosman and Atinc, "Nonlinear adaptive control for electromagnetic
    actuators", IET Control Theory & Applications, 2015, MERL TR2015-024; see
    ``iac_gym.systems.actuator`` for the model, the parameter values and what could not be
    checked against the sources), current-driven with ``u = i^2`` (A^2):
    ``x'' = (k/m)(x0 - x) - (eta/m) x' - a u / (2 m (b + x)^2) + E Q``, ``Q = [-(k/m) x,
    -(eta/m) x', (k/m) x0]``, E the relative errors of stiffness, damping and preload. Unknown:
    stiffness and preload (their true errors +20 % and -10 %); damping known. Both act on the
    same acceleration. Units: mm and ms. Reference: soft-landing quintic from 4 mm to 0.5 mm in
    4 ms; gains ``Kp = 10 1/ms^2``, ``Kd = 5 1/ms`` (``actuator_defaults`` says why).

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: the stiffness and preload errors in units of 30 %
    (``theta = 1`` is +30 %: the configuration's box ``[-0.3, 0.3]`` scaled to the normalised
    box, where the controller's squared current stays positive); the truth is
    ``(0.2, -0.1) / 0.3 = (0.667, -0.333)``.

    ## Observation Space

    ``Box(-1, 1, (1,), float32)``, always ``[0.0]``.

    ## Rewards

    ``-J``, ``J = int_0^4ms 100 e_x^2 + 10 e_v^2 dt`` (mm, mm/ms); about 1.2 at 0.

    ## Starting State / Episode End

    At rest at 4 mm on the reference; one step, ``terminated = True``.

    ## Arguments

    The actuator's constants (``m`` kg, ``k`` N/m, ``eta`` kg/s, ``x0`` m, ``a`` N m^2/A^2,
    ``b`` m), ``y_final`` (the landing position, mm), and any ``ISSBanditSpec`` field
    (``true_theta`` in the normalised units, ``noise_std`` in mm, mm/ms, ``measurement_rate`` per
    ms, ``t_final`` ms, ...); ``render_mode``, ``record_trajectory``.

    ## Version History

    * v0: initial version.
    """

    config = staticmethod(actuator_defaults)
    labels = dict(parameter_names=("stiffness/30%", "preload/30%"), parameter_units="0.3 (relative)",
                  output_names=("x",), output_units="mm", system_name="soft-landing actuator")


class SoftLandingISSVectorEnv(ISSBanditVectorEnv):
    """The batched ``SoftLandingISS-v0``."""

    env_class = SoftLandingISSEnv
