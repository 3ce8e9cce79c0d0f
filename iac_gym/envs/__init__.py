"""Gymnasium environments of iac-gym: the generic ISS bandit env, its spec, and the presets.

``ISSBanditSpec`` holds a configuration, ``ISSBanditEnv(spec)`` is its environment and
``ISSBanditVectorEnv(N, spec=spec)`` its batched form; each registered id is a preset: a subclass
that builds its spec (``TwoLinkISSEnv`` from keyword arguments, the ``ConfiguredISSEnv``
subclasses from a system module's recommended configuration via ``spec_from_config``). Each name
is imported from its module on first use (a preset imports its own system only).
"""

import importlib

_MODULES = {
    "ConfiguredISSEnv": "presets", "ISSAdaptEnv": "adapt", "ISSAdaptVectorEnv": "adapt", "ISSBanditEnv": "iss_bandit",
    "ISSBanditSpec": "spec", "ISSBanditVectorEnv": "vector", "PandaISSEnv": "robot_iss", "PandaISSFullEnv": "robot_iss",
    "PandaISSFullVectorEnv": "robot_iss", "PandaISSVectorEnv": "robot_iss", "SoftLandingISSEnv": "actuator_iss",
    "SoftLandingISSVectorEnv": "actuator_iss", "ThreeLinkISSEnv": "three_link_iss",
    "ThreeLinkISSFullEnv": "three_link_iss", "ThreeLinkISSFullVectorEnv": "three_link_iss",
    "ThreeLinkISSVectorEnv": "three_link_iss", "TrialCore": "core", "TwoLinkISSAdaptEnv": "two_link_iss",
    "TwoLinkISSAdaptVectorEnv": "two_link_iss", "TwoLinkISSEnv": "two_link_iss", "TwoLinkISSFullEnv": "two_link_iss",
    "TwoLinkISSFullVectorEnv": "two_link_iss", "TwoLinkISSVectorEnv": "two_link_iss", "spec_from_config": "spec",
    "UR5ISSEnv": "robot_iss", "UR5ISSVectorEnv": "robot_iss", "trial_costs": "infos",
}
__all__ = sorted([*_MODULES, "entry_basis"])


def __getattr__(name: str):
    if name == "entry_basis":
        from ..systems.base import entry_basis

        return entry_basis
    module = _MODULES.get(name)
    if module is None:
        raise AttributeError(f"module 'iac_gym.envs' has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)


def __dir__():
    return sorted(set(globals()) | set(__all__))
