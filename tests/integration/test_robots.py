"""The registered robots (PandaISS-v0, PandaISSFull-v0, UR5ISS-v0): one trial against scipy's Radau on
Pinocchio's dynamics, the presets' design rules (J of order 1 at 0, the minimum at the truth, no
divergence on the box, J's Hessian), rendering and batching."""

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from reference_models import radau_cost

import iac_gym  # noqa: F401  (registers the ids)
from iac_gym.systems.rigid_body import parse_regressor, robot_files

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from system_configs import hessian  # noqa: E402  (the figures system_configs.py prints, checked here)

ROBOT_IDS = ("PandaISS-v0", "PandaISSFull-v0", "UR5ISS-v0")


def pinocchio_model(spec):
    """``model(xi, t) -> (b, A, Q)`` of the spec's robot from Pinocchio's crba and nonLinearEffects on
    the shipped URDF (no package code but the regressor's entries)."""
    pin = pytest.importorskip("pinocchio")
    system = spec.system
    model = pin.buildModelFromUrdf(str(robot_files(system.tree.name)["urdf"]))
    locked = [model.getJointId(j) for j in system.tree.locked]
    if locked:
        model = pin.buildReducedModel(model, locked, pin.neutral(model))
    data = model.createData()
    entries = parse_regressor(system.regressor, system.tree)

    def f(xi, t):
        q, qd = xi[0::2], xi[1::2]
        H = pin.crba(model, data, q).copy()
        H = np.triu(H) + np.triu(H, 1).T
        nle = pin.nonLinearEffects(model, data, q, qd)
        G = pin.computeGeneralizedGravity(model, data, q)
        A = np.linalg.inv(H)
        return -A @ nle, A, np.array([-G[j] if kind == 0 else -qd[j] for kind, j in entries])

    return f


@pytest.mark.slow
def test_a_panda_trial_agrees_with_radau_on_pinocchios_dynamics():
    env = gym.make("PandaISS-v0").unwrapped
    spec = env.iss_spec
    action = np.array([0.2, -0.4, 0.1, 0.9, -0.5, 0.3, -0.8])  # away from the truth: a large error to track
    J = env.simulate(action)["J"]
    xi0 = np.zeros(spec.system.n_states)
    xi0[0::2] = spec.reference.coeffs[:, 0]
    reference = radau_cost(pinocchio_model(spec), spec.system.relative_degrees, spec.gains, spec.reference.coeffs,
                           spec.cost_weight, spec.E(spec.true_theta), spec.E(action), spec.t_final, xi0, rtol=1e-10,
                           atol=1e-12)
    assert J > 0.1
    assert abs(J - reference) <= 1e-6 * reference, (J, reference)


def box_points(d: int, rng, corners: int = 200, inside: int = 200) -> np.ndarray:
    """Every corner of [-1, 1]^d (or ``corners`` random ones when there are more) and ``inside`` points."""
    if 2**d <= 1024:
        vertices = np.array(np.meshgrid(*[[-1.0, 1.0]] * d)).reshape(d, -1).T
    else:
        vertices = rng.choice([-1.0, 1.0], (corners, d))
    return np.vstack([vertices, rng.uniform(-1, 1, (inside, d))])


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ROBOT_IDS)
def test_the_preset_is_of_order_one_minimal_at_the_truth_and_bounded_on_its_box(env_id):
    env = gym.make(env_id).unwrapped
    sim, spec = env.core.simulator, env.iss_spec
    true_E = spec.E(spec.true_theta)
    J0 = sim.run(true_E, np.zeros_like(true_E)).J
    assert 0.3 < J0 < 5.0
    assert sim.run(true_E, true_E).J < 1e-20
    thetas = box_points(spec.n_parameters, np.random.default_rng(0))
    res = sim.run_batch(true_E, spec.E(thetas))
    assert set(res.status.tolist()) == {"ok"}
    assert res.J.min() > 1e-4 and res.max_abs_z.max() < 1.0  # rad, rad/s


@pytest.mark.slow
@pytest.mark.parametrize("env_id, condition", [("PandaISS-v0", 1e4), ("UR5ISS-v0", 1.1)])
def test_every_unknown_is_seen_and_moves_j_equally(env_id, condition):
    """No flat direction: J's Hessian at the truth is positive definite (the Panda's row of seven
    nearly dependent signals at condition 4.7e3, the UR5's separable diagonal at 1.0), and its
    diagonal is 1 (each box scaled so that each unknown moves J equally)."""
    env = gym.make(env_id).unwrapped
    spec = env.iss_spec
    H = hessian(env.core.simulator, spec.basis, spec.true_theta, step=0.02)
    eig = np.linalg.eigvalsh(H)
    assert eig.min() > 0 and eig.max() / eig.min() < condition, eig
    np.testing.assert_allclose(np.diag(H), 1.0, rtol=0.02)


@pytest.mark.parametrize("env_id", ROBOT_IDS)
def test_the_labels_are_the_urdfs_joints(env_id):
    spec = gym.make(env_id).unwrapped.iss_spec
    assert spec.output_names == spec.system.joint_names and set(spec.output_units) == {"rad"}
    assert spec.output_names[0] in ("panda_joint1", "shoulder_pan_joint")
    assert all(unit.endswith(("1/s", "1/(kg m^2)")) for unit in spec.parameter_units)
    assert len(set(spec.parameter_names)) == spec.n_parameters


def test_the_render_names_every_joint_with_its_unit():
    from iac_gym.envs.rendering import _figure_module, plot_trial

    env = gym.make("PandaISS-v0", record_trajectory=True).unwrapped
    env.reset(seed=0)
    info = env.step(np.zeros(7, dtype=np.float32))[-1]
    Figure, _ = _figure_module()
    fig = Figure()
    axes = fig.subplots(2, 7, squeeze=False)
    plot_trial(axes, env.core.simulator.run(env.iss_spec.E(env.true_theta), np.zeros((7, 7)),
                                            record=True).trajectory, env.iss_spec)
    labels = [ax.get_ylabel() for ax in axes.ravel()]
    for k in range(1, 8):
        assert f"panda_joint{k} [rad]" in labels and f"panda_joint{k}' [rad/s]" in labels
    assert info["trajectory"]["u"].shape[1] == 7  # the torques, N m


def test_make_vec_batches_the_robot():
    vec = gym.make_vec("PandaISS-v0", num_envs=3)
    vec.reset(seed=0)
    single = gym.make("PandaISS-v0")
    single.reset(seed=0)
    actions = np.random.default_rng(1).uniform(-1, 1, (3, 7)).astype(np.float32)
    rewards = vec.step(actions)[1]
    for a, r in zip(actions, rewards):
        assert single.step(a)[1] == r


def test_the_presets_arguments_are_listed():
    """The environments guide's table of a robot preset's arguments: the spec's fields, the robot's one
    constant (gravity), y_final (its gains, 7 x 2, are shown as an array)."""
    from iac_gym.envs import PandaISSEnv
    from iac_gym.envs.presets import preset_arguments

    rows = {row.name: row for row in preset_arguments(PandaISSEnv)}
    assert rows["gravity"].default == "9.81" and "m/s^2" in rows["gravity"].meaning
    assert rows["y_final"].default.startswith("[1.47, 0.13") and rows["gains"].default.startswith("[[10, 5]")
