"""Gymnasium environments of iac-gym: the generic ISS bandit env, its spec, and the presets.

``ISSBanditSpec`` holds a configuration, ``ISSBanditEnv(spec)`` is its environment and
``ISSBanditVectorEnv(N, spec=spec)`` its batched form; each registered id is a preset: a subclass
that builds its spec (``TwoLinkISSEnv`` from keyword arguments, the ``ConfiguredISSEnv``
subclasses from a system module's recommended configuration via ``spec_from_config``).
"""

from ..systems.base import entry_basis
from .actuator_iss import SoftLandingISSEnv, SoftLandingISSVectorEnv
from .adapt import ISSAdaptEnv, ISSAdaptVectorEnv
from .core import TrialCore
from .infos import trial_costs
from .iss_bandit import ISSBanditEnv
from .presets import ConfiguredISSEnv
from .robot_iss import (
                        PandaISSEnv,
                        PandaISSFullEnv,
                        PandaISSFullVectorEnv,
                        PandaISSVectorEnv,
                        UR5ISSEnv,
                        UR5ISSVectorEnv,
)
from .spec import ISSBanditSpec, spec_from_config
from .three_link_iss import ThreeLinkISSEnv, ThreeLinkISSFullEnv, ThreeLinkISSFullVectorEnv, ThreeLinkISSVectorEnv
from .two_link_iss import (
                           TwoLinkISSAdaptEnv,
                           TwoLinkISSAdaptVectorEnv,
                           TwoLinkISSEnv,
                           TwoLinkISSFullEnv,
                           TwoLinkISSFullVectorEnv,
                           TwoLinkISSVectorEnv,
)
from .vector import ISSBanditVectorEnv

__all__ = ["ConfiguredISSEnv", "ISSAdaptEnv", "ISSAdaptVectorEnv", "ISSBanditEnv", "ISSBanditSpec",
           "ISSBanditVectorEnv", "PandaISSEnv", "PandaISSFullEnv", "PandaISSFullVectorEnv", "PandaISSVectorEnv",
           "SoftLandingISSEnv", "SoftLandingISSVectorEnv", "ThreeLinkISSEnv",
           "ThreeLinkISSFullEnv", "ThreeLinkISSFullVectorEnv", "ThreeLinkISSVectorEnv", "TrialCore",
           "TwoLinkISSEnv", "TwoLinkISSFullEnv", "TwoLinkISSFullVectorEnv", "TwoLinkISSVectorEnv",
           "TwoLinkISSAdaptEnv", "TwoLinkISSAdaptVectorEnv", "entry_basis", "spec_from_config",
           "trial_costs", "UR5ISSEnv", "UR5ISSVectorEnv"]
