"""``agents.make(name, action_space, seed=..., **kwargs)``, mirroring ``gym.make``."""

from __future__ import annotations

import difflib
import inspect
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
    signature = inspect.signature(SB3Agent)  # what make checks the keyword arguments against
    factory.__signature__ = signature.replace(parameters=[p for n, p in signature.parameters.items() if n != "algo"])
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


class UnknownArgumentError(TypeError, ValueError):
    """A keyword argument the learner does not take: a ``TypeError``, as Python raises for one, and
    a ``ValueError``, as the other refusals of ``make``. The message names the closest valid ones."""


def check_arguments(name: str, factory: Callable[..., Agent], kwargs: dict) -> None:
    """Refuse the keyword arguments ``factory`` (registered as ``name``) does not take, naming the
    closest it does (``difflib``); a factory with a ``**`` catch-all is not checked."""
    try:
        parameters = inspect.signature(factory).parameters.values()
    except (TypeError, ValueError):  # no signature to check against
        return
    if any(p.kind is p.VAR_KEYWORD for p in parameters):
        return
    valid = [p.name for p in parameters
             if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name not in ("action_space", "seed")]
    unknown = [key for key in kwargs if key not in valid]
    if unknown:
        hints = [f"{key!r}" + (f" (did you mean {' or '.join(map(repr, close))}?)" if close else "")
                 for key in unknown for close in [difflib.get_close_matches(key, valid, n=3, cutoff=0.6)]]
        raise UnknownArgumentError(f"unknown argument{'s' * (len(hints) > 1)} of learner {name!r}: "
                                   f"{', '.join(hints)}; the arguments are {', '.join(valid)}")


def make(name: str, action_space, seed: int | None = None, **kwargs) -> Agent:
    """Create a registered learner by name (case-insensitive); ``"best"`` is the recommended one.

    A keyword argument the learner does not take raises ``UnknownArgumentError`` (a ``TypeError``,
    as Python's own was, and a ``ValueError``, as every other refusal) naming the closest ones it
    does: ``kapa=2`` -> "unknown argument of learner 'best': 'kapa' (did you mean 'kappa'?)".
    """
    if not isinstance(name, str):
        raise ValueError(f"name must be a learner's name, one of {', '.join(names())}; got {name!r}")
    key = name.lower()
    if key == "best":
        key = BEST
    if key not in _REGISTRY:
        raise ValueError(f"unknown learner {name!r}; registered: {', '.join(names())}")
    check_arguments(name, _REGISTRY[key], kwargs)
    return _REGISTRY[key](action_space, seed=seed, **kwargs)
