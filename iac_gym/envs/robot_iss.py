"""``PandaISS-v0``, ``PandaISSFull-v0`` and ``UR5ISS-v0``: real robots from their URDFs, presets of ``ISSBanditEnv``."""

from __future__ import annotations

from ..systems.rigid_body import robot_defaults
from .presets import ConfiguredISSEnv
from .vector import ISSBanditVectorEnv

_NAMES = {"panda": "Franka Emika Panda (7 joints, fingers locked)", "ur5": "Universal Robots UR5 (6 joints)"}


def robot_labels(robot: str, uncertainty: str) -> dict:
    """The labels of a robot preset: the URDF's joint names (rad), and for each unknown its entry
    of E, ``E[i,j]`` (1-based), in units of its box's half-width (so ``theta = 1`` is that many
    of E's units: 1/(kg m^2) on a gravity column, 1/s on a velocity column)."""
    cfg = robot_defaults(robot, uncertainty)
    system = cfg["system"]()
    n = system.n_outputs
    units = system.parameter_units
    names, param_units = [], []
    for B, half in zip(cfg["basis"], cfg["high"]):
        i, j = divmod(int(B.argmax()), n)
        names.append(f"E[{i + 1},{j + 1}]")
        param_units.append(f"{half:.3g} {units[i * n + j]}")
    return dict(output_names=system.joint_names, output_units=system.joint_units, parameter_names=tuple(names),
                parameter_units=tuple(param_units), system_name=_NAMES[robot])


class PandaISSEnv(ConfiguredISSEnv):
    """The paper's controller on a Franka Emika Panda (7 joints, fingers locked), E's first row unknown (d = 7).

    ## Description

    ``H(q) q'' + C(q, q') q' + G(q) = tau`` of the Panda's URDF (example-robot-data, upstream
    franka_description; shipped with the package, read by Pinocchio into a kinematic tree,
    ``iac_gym.systems.rigid_body``; evaluated by the CRBA and the RNEA), with the paper's additive
    uncertainty (eq. uncertain_robot) ``q'' = H^-1 (tau - C q' - G) + E Q``,
    ``Q = -(q1', G2(q), ..., G7(q))``: joint 1's axis is vertical, so it carries no gravity torque
    and its entry of Q is its velocity (viscous friction the model lacks). Unknown: E's first
    row, seven terms in joint 1's acceleration, linearly dependent at every instant (the paper's
    Remark 1); the rest of E is known to be 0. Controller: the ISS law of eq. (case3) with
    ``Kp = 10 1/s^2``, ``Kd = 5 1/s`` on every joint; reference: rest-to-rest quintics in 3 s from
    the "ready" posture ``(0, -0.785, 0, -2.356, 0, 1.571, 0.785)`` rad to ``(1.47, 0.13, -2.33,
    -0.55, -2.64, 2.68, -1.09)`` rad, within the joint, velocity and effort limits
    (``robot_defaults`` says why).

    ## Action Space

    ``Box(-1, 1, (7,), float32)``: ``E[1,1] ... E[1,7]``, each in units of its box's half-width
    ``(2.98 1/s, 0.261, 0.373, 0.104, 4.49, 0.553, 134) 1/(kg m^2)`` (scaled so that each moves J
    equally at the truth); clipped to the box. True theta ``(0.5, 0.4, -0.3, 0.6, 0.3, -0.4, 0.5)``.

    ## Observation Space

    ``Box(-1, 1, (1,), float32)``, always ``[0.0]``.

    ## Rewards

    ``-J``, ``J = int_0^3 z^T (100 I) z dt`` (z: the 7 angle and 7 rate errors, rad and rad/s);
    about 1.7 at theta = 0.

    ## Starting State / Episode End

    At rest on the reference (the ready posture); one step, ``terminated = True``.

    ## Arguments

    ``gravity`` (m/s^2), ``y_final`` (rad: the reference's end posture, reached in ``t_final``),
    and any ``ISSBanditSpec`` field: ``true_theta``, ``noise_std`` (rad, rad/s),
    ``measurement_rate`` (Hz), ``input_limit`` (N m; the URDF's effort limits are
    ``env.unwrapped.iss_spec.system.effort_limit``), ``rtol``, ``atol``, ``max_steps``,
    ``time_limit`` (s), ``divergence_threshold``, ``divergence_penalty``, ``t_final`` (s),
    ``gains``, ``cost_weight``; ``render_mode`` (every joint's angle and rate against its
    reference, named and in rad, rad/s), ``record_trajectory`` (the torques ``u`` in N m). Info
    keys: those of ``ISSBanditEnv``.

    ## Version History

    * v0: initial version.
    """

    config = staticmethod(lambda: robot_defaults("panda", "row"))
    labels = staticmethod(lambda: robot_labels("panda", "row"))


