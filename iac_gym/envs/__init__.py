"""Gymnasium environments of iac-gym."""

from .two_link_iss import TwoLinkISSEnv

__all__ = ["TwoLinkISSEnv"]
