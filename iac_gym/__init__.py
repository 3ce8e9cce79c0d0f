"""iac-gym: learning-based modular indirect adaptive control as Gymnasium environments.

Importing the package registers the environments of ``ENV_IDS`` (each also reachable as
``"iac_gym:<id>"``), once: importing or reloading it again changes nothing. Registration names
each id's module by its entry point, so ``import iac_gym`` imports no environment, system or
compiled code, and touches no file: ``gym.make(id)`` imports what that id needs.
``ISSBanditEnv``, ``ISSBanditSpec`` and ``TwoLinkISSEnv`` are ``iac_gym.envs``'s, imported on
first use.
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"
__all__ = ["ENV_IDS", "EPISODIC_IDS", "ISSBanditEnv", "ISSBanditSpec", "TwoLinkISSEnv", "__version__"]

# id -> (module under iac_gym.envs, single env class, vector env class)
_PRESETS = {
    "TwoLinkISS-v0": ("two_link_iss", "TwoLinkISSEnv", "TwoLinkISSVectorEnv"),
    "TwoLinkISSFull-v0": ("two_link_iss", "TwoLinkISSFullEnv", "TwoLinkISSFullVectorEnv"),
    "ThreeLinkISS-v0": ("three_link_iss", "ThreeLinkISSEnv", "ThreeLinkISSVectorEnv"),
    "ThreeLinkISSFull-v0": ("three_link_iss", "ThreeLinkISSFullEnv", "ThreeLinkISSFullVectorEnv"),
    "SoftLandingISS-v0": ("actuator_iss", "SoftLandingISSEnv", "SoftLandingISSVectorEnv"),
    "PandaISS-v0": ("robot_iss", "PandaISSEnv", "PandaISSVectorEnv"),
    "PandaISSFull-v0": ("robot_iss", "PandaISSFullEnv", "PandaISSFullVectorEnv"),
    "UR5ISS-v0": ("robot_iss", "UR5ISSEnv", "UR5ISSVectorEnv"),
}
ENV_IDS = tuple(_PRESETS)
"""The registered environment ids."""

# Episodic ids (several trials per episode): registered too, but not bandits, so not in ENV_IDS.
_EPISODIC = {"TwoLinkISSAdapt-v0": ("two_link_iss", "TwoLinkISSAdaptEnv", "TwoLinkISSAdaptVectorEnv")}
EPISODIC_IDS = tuple(_EPISODIC)
"""The registered episodic adaptation ids (an episode is K trials on a truth drawn at reset)."""

# Each entry point wraps the environment in the package's passive checker (iac_gym.envs.checker: Gymnasium's
# checks, but a refused reset or step does not break the environment), so Gymnasium's own is off here.
for _id, (_module, _env, _vec) in {**_PRESETS, **_EPISODIC}.items():
    if _id not in registry:
        register(id=_id, entry_point=f"iac_gym.envs.checker:{_env}", disable_env_checker=True,
                 vector_entry_point=f"iac_gym.envs.{_module}:{_vec}")

_FROM_ENVS = ("ISSBanditEnv", "ISSBanditSpec", "TwoLinkISSEnv")


def __getattr__(name: str):
    if name in _FROM_ENVS:
        from . import envs

        return getattr(envs, name)
    raise AttributeError(f"module 'iac_gym' has no attribute {name!r}")