class PandaISSFullEnv(ConfiguredISSEnv):
    """``PandaISS-v0`` with all 49 entries of E unknown (d = 49), the high-dimensional challenge.

    Action ``Box(-1, 1, (49,), float32)``: E_hat row-major, ``E[1,1] ... E[7,7]``, column j in
    units of the same half-width as in ``PandaISS-v0`` (every row has the same sensitivity: the
    joints' error dynamics are the same); the truth is a fixed draw in +-0.6
    (``robot_defaults("panda", "full")``); J is about 3.2 at 0. ``max_steps`` defaults to
    10 000 (a trial takes about 220 steps): with ``adaptation=XSwapping("least_squares")`` the
    identifier adds 2808 states, whose records at the generic default of 100 000 steps would
    exceed ``MAX_RECORD_BYTES``. Everything else as ``PandaISS-v0``.

    ## Version History

    * v0: initial version.
    """

    config = staticmethod(lambda: robot_defaults("panda", "full"))
    labels = staticmethod(lambda: robot_labels("panda", "full"))
    spec_defaults = dict(max_steps=10_000)


class UR5ISSEnv(ConfiguredISSEnv):
    """The paper's controller on a Universal Robots UR5 (6 joints), each joint's own term unknown (d = 6).

    ## Description

    The UR5's URDF (example-robot-data, upstream ur_description; shipped with the package) as a
    kinematic tree (``iac_gym.systems.rigid_body``), with ``q'' = H^-1 (tau - C q' - G) + E Q``,
    ``Q = -(q1', G2(q), G3(q), G4(q), q5', q6')``: joint 1's axis is vertical and the wrist
    links' centres of mass lie on the axes of joints 5 and 6, so those three carry no gravity
    torque and their entries of Q are their velocities. Unknown: E's diagonal (each joint's own
    gravity or viscous error; separable: each acts on its own joint). Controller: the ISS law
    with ``Kp = 10 1/s^2``, ``Kd = 5 1/s``; reference: rest-to-rest quintics in 3 s from the
    "home" posture ``(0, -1.571, 1.571, -1.571, -1.571, 0)`` rad to ``(1.5, -0.6, 0.4, -2.6,
    -0.3, 1.6)`` rad.

    ## Action Space

    ``Box(-1, 1, (6,), float32)``: ``E[1,1] ... E[6,6]`` in units of the half-widths
    ``(7.41 1/s, 0.153, 0.216, 20.4 1/(kg m^2), 8.75, 6.95 1/s)``; clipped to the box. True theta
    ``(0.5, 0.4, -0.3, 0.6, 0.3, -0.4)``.

    ## Observation Space

    ``Box(-1, 1, (1,), float32)``, always ``[0.0]``.

    ## Rewards

    ``-J``, ``J = int_0^3 z^T (100 I) z dt`` (rad, rad/s); about 0.53 at theta = 0.

    ## Starting State / Episode End

    At rest on the reference (the home posture); one step, ``terminated = True``.

    ## Arguments

    As ``PandaISS-v0`` (``input_limit`` in N m; the URDF's effort limits are 150 N m on joints
    1-3 and 28 N m on the wrists).

    ## Version History

    * v0: initial version.
    """

    config = staticmethod(lambda: robot_defaults("ur5", "diagonal"))
    labels = staticmethod(lambda: robot_labels("ur5", "diagonal"))


class PandaISSVectorEnv(ISSBanditVectorEnv):
    """The batched ``PandaISS-v0``."""

    env_class = PandaISSEnv


class PandaISSFullVectorEnv(ISSBanditVectorEnv):
    """The batched ``PandaISSFull-v0``."""

    env_class = PandaISSFullEnv


class UR5ISSVectorEnv(ISSBanditVectorEnv):
    """The batched ``UR5ISS-v0``."""

    env_class = UR5ISSEnv
