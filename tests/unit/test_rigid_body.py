"""Rigid-body trees against Pinocchio (the oracle, not the implementation): H, C q' + G and G of the
shipped robots and of a random branching tree, the class form (A, b, Q), energy conservation, the
URDF loader (locked, continuous, prismatic and refused joints), the shipped data, and the input
contracts (hypothesis)."""

import json
import math

import numpy as np
import pytest
import scipy.integrate
from hypothesis import given, settings
from hypothesis import strategies as st

from iac_gym.systems import KinematicTree, RigidBodySystem
from iac_gym.systems.rigid_body import (
    MAX_JOINTS,
    ROBOTS,
    parse_regressor,
    robot_defaults,
    robot_files,
    robot_regressor,
    shipped_robot,
    shipped_tree,
)

PANDA_FINGERS = ("panda_finger_joint1", "panda_finger_joint2")
N_STATES = 1000
TOL = 1e-10


def pin_model(robot: str):
    """Pinocchio's model of a shipped robot, read by Pinocchio from the shipped URDF (fingers locked)."""
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromUrdf(str(robot_files(robot)["urdf"]))
    if robot == "panda":
        model = pin.buildReducedModel(model, [model.getJointId(j) for j in PANDA_FINGERS], pin.neutral(model))
    return model


def pin_q(model, q):
    """Pinocchio's configuration for joint positions q (an unbounded joint's is (cos, sin))."""
    import pinocchio as pin
    return pin.integrate(model, pin.neutral(model), np.asarray(q, dtype=float))


def pin_dynamics(model, data, q, qd):
    import pinocchio as pin
    qp = pin_q(model, q)
    H = pin.crba(model, data, qp).copy()
    H = np.triu(H) + np.triu(H, 1).T  # older Pinocchio fills only the upper triangle
    return H, pin.nonLinearEffects(model, data, qp, qd).copy(), pin.computeGeneralizedGravity(model, data, qp).copy()


def random_states(tree: KinematicTree, rng, count: int):
    lo, hi = np.maximum(tree.lower, -np.pi), np.minimum(tree.upper, np.pi)
    vmax = np.minimum(tree.velocity_limit, 3.0)
    return rng.uniform(lo, hi, (count, tree.n_joints)), rng.uniform(-vmax, vmax, (count, tree.n_joints))


def worst_relative_errors(tree: KinematicTree, model, q, qd) -> np.ndarray:
    """max over the states of ||ours - Pinocchio's||_inf / ||Pinocchio's||_inf for H, nle, G."""
    data = model.createData()
    worst = np.zeros(3)
    for a, b in zip(q, qd):
        ours = tree.dynamics(a, b)
        for k, (x, ref) in enumerate(zip(ours, pin_dynamics(model, data, a, b))):
            worst[k] = max(worst[k], np.abs(x - ref).max() / max(np.abs(ref).max(), 1e-300))
    return worst


@pytest.mark.parametrize("robot", ROBOTS)
def test_shipped_robots_agree_with_pinocchio_at_random_states(robot):
    model, tree = pin_model(robot), shipped_tree(robot)
    assert tree.n_joints == model.nv
    q, qd = random_states(tree, np.random.default_rng(0), N_STATES)
    errors = worst_relative_errors(tree, model, q, qd)
    assert np.all(errors <= TOL), dict(zip(("H", "nle", "G"), errors))


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_one_percent_error_in_any_body_is_caught(robot):
    """The comparison above can fail: a 1 % error in one body's inertia (or mass) moves H (or G) by
    far more than its tolerance, whichever body it is."""
    model, tree = pin_model(robot), shipped_tree(robot)
    q, qd = random_states(tree, np.random.default_rng(1), 20)
    fields = {k: getattr(tree, k) for k in tree.__dataclass_fields__}
    for k in range(tree.n_joints):
        for name in ("inertias", "masses"):
            if name == "masses" and k == 0:
                continue  # the first body turns about the vertical axis through (nearly) its centre of mass
            changed = getattr(tree, name).copy()
            changed[k] *= 1.01
            errors = worst_relative_errors(KinematicTree(**{**fields, name: changed}), model, q, qd)
            assert errors.max() > 1e3 * TOL, (name, k, errors)


