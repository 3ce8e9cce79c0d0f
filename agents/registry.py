"""``agents.make(name, action_space, seed=..., **kwargs)``, mirroring ``gym.make``."""

from __future__ import annotations

from typing import Callable

from .base import Agent
from .gpucb import GPUCB
from .mes import MES
from .quadgp import QuadGP
from .random_search import RandomSearch
from .safeopt import SafeOpt
from .sb3 import SB3Agent

BEST = "quadgp"
"""The project's recommended sample-efficient learner (``agents.make("best", ...)``)."""


def _sb3(algo: str) -> Callable[..., Agent]:
    def factory(action_space, seed=None, **kwargs):
        return SB3Agent(action_space, seed=seed, algo=algo, **kwargs)

    factory.__doc__ = f"SB3Agent(algo={algo!r})"
    return factory


_REGISTRY: dict[str, Callable[..., Agent]] = {
    "mes": MES,
    "gpucb": GPUCB,
    "random": RandomSearch,
    "quadgp": QuadGP,
    "safeopt": SafeOpt,
    "ppo": _sb3("PPO"),
    "a2c": _sb3("A2C"),
    "sac": _sb3("SAC"),
    "td3": _sb3("TD3"),
}


def names() -> list[str]:
    """Registered learner names, ``"best"`` included."""
    return sorted([*_REGISTRY, "best"])


def register(name: str, factory: Callable[..., Agent]) -> None:
    """Add a learner: ``factory(action_space, seed=..., **kwargs)`` must return an Agent."""
    if name in _REGISTRY or name == "best":
        raise ValueError(f"a learner named {name!r} is already registered")
    _REGISTRY[name] = factory


def make(name: str, action_space, seed: int | None = None, **kwargs) -> Agent:
    """Create a registered learner by name (case-insensitive); ``"best"`` is the recommended one."""
    if not isinstance(name, str):
        raise ValueError(f"name must be a learner's name, one of {', '.join(names())}; got {name!r}")
    key = name.lower()
    if key == "best":
        key = BEST
    if key not in _REGISTRY:
        raise ValueError(f"unknown learner {name!r}; registered: {', '.join(names())}")
    return _REGISTRY[key](action_space, seed=seed, **kwargs)
