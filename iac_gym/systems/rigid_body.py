"""Any fixed-base robot: a kinematic tree of revolute and prismatic joints as a system of the class.

``H(q) q'' + C(q, q') q' + G(q) = tau`` with the paper's additive uncertainty (eq.
uncertain_robot) ``q'' = H^-1 tau - H^-1 (C q' + G) + E Q(q, q')``. In the class form
``y^(r) = b + A u + E Q``: ``y = q`` (rad for a revolute joint, m for a prismatic one),
``r = (2, ..., 2)``, ``xi = [q1, q1', ..., qn, qn']``, ``u = tau`` (N m, or N),
``A = H^-1``, ``b = -H^-1 (C q' + G)`` and ``Q`` chosen by ``regressor``:

- ``"gravity"`` (the default, the paper's ``Q = -G(q)``, p = n): E maps the gravity torques to
  acceleration errors (a gravity model that is off). A joint whose axis stays vertical carries no
  gravity torque, so its column of E cannot be seen in any trial.
- ``"velocity"`` (``Q = -q'``, p = n): viscous friction the model lacks, in acceleration units.
- ``"gravity+velocity"`` (``Q = -[G(q), q']``, p = 2n): both.
- a sequence of ``(kind, joint)`` pairs, kind ``"gravity"`` or ``"velocity"``, joint a name or a
  0-based index: ``Q_k = -G_j(q)`` or ``Q_k = -q'_j``, in that order (e.g. velocity for the joints
  that carry no gravity torque and gravity for the others).

The tree is data: ``KinematicTree`` holds parents, joint types and axes, placements, masses,
centres of mass and inertias, and one compiled function (``_tree_dynamics``: CRBA for H, RNEA for
``C q' + G``) evaluates every tree, so a new robot compiles nothing. ``RigidBodySystem.from_urdf``
reads a URDF with Pinocchio (``pip install iac-gym[robots]``); the registered robots' trees ship
with the package (``iac_gym/systems/robots/``) and load without Pinocchio. Frames, conventions
and results are Pinocchio's (H, ``C q' + G`` and G agree with ``pin.crba``,
``pin.nonLinearEffects`` and ``pin.computeGeneralizedGravity`` to rounding; see the tests).
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from ..reference import PolynomialReference
from ..validate import check_array, check_finite, check_nonnegative_finite, real_array
from . import _tree_dynamics as _td
from .base import ControlAffineSystem, entry_basis

# What this module's API page documents; its classes are documented under iac_gym.systems.
__all__ = ["MAX_JOINTS", "ROBOTS", "panda_robot", "parse_regressor", "robot_defaults", "robot_files",
           "robot_regressor", "shipped_robot", "shipped_tree", "ur5_robot", "write_shipped_trees"]

MAX_JOINTS = _td.MAX_JOINTS
"""Most moving joints of a tree (each evaluation's scratch memory is sized for it, on the stack)."""
JOINT_TYPES = ("revolute", "prismatic")
REGRESSORS = ("gravity", "velocity", "gravity+velocity")
ROBOTS = ("panda", "ur5")
"""The robots whose trees ship with the package (``shipped_tree``)."""
_KINDS = {"gravity": _td.GRAVITY_TERM, "velocity": _td.VELOCITY_TERM}

_PIN_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _pinocchio():
    try:
        import pinocchio
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("reading a URDF needs Pinocchio: pip install 'iac-gym[robots]' (or pip install pin)") \
            from exc
    return pinocchio


@dataclass(frozen=True, eq=False)
class KinematicTree:
    """A fixed-base kinematic tree of n moving joints, each carrying one rigid body (validated).

    Joints are numbered so that a parent comes before its children (the order of Pinocchio's
    model). Arrays are over the n joints; every frame is the joint's own (Pinocchio's joint frame),
    in which its body's inertia is given.

    Args:
        joint_names: n distinct strings.
        parents: (n,) int, each joint's parent, ``-1`` for the base, ``parents[i] < i``.
        joint_types: n of ``"revolute"`` (q in rad) and ``"prismatic"`` (q in m).
        axes: (n, 3) the joint's axis in its frame (made unit length; nonzero).
        rotations, translations: (n, 3, 3) and (n, 3) m: the joint frame's placement in its
            parent's frame at q = 0 (``x_parent = R x + p``); R a rotation (det 1).
        masses: (n,) kg >= 0; coms: (n, 3) m, the body's centre of mass in the joint frame;
            inertias: (n, 3, 3) kg m^2, symmetric positive semi-definite, about the centre of mass.
        gravity: (3,) m/s^2, the gravitational acceleration in the base frame.
        lower, upper: (n,) position limits (rad or m; infinite for none), lower <= upper.
        velocity_limit: (n,) rad/s or m/s, > 0 (inf for none). effort_limit: (n,) N m or N, > 0.
        name: the robot's name. locked: the locked joints merged into their parents, name ->
            position. source: where the data comes from (a file name and its SHA-256), for display.

    Raises:
        ValueError: naming the argument, for anything of the wrong type, shape or range, or a tree
            whose inertia matrix is singular (a joint that moves no mass).
    """

    joint_names: tuple
    parents: np.ndarray
    joint_types: tuple
    axes: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    masses: np.ndarray
    coms: np.ndarray
    inertias: np.ndarray
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    velocity_limit: np.ndarray | None = None
    effort_limit: np.ndarray | None = None
    name: str = ""
    locked: dict = field(default_factory=dict)
    source: str = ""

    def __post_init__(self):
        names = self.joint_names
        if isinstance(names, str) or not isinstance(names, (tuple, list)) or not all(
                isinstance(x, str) for x in names):
            raise ValueError(f"joint_names must be a sequence of strings, got {names!r}")
        n = len(names)
        if not 1 <= n <= MAX_JOINTS:
            raise ValueError(f"joint_names must name 1 to {MAX_JOINTS} joints, got {n}")
        if len(set(names)) != n:
            raise ValueError(f"joint_names must be distinct, got {list(names)}")
        parents = real_array("parents", self.parents)
        if parents.shape != (n,) or not np.all(np.isfinite(parents)) or np.any(parents != np.round(parents)):
            raise ValueError(f"parents must be {n} integers, got {self.parents!r}")
        parents = parents.astype(np.int64)
        if np.any(parents < -1) or np.any(parents >= np.arange(n)):
            raise ValueError(f"parents must satisfy -1 <= parents[i] < i (a parent before its children), got "
                             f"{parents.tolist()}")
        types = self.joint_types
        if isinstance(types, str) or not isinstance(types, (tuple, list)) or len(types) != n or any(
                t not in JOINT_TYPES for t in types):
            raise ValueError(f"joint_types must be {n} of {JOINT_TYPES}, got {types!r}")
        axes = check_array("axes", self.axes, (n, 3))
        norms = np.linalg.norm(axes, axis=1)
        if np.any(norms < 1e-9):
            raise ValueError(f"axes must be nonzero, got {axes.tolist()}")
        axes = axes / norms[:, None]
        rotations = check_array("rotations", self.rotations, (n, 3, 3))
        for i, R in enumerate(rotations):
            if not (np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0):
                raise ValueError(f"rotations[{i}] must be a rotation matrix, got {R.tolist()}")
        translations = check_array("translations", self.translations, (n, 3))
        masses = check_array("masses", self.masses, (n,))
        if np.any(masses < 0):
            raise ValueError(f"masses must be >= 0 kg, got {masses.tolist()}")
        coms = check_array("coms", self.coms, (n, 3))
        inertias = check_array("inertias", self.inertias, (n, 3, 3))
        for i, I in enumerate(inertias):
            scale = max(1.0, float(np.abs(I).max()))
            if not np.allclose(I, I.T, rtol=0.0, atol=1e-12 * scale) or np.linalg.eigvalsh(I).min() < -1e-12 * scale:
                raise ValueError(f"inertias[{i}] must be symmetric positive semi-definite, got {I.tolist()}")
        inertias = 0.5 * (inertias + inertias.transpose(0, 2, 1))
        gravity = check_array("gravity", self.gravity, (3,), " (m/s^2, in the base frame)")
        limits = {}
        for name, default in (("lower", -np.inf), ("upper", np.inf), ("velocity_limit", np.inf),
                              ("effort_limit", np.inf)):
            value = getattr(self, name)
            arr = np.full(n, default) if value is None else real_array(name, value)
            if arr.shape != (n,) or np.any(np.isnan(arr)):
                raise ValueError(f"{name} must have {n} entries (numbers, inf for none), got {value!r}")
            limits[name] = arr
        if np.any(limits["lower"] > limits["upper"]):
            raise ValueError(f"lower must be <= upper, got {limits['lower'].tolist()}, {limits['upper'].tolist()}")
        for name in ("velocity_limit", "effort_limit"):
            if np.any(limits[name] <= 0):
                raise ValueError(f"{name} must be > 0 (inf for none), got {limits[name].tolist()}")
        if not isinstance(self.name, str) or not isinstance(self.source, str):
            raise ValueError(f"name and source must be strings, got {self.name!r}, {self.source!r}")
        if not isinstance(self.locked, dict) or not all(
                isinstance(k, str) and isinstance(v, numbers.Real) for k, v in self.locked.items()):
            raise ValueError(f"locked must map joint names to positions, got {self.locked!r}")
        values = dict(joint_names=tuple(names), parents=parents, joint_types=tuple(types), axes=axes,
                      rotations=rotations, translations=translations, masses=masses, coms=coms, inertias=inertias,
                      gravity=gravity, locked={k: float(v) for k, v in self.locked.items()}, **limits)
        for key, value in values.items():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, key, value)
        H = self.mass_matrix(np.zeros(n))
        if not np.all(np.isfinite(H)) or np.linalg.eigvalsh(H).min() <= 1e-12 * max(1.0, np.abs(H).max()):
            raise ValueError("the tree's inertia matrix H(0) is singular: some joint moves no mass or inertia")

    @property
    def n_joints(self) -> int:
        """n, the number of moving joints."""
        return len(self.joint_names)

    def joint_index(self, joint) -> int:
        """The 0-based index of ``joint`` (a name or an index); ValueError otherwise."""
        if isinstance(joint, str):
            if joint not in self.joint_names:
                raise ValueError(f"joint {joint!r} is not in the tree; its joints are {list(self.joint_names)}")
            return self.joint_names.index(joint)
        if isinstance(joint, numbers.Integral) and not isinstance(joint, bool) and 0 <= joint < self.n_joints:
            return int(joint)
        raise ValueError(f"joint must be a joint's name or an index in [0, {self.n_joints}), got {joint!r}")

    def params(self, regressor=()) -> np.ndarray:
        """The flat array the compiled functions read (``_tree_dynamics.BODY``), with the regressor's
        (kind, joint) entries (kind ``GRAVITY_TERM`` / ``VELOCITY_TERM``, joint an index)."""
        first = self.masses[:, None] * self.coms
        c = self.coms
        cc = np.einsum("ni,ni->n", c, c)
        shift = cc[:, None, None] * np.eye(3) - np.einsum("ni,nj->nij", c, c)  # parallel axes: about the origin
        origin = self.inertias + self.masses[:, None, None] * shift
        types = [_td.REVOLUTE if t == "revolute" else _td.PRISMATIC for t in self.joint_types]
        return _td.tree_params(self.parents, types, self.axes, self.rotations, self.translations, self.masses, first,
                               origin, self.gravity, regressor)

    def dynamics(self, q, q_dot=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(H(q) (n, n) kg m^2, C(q, q') q' + G(q) (n,) N m, G(q) (n,) N m)`` (prismatic joints: kg, N)."""
        n = self.n_joints
        q = check_array("q", q, (n,), " (one per joint)")
        q_dot = np.zeros(n) if q_dot is None else check_array("q_dot", q_dot, (n,), " (one per joint)")
        return _td.dynamics_at(q, q_dot, self._params0)

    def mass_matrix(self, q) -> np.ndarray:
        """H(q), (n, n): kg m^2 between revolute joints, kg between prismatic ones."""
        return self.dynamics(q)[0]

    @property
    def _params0(self) -> np.ndarray:
        cached = self.__dict__.get("_cached_params")
        if cached is None:
            cached = self.params()
            object.__setattr__(self, "_cached_params", cached)
        return cached

    # --- geometry (numpy; for energies, pictures and checks, not the hot path) --------------------
    def placements(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Each joint frame's rotation (n, 3, 3) and origin (n, 3) m in the base frame at q."""
        n = self.n_joints
        q = check_array("q", q, (n,), " (one per joint)")
        Rw, pw = np.empty((n, 3, 3)), np.empty((n, 3))
        for i in range(n):
            R, p = self.rotations[i], self.translations[i]
            a = self.axes[i]
            if self.joint_types[i] == "revolute":
                K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
                Rj = np.eye(3) + math.sin(q[i]) * K + (1.0 - math.cos(q[i])) * (K @ K)
                R, p = R @ Rj, p
            else:
                p = p + R @ (a * q[i])
            lam = self.parents[i]
            if lam < 0:
                Rw[i], pw[i] = R, p
            else:
                Rw[i], pw[i] = Rw[lam] @ R, pw[lam] + Rw[lam] @ p
        return Rw, pw

    def potential_energy(self, q) -> float:
        """Gravitational potential energy, J (zero with every centre of mass at the base's origin)."""
        Rw, pw = self.placements(q)
        com = pw + np.einsum("nij,nj->ni", Rw, self.coms)
        return float(-np.sum(self.masses * (com @ self.gravity)))

    def energy(self, q, q_dot) -> float:
        """Kinetic plus potential energy, J."""
        q_dot = check_array("q_dot", q_dot, (self.n_joints,), " (one per joint)")
        return float(0.5 * q_dot @ self.mass_matrix(q) @ q_dot) + self.potential_energy(q)

    # --- data in and out -----------------------------------------------------------------------
    def to_dict(self) -> dict:
        """A JSON-ready dict of the tree (``from_dict`` reads it back exactly)."""
        def arr(x):
            return np.asarray(x, dtype=float).tolist()
        return dict(name=self.name, source=self.source, joint_names=list(self.joint_names),
                    parents=self.parents.tolist(), joint_types=list(self.joint_types), axes=arr(self.axes),
                    rotations=arr(self.rotations), translations=arr(self.translations), masses=arr(self.masses),
                    coms=arr(self.coms), inertias=arr(self.inertias), gravity=arr(self.gravity),
                    lower=[_finite_or_none(x) for x in self.lower], upper=[_finite_or_none(x) for x in self.upper],
                    velocity_limit=[_finite_or_none(x) for x in self.velocity_limit],
                    effort_limit=[_finite_or_none(x) for x in self.effort_limit], locked=dict(self.locked))

    @classmethod
    def from_dict(cls, data: dict) -> "KinematicTree":
        """The tree of ``to_dict`` (limits given as None are infinite)."""
        if not isinstance(data, dict):
            raise ValueError(f"a tree must be a dict, got {type(data).__name__}")
        data = dict(data)
        for name, sign in (("lower", -1.0), ("upper", 1.0), ("velocity_limit", 1.0), ("effort_limit", 1.0)):
            if data.get(name) is not None:
                data[name] = [sign * np.inf if x is None else x for x in data[name]]
        unknown = set(data) - {f for f in cls.__dataclass_fields__}
        if unknown:
            raise ValueError(f"unknown keys {sorted(unknown)} in a tree")
        return cls(**data)

    def save(self, path) -> None:
        """Write ``to_dict`` as JSON to ``path``."""
        rows = [f" {json.dumps(key)}: {json.dumps(value)}" for key, value in self.to_dict().items()]
        Path(path).write_text("{\n" + ",\n".join(rows) + "\n}\n")

    @classmethod
    def load(cls, path) -> "KinematicTree":
        """Read a tree written by ``save``."""
        return cls.from_dict(json.loads(Path(path).read_text()))

    @classmethod
    def from_pinocchio(cls, model, name: str = "", locked: dict | None = None, source: str = "") -> "KinematicTree":
        """The tree of a Pinocchio ``Model`` (its joints in order; gravity and limits the model's).

        Joints: revolute (``RX``, ``RY``, ``RZ``, unaligned and the unbounded ``RUB*`` of a URDF's
        continuous joint, whose position here is the angle) and prismatic (``PX``, ``PY``, ``PZ``,
        unaligned). Other joints (floating, spherical, planar, helical, universal, composite,
        mimic) are refused with a ValueError naming them.
        """
        n = model.njoints - 1
        if n < 1:
            raise ValueError("the model has no moving joint")
        names, types, axes, rotations, translations, masses, coms, inertias = [], [], [], [], [], [], [], []
        lower, upper, vmax, emax = [], [], [], []
        for i in range(1, model.njoints):
            joint, jname = model.joints[i], model.names[i]
            short = joint.shortname()
            kind = short.replace("JointModel", "")
            if kind in ("RX", "RY", "RZ", "RUBX", "RUBY", "RUBZ"):
                types.append("revolute")
                axes.append(_PIN_AXES[kind[-1]])
            elif kind in ("PX", "PY", "PZ"):
                types.append("prismatic")
                axes.append(_PIN_AXES[kind[-1]])
            elif kind in ("RevoluteUnaligned", "RevoluteUnboundedUnaligned"):
                types.append("revolute")
                axes.append(np.array(joint.extract().axis))
            elif kind == "PrismaticUnaligned":
                types.append("prismatic")
                axes.append(np.array(joint.extract().axis))
            else:
                raise ValueError(f"joint {jname!r} is a {short}: only revolute and prismatic joints are supported "
                                 f"(lock it, or fix it in the URDF)")
            if joint.nv != 1:
                raise ValueError(f"joint {jname!r} has {joint.nv} degrees of freedom, not 1")
            names.append(jname)
            placement = model.jointPlacements[i]
            rotations.append(np.array(placement.rotation))
            translations.append(np.array(placement.translation))
            inertia = model.inertias[i]
            masses.append(float(inertia.mass))
            coms.append(np.array(inertia.lever))
            inertias.append(np.array(inertia.inertia))
            iq, iv = joint.idx_q, joint.idx_v
            if joint.nq == 1:
                lower.append(float(model.lowerPositionLimit[iq]))
                upper.append(float(model.upperPositionLimit[iq]))
            else:  # an unbounded joint's (cos, sin): no position limit
                lower.append(-np.inf)
                upper.append(np.inf)
            vmax.append(float(model.velocityLimit[iv]) if model.velocityLimit[iv] > 0 else np.inf)
            emax.append(float(model.effortLimit[iv]) if model.effortLimit[iv] > 0 else np.inf)
        parents = [int(model.parents[i]) - 1 for i in range(1, model.njoints)]
        big = 1e300  # Pinocchio's "no limit" is the largest double
        lower = [-np.inf if x <= -big else x for x in lower]
        upper = [np.inf if x >= big else x for x in upper]
        vmax = [np.inf if x >= big else x for x in vmax]
        emax = [np.inf if x >= big else x for x in emax]
        return cls(joint_names=tuple(names), parents=parents, joint_types=tuple(types), axes=np.array(axes, float),
                   rotations=np.array(rotations), translations=np.array(translations), masses=np.array(masses),
                   coms=np.array(coms), inertias=np.array(inertias), gravity=np.array(model.gravity.linear),
                   lower=lower, upper=upper, velocity_limit=vmax, effort_limit=emax, name=name or model.name,
                   locked=dict(locked or {}), source=source)

    @classmethod
    def from_urdf(cls, path, locked_joints=(), gravity=9.81) -> "KinematicTree":
        """Read a URDF with Pinocchio (``pin.buildModelFromUrdf``; its fixed joints are merged into
        their parents' bodies) and lock ``locked_joints``.

        Args:
            path: the URDF file (meshes are not read: the dynamics need none).
            locked_joints: joint names to lock (merged into their parents, as fixed joints are,
                by ``pin.buildReducedModel``), a sequence (locked at 0, or at the nearest limit if
                0 is outside them) or a dict name -> position (rad or m).
            gravity: m/s^2, a number g >= 0 (gravity ``-g`` along the base frame's z) or a
                3-vector (the gravitational acceleration in the base frame).

        Raises:
            ValueError: an unknown locked joint, a joint that is not revolute or prismatic, or
                invalid gravity. ImportError: Pinocchio is not installed.
        """
        pin = _pinocchio()
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"path must be a URDF file, got {str(path)!r}")
        g = _gravity_vector(gravity)
        model = pin.buildModelFromUrdf(str(path))
        if isinstance(locked_joints, str):
            locked_joints = (locked_joints,)
        positions = dict(locked_joints) if isinstance(locked_joints, dict) else {j: None for j in locked_joints}
        q_ref = pin.neutral(model)
        ids = []
        for jname, position in positions.items():
            if not isinstance(jname, str) or not model.existJointName(jname) or jname == "universe":
                raise ValueError(f"locked_joints: {jname!r} is not a joint of {path.name}; its joints are "
                                 f"{[model.names[i] for i in range(1, model.njoints)]}")
            jid = model.getJointId(jname)
            joint = model.joints[jid]
            lo, hi = model.lowerPositionLimit[joint.idx_q], model.upperPositionLimit[joint.idx_q]
            if position is None:
                position = min(max(0.0, lo), hi) if joint.nq == 1 else 0.0
            position = check_finite(f"locked_joints[{jname!r}]", position)
            if joint.nq == 1:
                q_ref[joint.idx_q] = position
            else:
                q_ref[joint.idx_q:joint.idx_q + 2] = (math.cos(position), math.sin(position))
            positions[jname] = position
            ids.append(jid)
        if ids:
            model = pin.buildReducedModel(model, ids, q_ref)
        model.gravity.linear = g
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        return cls.from_pinocchio(model, locked=positions, source=f"{path.name} (sha256 {digest}...)")


def _finite_or_none(x):
    return float(x) if np.isfinite(x) else None


def _gravity_vector(gravity) -> np.ndarray:
    if isinstance(gravity, (numbers.Real, np.ndarray)) and np.ndim(gravity) == 0:
        return np.array([0.0, 0.0, -check_nonnegative_finite("gravity", gravity, "m/s^2")])
    return check_array("gravity", gravity, (3,), " (m/s^2, in the base frame)")


def parse_regressor(regressor, tree: KinematicTree) -> tuple[tuple[int, int], ...]:
    """The (kind, joint index) entries of a regressor (see the module docstring); ValueError otherwise."""
    n = tree.n_joints
    if isinstance(regressor, str):
        if regressor not in REGRESSORS:
            raise ValueError(f"regressor must be one of {REGRESSORS} or a sequence of (kind, joint) pairs, got "
                             f"{regressor!r}")
        kinds = regressor.split("+")
        return tuple((_KINDS[k], j) for k in kinds for j in range(n))
    try:
        entries = list(regressor)
    except TypeError:
        raise ValueError(f"regressor must be one of {REGRESSORS} or a sequence of (kind, joint) pairs, got "
                         f"{regressor!r}") from None
    out = []
    for entry in entries:
        if not isinstance(entry, (tuple, list)) or len(entry) != 2 or entry[0] not in _KINDS:
            raise ValueError(f"regressor entries must be (kind, joint) pairs with kind in {tuple(_KINDS)}, got "
                             f"{entry!r}")
        try:
            j = tree.joint_index(entry[1])
        except ValueError as exc:
            raise ValueError(f"regressor: {exc}") from None
        out.append((_KINDS[entry[0]], j))
    if not out or len(set(out)) != len(out):
        raise ValueError(f"regressor must have at least one entry and no repeated entry, got {regressor!r}")
    return tuple(out)


class RigidBodySystem(ControlAffineSystem):
    """A fixed-base robot (a ``KinematicTree``) as a system of the class; see the module docstring.

    Args:
        tree: the ``KinematicTree``.
        regressor: ``"gravity"`` (default, ``Q = -G(q)``), ``"velocity"`` (``Q = -q'``),
            ``"gravity+velocity"`` or a sequence of ``(kind, joint)`` pairs.

    Attributes:
        tree, regressor_entries ((kind, joint index) pairs), joint_names, effort_limit (the URDF's
        effort limits, N m or N: pass ``input_limit=system.effort_limit`` to an environment to clip
        the torques to them), velocity_limit (rad/s or m/s), lower, upper (rad or m),
        regressor_names and regressor_units (labels of Q's entries).
    """

    relative_degrees: tuple[int, ...] = ()
    affine_terms = _td.rigid_body_affine_terms

    def __init__(self, tree: KinematicTree, regressor="gravity"):
        if not isinstance(tree, KinematicTree):
            raise ValueError(f"tree must be a KinematicTree, got {type(tree).__name__}")
        self.tree = tree
        self.regressor_entries = parse_regressor(regressor, tree)
        self.regressor = regressor
        n = tree.n_joints
        self.relative_degrees = (2,) * n
        self.regressor_dim = len(self.regressor_entries)
        self.params = tree.params(self.regressor_entries)
        self.params.setflags(write=False)

    @classmethod
    def from_urdf(cls, path, locked_joints=(), gravity=9.81, regressor="gravity") -> "RigidBodySystem":
        """The robot of a URDF file (read by Pinocchio; see ``KinematicTree.from_urdf``)."""
        return cls(KinematicTree.from_urdf(path, locked_joints=locked_joints, gravity=gravity), regressor)

    # --- names, units, limits ------------------------------------------------------------------
    @property
    def joint_names(self) -> tuple[str, ...]:
        """The URDF's names of the n moving joints, in the tree's order."""
        return self.tree.joint_names

    @property
    def joint_units(self) -> tuple[str, ...]:
        """``"rad"`` or ``"m"`` per joint (the unit of q_i)."""
        return tuple("rad" if t == "revolute" else "m" for t in self.tree.joint_types)

    @property
    def effort_limit(self) -> np.ndarray:
        """The effort limits (n,), N m (revolute) or N (prismatic); inf where the URDF gives none."""
        return self.tree.effort_limit.copy()

    @property
    def velocity_limit(self) -> np.ndarray:
        """The velocity limits (n,), rad/s or m/s; inf where the URDF gives none."""
        return self.tree.velocity_limit.copy()

    @property
    def lower(self) -> np.ndarray:
        """The lower position limits (n,), rad or m; -inf where the URDF gives none."""
        return self.tree.lower.copy()

    @property
    def upper(self) -> np.ndarray:
        """The upper position limits (n,), rad or m; inf where the URDF gives none."""
        return self.tree.upper.copy()

    @property
    def regressor_names(self) -> tuple[str, ...]:
        """``-G(joint)`` or ``-q'(joint)`` per entry of Q."""
        return tuple(f"-G({self.joint_names[j]})" if k == _td.GRAVITY_TERM else f"-q'({self.joint_names[j]})"
                     for k, j in self.regressor_entries)

    @property
    def regressor_units(self) -> tuple[str, ...]:
        """The unit of each entry of Q: N m (N) for a gravity entry, rad/s (m/s) for a velocity one."""
        units = self.joint_units
        return tuple(("N m" if units[j] == "rad" else "N") if k == _td.GRAVITY_TERM else f"{units[j]}/s"
                     for k, j in self.regressor_entries)

    @property
    def parameter_units(self) -> tuple[str, ...]:
        """The unit of each entry of E (m x p, row-major): acceleration of row i per unit of Q_k."""
        units = self.joint_units
        out = []
        for i in range(self.n_outputs):
            for k, j in self.regressor_entries:
                if k == _td.VELOCITY_TERM:
                    out.append("1/s" if units[i] == units[j] else f"{units[i]}/{units[j]}/s")
                else:
                    out.append({("rad", "rad"): "1/(kg m^2)", ("m", "m"): "1/kg", ("rad", "m"): "1/(kg m)",
                                ("m", "rad"): "1/(kg m)"}[(units[i], units[j])])
        return tuple(out)

    # --- dynamics (Python side) ----------------------------------------------------------------
    def H(self, q) -> np.ndarray:
        """Inertia matrix H(q), (n, n)."""
        return self.tree.mass_matrix(q)

    def nle(self, q, q_dot) -> np.ndarray:
        """Nonlinear effects C(q, q') q' + G(q), (n,), N m or N."""
        return self.tree.dynamics(q, q_dot)[1]

    def G(self, q) -> np.ndarray:
        """Gravity torques G(q), (n,), N m or N."""
        return self.tree.dynamics(q)[2]

    def energy(self, q, q_dot) -> float:
        """Kinetic plus potential energy, J."""
        return self.tree.energy(q, q_dot)

    def inverse_dynamics(self, q, q_dot, q_ddot) -> np.ndarray:
        """The torques H(q) q'' + C(q, q') q' + G(q) (n,) of the nominal model (no uncertainty)."""
        H, nle, _ = self.tree.dynamics(q, q_dot)
        return H @ check_array("q_ddot", q_ddot, (self.n_outputs,), " (one per joint)") + nle

    def with_payload(self, payload: float) -> "RigidBodySystem":
        """This robot with a point mass ``payload`` (kg) at the origin of its last joint's frame
        (the flange of a serial arm): that body's mass, centre of mass and inertia change."""
        payload = check_nonnegative_finite("payload", payload, "kg")
        t = self.tree
        i = t.n_joints - 1
        masses, coms, inertias = t.masses.copy(), t.coms.copy(), t.inertias.copy()
        m = masses[i] + payload
        c = masses[i] * coms[i] / m if m > 0 else coms[i]
        d_old, d_new = coms[i] - c, -c
        inertias[i] = (inertias[i] + masses[i] * (d_old @ d_old * np.eye(3) - np.outer(d_old, d_old))
                       + payload * (d_new @ d_new * np.eye(3) - np.outer(d_new, d_new)))
        masses[i], coms[i] = m, c
        fields = {k: getattr(t, k) for k in t.__dataclass_fields__}
        fields.update(masses=masses, coms=coms, inertias=inertias)
        return RigidBodySystem(KinematicTree(**fields), self.regressor)

    def limit_check(self, reference: PolynomialReference, t_final: float, samples: int = 2001) -> dict:
        """How close the nominal motion along ``reference`` comes to the URDF's limits: the largest
        ratios over [0, t_final] (``samples`` times) of |q_d| to the position range (``position``,
        1 is on a limit: ``max((q_d - mid) / half-range)``), |q_d'| to ``velocity_limit``
        (``velocity``) and |tau_d| to ``effort_limit`` (``effort``, tau_d the nominal model's torque
        H q_d'' + C q_d' + G along the reference), each (n,); <= 1 means within the limits."""
        t = np.linspace(0.0, float(t_final), int(samples))
        q, qd, qdd = (reference.evaluate(t, order) for order in (0, 1, 2))
        mid, half = 0.5 * (self.upper + self.lower), 0.5 * (self.upper - self.lower)
        with np.errstate(invalid="ignore", divide="ignore"):
            position = np.where(np.isfinite(half), np.abs(q - mid) / half, 0.0).max(axis=0)
            tau = np.array([self.inverse_dynamics(a, b, c) for a, b, c in zip(q, qd, qdd)])
            velocity = (np.abs(qd) / self.velocity_limit).max(axis=0)
            effort = (np.abs(tau) / self.effort_limit).max(axis=0)
        return dict(position=position, velocity=velocity, effort=effort)


# --- the shipped robots ---------------------------------------------------------------------------
def robot_files(name: str) -> dict:
    """Paths of a shipped robot's files: ``urdf``, ``tree`` (its JSON) and ``licence``."""
    if name not in ROBOTS:
        raise ValueError(f"robot must be one of {ROBOTS}, got {name!r}")
    folder = resources.files("iac_gym.systems") / "robots"
    return dict(urdf=Path(str(folder / f"{name}.urdf")), tree=Path(str(folder / f"{name}.json")),
                licence=Path(str(folder / f"LICENSE-{name}")))


_SHIPPED_LOCKS = {"panda": {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}, "ur5": {}}


def shipped_tree(name: str) -> KinematicTree:
    """A shipped robot's tree, read from its JSON (no Pinocchio needed): ``"panda"`` (Franka Emika
    Panda, 7 joints, fingers locked) or ``"ur5"`` (Universal Robots UR5, 6 joints)."""
    return KinematicTree.load(robot_files(name)["tree"])


def shipped_robot(robot: str = "panda", regressor="gravity", gravity: float | None = None) -> RigidBodySystem:
    """``RigidBodySystem`` of a shipped robot (``shipped_tree``); ``gravity`` (m/s^2, along -z)
    replaces the tree's 9.81."""
    tree = shipped_tree(robot)
    if gravity is not None:
        fields = {k: getattr(tree, k) for k in tree.__dataclass_fields__}
        fields["gravity"] = _gravity_vector(gravity)
        tree = KinematicTree(**fields)
    return RigidBodySystem(tree, regressor)


def write_shipped_trees() -> list[Path]:
    """Extract every shipped robot's tree from its URDF with Pinocchio into its JSON (run by
    ``python -m iac_gym.systems.robots``); returns the files written."""
    written = []
    for name in ROBOTS:
        files = robot_files(name)
        KinematicTree.from_urdf(files["urdf"], locked_joints=_SHIPPED_LOCKS[name]).save(files["tree"])
        written.append(files["tree"])
    return written


# --- the registered robots' learning problems -------------------------------------------------------
_ROBOT_PROBLEMS = {
    # q0: the arm's usual start posture ("ready"; "home" for the UR5), qf: where the reference goes
    # (rad), t_final (s), velocity: the joints whose Q entry is -q' (no gravity torque on their axis),
    # scale: the half-width of each column of E's box (see robot_defaults).
    "panda": dict(q0=(0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785), qf=(1.47, 0.13, -2.33, -0.55, -2.64, 2.68, -1.09),
                  t_final=3.0, velocity=("panda_joint1",), scale=(2.98, 0.261, 0.373, 0.104, 4.49, 0.553, 134.0),
                  structures=("row", "full")),
    "ur5": dict(q0=(0.0, -1.571, 1.571, -1.571, -1.571, 0.0), qf=(1.5, -0.6, 0.4, -2.6, -0.3, 1.6),
                t_final=3.0, velocity=("shoulder_pan_joint", "wrist_2_joint", "wrist_3_joint"),
                scale=(7.41, 0.153, 0.216, 20.4, 8.75, 6.95), structures=("diagonal",)),
}
_TRUTH = (0.5, 0.4, -0.3, 0.6, 0.3, -0.4, 0.5)  # in units of the box's half-widths


def robot_regressor(robot: str) -> tuple:
    """A registered robot's regressor, one entry per joint: ``("velocity", joint)`` (``-q'_j``) for
    the joints whose axis carries no gravity torque along the reference (the Panda's joint 1, the
    UR5's joints 1, 5 and 6: a vertical axis, or a body whose centre of mass lies on it),
    ``("gravity", joint)`` (``-G_j(q)``) for the others."""
    if robot not in _ROBOT_PROBLEMS:
        raise ValueError(f"robot must be one of {tuple(_ROBOT_PROBLEMS)}, got {robot!r}")
    velocity = _ROBOT_PROBLEMS[robot]["velocity"]
    return tuple(("velocity" if name in velocity else "gravity", name) for name in shipped_tree(robot).joint_names)


def robot_defaults(robot: str = "panda", uncertainty: str | None = None) -> dict:
    """Recommended configuration of a registered robot's learning problem (fresh arrays each call).

    ``robot="panda"`` (Franka Emika Panda, fingers locked, n = 7) with ``uncertainty="row"``
    (``PandaISS-v0``, d = 7, the default): E's first row, seven uncertain terms in joint 1's
    acceleration, linearly dependent at every instant (the paper's Remark 1 and first-row choice);
    ``"full"`` (``PandaISSFull-v0``, d = 49): every entry. ``robot="ur5"`` (Universal Robots UR5,
    n = 6) with ``"diagonal"`` (``UR5ISS-v0``, d = 6, the default): each joint's own term.
    ``E_hat = sum_k theta_k basis[k]``; E is n x n with the regressor of ``robot_regressor``.

    Choices (the paper is silent; figures from ``python benchmarks/system_configs.py``): the
    paper's gains ``Kp = 10 1/s^2``, ``Kd = 5 1/s`` on every joint, ``W = 100 I``, a 3 s trial,
    one rest-to-rest quintic per joint from the arm's usual start posture (the Panda's "ready",
    the UR5's "home") to a posture within the joint limits (at most 91 % of any joint's half-range
    from its centre, 67 % of any velocity limit, 35 % of any effort limit for the nominal torques).

    - **Visibility.** With the paper's ``Q = -G`` a joint whose axis stays vertical (both arms'
      joint 1) or whose bodies' centres of mass lie on its axis (the UR5's wrists 2 and 3) carries
      no gravity torque: its column of E is invisible. Those joints' entries of Q are ``-q'_j``
      (viscous friction the model lacks) instead.
    - **Box.** Each column's range is scaled so that, at the truth, every parameter moves J
      equally (the Hessian of J in the normalised parameters has unit diagonal, measured): the
      error dynamics of every joint are the same (same gains, the same robust term), so the
      sensitivity of J depends on the column (the signal Q_j) only. The truth is
      ``(0.5, 0.4, -0.3, 0.6, 0.3, -0.4, 0.5)`` of the half-widths (``"full"``: fixed draws in
      +-0.6).
    - **Reference.** Along a rest-to-rest quintic every joint moves along one straight line in joint
      space, so the seven signals of a row are smooth functions of one variable and nearly
      dependent: among 40 end postures (the most independent raw signals of 800 drawn within the
      limits), this one gives the best-conditioned Hessian for the row. The UR5's diagonal is
      separable (each parameter acts on its own joint).
    - **Figures.** ``J(theta = 0)``: 1.69 (row), 3.22 (full), 0.53 (UR5). J's Hessian at the truth
      in the normalised parameters: eigenvalues 7.8e-4 to 3.6 for the row (condition 4.7e3; no flat
      direction, two nearly so), the same seven eigenvalues seven times for the full E (each row of E
      acts on its own joint through the same error dynamics), 0.999 to 1.005 for the UR5. Every
      trial on the box's corners (all of them; 200 random ones for d = 49) and at 200 random points
      ends ok, with ``|z|`` at most 0.34, 0.66 and 0.09.
    """
    if robot not in _ROBOT_PROBLEMS:
        raise ValueError(f"robot must be one of {tuple(_ROBOT_PROBLEMS)}, got {robot!r}")
    problem = _ROBOT_PROBLEMS[robot]
    if uncertainty is None:
        uncertainty = problem["structures"][0]
    if not isinstance(uncertainty, str) or uncertainty not in problem["structures"]:
        raise ValueError(f"uncertainty must be one of {problem['structures']} for {robot}, got {uncertainty!r}")
    n = len(problem["q0"])
    if uncertainty == "row":
        entries, truth = [(0, j) for j in range(n)], np.array(_TRUTH[:n])
    elif uncertainty == "diagonal":
        entries, truth = [(j, j) for j in range(n)], np.array(_TRUTH[:n])
    else:
        entries = [(i, j) for i in range(n) for j in range(n)]
        truth = np.round(np.random.default_rng(7).uniform(-0.6, 0.6, n * n), 1)
    half = np.array([problem["scale"][j] for _, j in entries])
    return dict(system=_FACTORIES[robot], system_kwargs={}, gains=[(10.0, 5.0)] * n, cost_weight=100.0 * np.eye(2 * n),
                t_final=problem["t_final"], y_start=np.array(problem["q0"]), y_final=np.array(problem["qf"]),
                basis=entry_basis((n, n), entries), low=-half, high=half, true_theta=truth * half)


def panda_robot(gravity: float = 9.81) -> RigidBodySystem:
    """The Franka Emika Panda (fingers locked) with the regressor of ``PandaISS-v0``
    (``robot_regressor("panda")``).

    Args:
        gravity: the gravitational acceleration, m/s^2, along the base frame's -z (>= 0).
    """
    return shipped_robot("panda", robot_regressor("panda"), gravity)


def ur5_robot(gravity: float = 9.81) -> RigidBodySystem:
    """The Universal Robots UR5 with the regressor of ``UR5ISS-v0`` (``robot_regressor("ur5")``).

    Args:
        gravity: the gravitational acceleration, m/s^2, along the base frame's -z (>= 0).
    """
    return shipped_robot("ur5", robot_regressor("ur5"), gravity)


_FACTORIES = {"panda": panda_robot, "ur5": ur5_robot}