def random_pin_tree(rng, n: int = 12):
    """A Pinocchio model of n joints on random branches: revolute and prismatic joints about random
    and coordinate axes, a continuous one, random placements, bodies and body placements. Joints
    are added depth first (Pinocchio's CRBA assumes every subtree's joints are consecutive)."""
    pin = pytest.importorskip("pinocchio")
    parents = [-1] + [int(rng.integers(-1, k)) for k in range(1, n)]
    order, stack = [], [k for k in range(n) if parents[k] == -1][::-1]
    while stack:
        k = stack.pop()
        order.append(k)
        stack.extend([c for c in range(n) if parents[c] == k][::-1])
    model = pin.Model()
    model.gravity.linear = rng.normal(size=3) * 5.0
    ids = {-1: 0}
    for position, k in enumerate(order):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        kind = ["RU", "PU", "RX", "RY", "RZ", "PZ", "RUBZ"][position % 7]
        joint = {"RU": lambda: pin.JointModelRevoluteUnaligned(axis),
                 "PU": lambda: pin.JointModelPrismaticUnaligned(axis), "RX": pin.JointModelRX,
                 "RY": pin.JointModelRY, "RZ": pin.JointModelRZ, "PZ": pin.JointModelPZ,
                 "RUBZ": pin.JointModelRUBZ}[kind]()
        placement = pin.SE3(pin.Quaternion(*rng.normal(size=4)).normalized().matrix(), rng.normal(size=3) * 0.3)
        ids[k] = model.addJoint(ids[parents[k]], joint, placement, f"j{k}")
        A = rng.normal(size=(3, 3))
        inertia = pin.Inertia(float(rng.uniform(0.2, 3.0)), rng.normal(size=3) * 0.2, A @ A.T * 0.05 + 0.01 * np.eye(3))
        body = pin.SE3(pin.Quaternion(*rng.normal(size=4)).normalized().matrix(), rng.normal(size=3) * 0.1)
        model.appendBodyToJoint(ids[k], inertia, body)
    return model


def test_a_random_branching_tree_of_12_joints_agrees_with_pinocchio():
    rng = np.random.default_rng(12)
    model = random_pin_tree(rng, 12)
    tree = KinematicTree.from_pinocchio(model)
    assert tree.n_joints == 12 and np.sum(tree.parents[1:] != np.arange(11)) >= 5  # branches, not a chain
    assert set(tree.joint_types) == {"revolute", "prismatic"}
    q, qd = rng.uniform(-3, 3, (N_STATES, 12)), rng.uniform(-3, 3, (N_STATES, 12))
    errors = worst_relative_errors(tree, model, q, qd)
    assert np.all(errors <= TOL), dict(zip(("H", "nle", "G"), errors))


@pytest.mark.parametrize("regressor", ["gravity", "velocity", "gravity+velocity", "panda"])
def test_the_class_form_is_pinocchio_dynamics(regressor):
    """evaluate gives A = H^-1, b = -H^-1 (C q' + G) and Q = -G or -q' (per entry) at random states."""
    model = pin_model("panda")
    data = model.createData()
    reg = robot_regressor("panda") if regressor == "panda" else regressor
    system = shipped_robot("panda", reg)
    entries = parse_regressor(reg, system.tree)
    q, qd = random_states(system.tree, np.random.default_rng(2), 100)
    for a, v in zip(q, qd):
        xi = np.empty(14)
        xi[0::2], xi[1::2] = a, v
        b, A, Q = system.evaluate(xi)
        H, nle, G = pin_dynamics(model, data, a, v)
        assert np.abs(A @ H - np.eye(7)).max() <= 1e-10
        np.testing.assert_allclose(b, -np.linalg.solve(H, nle), rtol=0, atol=1e-10 * np.abs(b).max())
        expected = np.array([-G[j] if kind == 0 else -v[j] for kind, j in entries])
        np.testing.assert_allclose(Q, expected, rtol=0, atol=1e-10 * max(1.0, np.abs(expected).max()))
    assert system.n_regressors == {"gravity": 7, "velocity": 7, "gravity+velocity": 14, "panda": 7}[regressor]


