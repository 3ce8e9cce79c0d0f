"""iac-gym: learning-based modular indirect adaptive control as Gymnasium environments.

Importing the package registers ``TwoLinkISS-v0`` (also reachable as ``"iac_gym:TwoLinkISS-v0"``).
"""

from gymnasium.envs.registration import register, registry

from .envs import TwoLinkISSEnv

__version__ = "0.1.0"
__all__ = ["TwoLinkISSEnv", "__version__"]

if "TwoLinkISS-v0" not in registry:
    register(id="TwoLinkISS-v0", entry_point="iac_gym.envs.two_link_iss:TwoLinkISSEnv",
             vector_entry_point="iac_gym.envs.vector:TwoLinkISSVectorEnv")
