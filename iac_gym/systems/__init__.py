"""Systems of the paper's class (see ``base.ControlAffineSystem``)."""

from .actuator import SoftLandingActuator
from .base import ControlAffineSystem
from .rigid_body import KinematicTree, RigidBodySystem
from .three_link import ThreeLinkArm
from .two_link import TwoLinkArm

__all__ = ["ControlAffineSystem", "KinematicTree", "RigidBodySystem", "SoftLandingActuator", "ThreeLinkArm",
           "TwoLinkArm"]