@pytest.mark.parametrize("robot", ROBOTS)
def test_energies_are_pinocchio_and_the_passive_robot_conserves_energy(robot):
    """Kinetic and potential energy against Pinocchio's; then q'' = -H^-1 (C q' + G) (no torque, no
    damping) integrated for 1 s keeps the total energy to 1e-8 of its swings."""
    pin = pytest.importorskip("pinocchio")
    model, tree = pin_model(robot), shipped_tree(robot)
    data = model.createData()
    rng = np.random.default_rng(3)
    q, qd = random_states(tree, rng, 20)
    for a, v in zip(q, qd):
        kinetic = pin.computeKineticEnergy(model, data, pin_q(model, a), v)
        potential = pin.computePotentialEnergy(model, data, pin_q(model, a))
        assert abs(tree.energy(a, v) - (kinetic + potential)) <= 1e-10 * max(1.0, abs(kinetic) + abs(potential))

    def f(t, x):
        H, nle, _ = tree.dynamics(x[:tree.n_joints], x[tree.n_joints:])
        return np.concatenate([x[tree.n_joints:], -np.linalg.solve(H, nle)])

    x0 = np.concatenate([q[0], 0.5 * qd[0]])
    sol = scipy.integrate.solve_ivp(f, (0.0, 1.0), x0, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    n = tree.n_joints
    energy = np.array([tree.energy(x[:n], x[n:]) for x in sol.sol(np.linspace(0, 1, 101)).T])
    kinetic = np.array([0.5 * x[n:] @ tree.mass_matrix(x[:n]) @ x[n:] for x in sol.sol(np.linspace(0, 1, 101)).T])
    assert kinetic.max() - kinetic.min() > 1.0  # it moves: energy goes back and forth between the two forms
    assert np.ptp(energy) <= 1e-8 * np.ptp(kinetic)


def test_the_shipped_trees_are_what_pinocchio_reads_from_the_shipped_urdfs():
    pytest.importorskip("pinocchio")
    for robot in ROBOTS:
        files = robot_files(robot)
        locked = {j: 0.0 for j in PANDA_FINGERS} if robot == "panda" else {}
        fresh = KinematicTree.from_urdf(files["urdf"], locked_joints=locked).to_dict()
        assert fresh == json.loads(files["tree"].read_text())
        assert files["licence"].read_text().strip()


def test_a_tree_survives_its_json(tmp_path):
    tree = shipped_tree("panda")
    tree.save(tmp_path / "t.json")
    back = KinematicTree.load(tmp_path / "t.json")
    assert back.to_dict() == tree.to_dict()
    assert np.array_equal(back.params(), tree.params())


URDF = """<?xml version="1.0"?>
<robot name="toy">
  <link name="base"/>
  <link name="a"><inertial><origin xyz="0.1 0 0.2"/><mass value="2.0"/>
    <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.01"/></inertial></link>
  <link name="b"><inertial><origin xyz="0 0.1 0"/><mass value="1.0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="tool"><inertial><origin xyz="0 0 0.05"/><mass value="0.5"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <link name="c"><inertial><origin xyz="0 0 0.1"/><mass value="0.7"/>
    <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.002"/></inertial></link>
  <joint name="spin" type="continuous"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
    <limit effort="50" velocity="3"/></joint>
  <joint name="slide" type="prismatic"><parent link="a"/><child link="b"/><origin xyz="0 0 0.3" rpy="0.3 0 0"/>
    <axis xyz="1 0 0"/><limit effort="100" lower="-0.2" upper="0.4" velocity="1"/></joint>
  <joint name="weld" type="fixed"><parent link="b"/><child link="tool"/><origin xyz="0 0 0.1"/></joint>
  <joint name="wrist" type="revolute"><parent link="b"/><child link="c"/><origin xyz="0.05 0 0" rpy="0 0.5 0"/>
    <axis xyz="0 1 1"/><limit effort="10" lower="-1" upper="1" velocity="2"/></joint>
  JOINT
</robot>
"""


def test_a_urdf_with_continuous_prismatic_fixed_and_locked_joints(tmp_path):
    pin = pytest.importorskip("pinocchio")
    path = tmp_path / "toy.urdf"
    path.write_text(URDF.replace("JOINT", ""))
    tree = KinematicTree.from_urdf(path)
    assert tree.joint_names == ("spin", "slide", "wrist")
    assert tree.joint_types == ("revolute", "prismatic", "revolute")
    assert np.isinf(tree.lower[0]) and tree.lower[1] == -0.2 and tree.effort_limit.tolist() == [50, 100, 10]
    model = pin.buildModelFromUrdf(str(path))
    q, qd = np.random.default_rng(4).uniform(-1, 1, (100, 3)), np.random.default_rng(5).uniform(-1, 1, (100, 3))
    assert np.all(worst_relative_errors(tree, model, q, qd) <= TOL)
    system = RigidBodySystem(tree)
    assert system.joint_units == ("rad", "m", "rad") and system.effort_limit.tolist() == [50, 100, 10]
    locked = KinematicTree.from_urdf(path, locked_joints={"slide": 0.1}, gravity=[0.0, -9.0, 0.0])
    assert locked.joint_names == ("spin", "wrist") and locked.locked == {"slide": 0.1}
    reduced = pin.buildReducedModel(model, [model.getJointId("slide")], pin_q(model, [0.0, 0.1, 0.0]))
    reduced.gravity.linear = np.array([0.0, -9.0, 0.0])
    assert np.all(worst_relative_errors(locked, reduced, q[:, ::2], qd[:, ::2]) <= TOL)


@pytest.mark.parametrize("joint, message", [
    ('<joint name="free" type="floating"><parent link="c"/><child link="d"/></joint><link name="d">'
     '<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>',
     "only revolute and prismatic"),
    ('<joint name="flat" type="planar"><parent link="c"/><child link="d"/></joint><link name="d">'
     '<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>',
     "only revolute and prismatic")])
def test_a_urdf_with_another_joint_is_refused_naming_it(tmp_path, joint, message):
    pytest.importorskip("pinocchio")
    path = tmp_path / "toy.urdf"
    path.write_text(URDF.replace("JOINT", joint))
    with pytest.raises(ValueError, match=message):
        KinematicTree.from_urdf(path)


def test_loader_arguments_are_checked(tmp_path):
    pytest.importorskip("pinocchio")
    path = robot_files("panda")["urdf"]
    with pytest.raises(ValueError, match="locked_joints: 'nope'"):
        KinematicTree.from_urdf(path, locked_joints=["nope"])
    with pytest.raises(ValueError, match="path must be a URDF file"):
        KinematicTree.from_urdf(tmp_path / "missing.urdf")
    with pytest.raises(ValueError, match="gravity"):
        KinematicTree.from_urdf(path, gravity="down")
    tree = KinematicTree.from_urdf(path, locked_joints=PANDA_FINGERS, gravity=3.7)
    assert tree.n_joints == 7 and tree.gravity.tolist() == [0.0, 0.0, -3.7]
    assert tree.locked == {j: 0.0 for j in PANDA_FINGERS}


def test_a_payload_is_a_point_mass_on_the_last_body():
    pin = pytest.importorskip("pinocchio")
    model = pin_model("panda")
    model.appendBodyToJoint(model.njoints - 1, pin.Inertia(1.5, np.zeros(3), np.zeros((3, 3))), pin.SE3.Identity())
    heavy = shipped_robot("panda").with_payload(1.5)
    q, qd = random_states(heavy.tree, np.random.default_rng(6), 50)
    assert np.all(worst_relative_errors(heavy.tree, model, q, qd) <= TOL)
    assert heavy.params.shape == shipped_robot("panda").params.shape  # the plant's constants in the same layout


def test_limits_and_labels():
    system = shipped_robot("panda", robot_regressor("panda"))
    assert system.effort_limit.tolist() == [87.0] * 4 + [12.0] * 3
    assert system.velocity_limit.tolist() == [2.175] * 4 + [2.61] * 3
    assert system.regressor_names[:2] == ("-q'(panda_joint1)", "-G(panda_joint2)")
    assert system.regressor_units[:2] == ("rad/s", "N m")
    assert system.parameter_units[:2] == ("1/s", "1/(kg m^2)")
    system.effort_limit[0] = 0.0
    assert system.effort_limit[0] == 87.0  # a copy


def test_the_registered_references_stay_within_the_urdf_limits():
    from iac_gym.reference import preset_reference

    for robot in ROBOTS:
        cfg = robot_defaults(robot)
        system = cfg["system"](**cfg["system_kwargs"])
        check = system.limit_check(preset_reference(cfg), cfg["t_final"])
        for name, ratio in check.items():
            assert np.all(ratio <= 1.0), (robot, name, ratio)
        assert check["position"].max() > 0.5 and check["velocity"].max() > 0.3  # the motions are large


def test_the_limit_check_sees_a_violation():
    from iac_gym.reference import PolynomialReference, quintic_coefficients

    system = shipped_robot("panda")
    fast = PolynomialReference(np.stack([quintic_coefficients(0.0, 2.5, 0.5)] * 7))  # 9.4 rad/s peak
    check = system.limit_check(fast, 0.5)
    assert check["velocity"].max() > 3 and check["position"][3] > 1  # joint 4 must stay below -0.07 rad


# --- input contracts (hypothesis) ------------------------------------------------------------------
FIELDS = ("joint_names", "parents", "joint_types", "axes", "rotations", "translations", "masses", "coms", "inertias",
          "gravity", "lower", "upper", "velocity_limit", "effort_limit", "name", "locked")
INVALID = st.one_of(st.none(), st.text(max_size=4), st.booleans(), st.floats(allow_nan=True), st.integers(-3, 3),
                    st.complex_numbers(allow_nan=False), st.lists(st.none(), min_size=1, max_size=3),
                    st.just(np.full((2, 3), np.nan)), st.just(np.array([[1.0, 2.0]])), st.dictionaries(
                        st.text(max_size=2), st.integers(), max_size=1), st.just(object()))


def chain(n: int, rng) -> dict:
    """The fields of a valid random tree of n joints."""
    rots = []
    for _ in range(n):
        Qm, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        rots.append(Qm * np.sign(np.linalg.det(Qm)))
    A = rng.normal(size=(n, 3, 3))
    return dict(joint_names=tuple(f"j{i}" for i in range(n)), parents=[int(rng.integers(-1, i)) for i in range(n)],
                joint_types=tuple(rng.choice(["revolute", "prismatic"], n)), axes=rng.normal(size=(n, 3)),
                rotations=np.array(rots), translations=rng.normal(size=(n, 3)) * 0.3,
                masses=rng.uniform(0.1, 5.0, n), coms=rng.normal(size=(n, 3)) * 0.1,
                inertias=np.einsum("nij,nkj->nik", A, A) * 0.01 + 1e-3 * np.eye(3), gravity=rng.normal(size=3) * 5)


@settings(max_examples=120, deadline=None, derandomize=True)
@given(field=st.sampled_from(FIELDS), value=INVALID, n=st.integers(1, 5))
def test_an_invalid_tree_field_of_any_type_is_refused_naming_it(field, value, n):
    fields = chain(n, np.random.default_rng(n))
    fields[field] = value
    try:
        KinematicTree(**fields)
    except ValueError as exc:
        assert field in str(exc) or (field == "name" and "name and source" in str(exc)), str(exc)
    else:  # the only valid values drawn: a name that is a string, a dict of locked positions, no limits
        assert ((field == "name" and isinstance(value, str)) or (field == "locked" and isinstance(value, dict))
                or (value is None and field in ("lower", "upper", "velocity_limit", "effort_limit"))), value


@settings(max_examples=60, deadline=None, derandomize=True)
@given(n=st.integers(1, 9), seed=st.integers(0, 2**16), scale=st.floats(0.0, 20.0),
       regressor=st.sampled_from(["gravity", "velocity", "gravity+velocity"]))
def test_a_valid_tree_gives_finite_terms_and_an_spd_inertia(n, seed, scale, regressor):
    rng = np.random.default_rng(seed)
    system = RigidBodySystem(KinematicTree(**chain(n, rng)), regressor)
    xi = rng.uniform(-scale, scale, 2 * n)
    b, A, Q = system.evaluate(xi)
    assert np.all(np.isfinite(b)) and np.all(np.isfinite(A)) and np.all(np.isfinite(Q))
    assert np.linalg.eigvalsh(system.H(xi[0::2])).min() > 0
    np.testing.assert_allclose(A, A.T, atol=1e-9 * np.abs(A).max())


@settings(max_examples=80, deadline=None, derandomize=True)
@given(value=st.one_of(INVALID, st.lists(st.tuples(st.sampled_from(["gravity", "velocity", "mass"]),
                                                   st.one_of(st.integers(-2, 9), st.text(max_size=3))), max_size=3)))
def test_an_invalid_regressor_is_refused_naming_it(value):
    tree = shipped_tree("ur5")
    try:
        entries = parse_regressor(value, tree)
    except ValueError as exc:
        assert "regressor" in str(exc)
    else:
        assert all(0 <= j < 6 for _, j in entries) and len(entries) >= 1


def test_tree_structure_is_checked():
    fields = chain(3, np.random.default_rng(0))
    for change, message in ((dict(parents=[-1, 2, 0]), "parents"), (dict(joint_names=("a", "a", "b")), "distinct"),
                            (dict(axes=np.zeros((3, 3))), "axes"), (dict(rotations=np.ones((3, 3, 3))), "rotations"),
                            (dict(masses=[1.0, -1.0, 1.0]), "masses"),
                            (dict(lower=[0, 0, 0], upper=[-1, 0, 0]), "lower"),
                            (dict(effort_limit=[1, 0, 1]), "effort_limit"),
                            (dict(joint_names=tuple(f"j{i}" for i in range(MAX_JOINTS + 1))), "joint_names")):
        with pytest.raises(ValueError, match=message):
            KinematicTree(**{**fields, **change})
    massless = {**fields, "masses": np.zeros(3), "inertias": np.zeros((3, 3, 3))}
    with pytest.raises(ValueError, match="singular"):
        KinematicTree(**massless)


def test_defaults_and_shipped_names_are_checked():
    with pytest.raises(ValueError, match="robot must be"):
        robot_defaults("kuka")
    with pytest.raises(ValueError, match="uncertainty must be"):
        robot_defaults("ur5", "full")
    with pytest.raises(ValueError, match="robot must be"):
        shipped_tree("nao")
    assert robot_defaults("panda", "full")["basis"].shape == (49, 7, 7)
    assert math.isclose(shipped_tree("panda").masses.sum(), 4.970684 + 0.646926 + 3.228604 + 3.587895 + 1.225946
                        + 1.666555 + 0.735522 + 0.73 + 0.015 * 2, rel_tol=1e-12)  # the hand and fingers merged
