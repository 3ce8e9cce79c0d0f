"""Systems of the paper's class (see ``base.ControlAffineSystem``); each imported on first use."""

import importlib

_MODULES = {"ControlAffineSystem": "base", "KinematicTree": "rigid_body", "RigidBodySystem": "rigid_body",
            "SoftLandingActuator": "actuator", "ThreeLinkArm": "three_link", "TwoLinkArm": "two_link"}
__all__ = sorted(_MODULES)


def __getattr__(name: str):
    module = _MODULES.get(name)
    if module is None:
        raise AttributeError(f"module 'iac_gym.systems' has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)


def __dir__():
    return sorted(set(globals()) | set(__all__))
