"""Systems of the paper's class (see ``base.ControlAffineSystem``)."""

from .base import ControlAffineSystem
from .two_link import TwoLinkArm

__all__ = ["ControlAffineSystem", "TwoLinkArm"]
