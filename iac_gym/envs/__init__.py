"""Gymnasium environments of iac-gym."""

from .two_link_iss import TwoLinkISSEnv
from .vector import TwoLinkISSVectorEnv

__all__ = ["TwoLinkISSEnv", "TwoLinkISSVectorEnv"]
