"""Truths that change between trials: a step change, a slow random walk, a fresh draw.

A schedule gives the plant's true theta for each trial k = 0, 1, ... of an environment, counted
from its last seeded ``reset``; random schedules draw from the environment's truth generator,
``numpy.random.default_rng((seed, TRUTH_STREAM))`` for ``reset(seed=seed)``, so a seed fixes
the whole sequence of truths (and it is independent of the measurement noise's stream).
The truth acts in the plant only: the controller and the learners never receive it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..validate import check_box, check_integer, check_positive_finite, real_array

TRUTH_STREAM = 24301
"""Second entry of the truth generator's seed: ``default_rng((seed, TRUTH_STREAM))``."""


class TruthSchedule:
    """Base of the schedules: ``truth(k, base, current, rng, low, high)`` -> theta of trial k (d,).

    ``base`` is the environment's truth before any change (its ``true_theta``, or the one set by
    ``reset(options=...)``), ``current`` the truth of trial k - 1 (``base`` for k = 0), ``rng``
    the truth generator, ``low``/``high`` the box (d,).
    """

    def truth(self, k: int, base: np.ndarray, current: np.ndarray, rng: np.random.Generator,
              low: np.ndarray, high: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def check(self, d: int, low: np.ndarray, high: np.ndarray) -> None:
        """Raise ValueError unless the schedule fits d parameters and the action box low, high (d,)."""


@dataclass(frozen=True)
class StepChange(TruthSchedule):
    """The truth jumps to ``to`` (d,) at trial ``trial`` (>= 0) and stays there."""

    trial: int
    to: Any

    def __post_init__(self):
        object.__setattr__(self, "trial", check_integer("trial", self.trial, 0, 2**62))
        to = real_array("to", self.to)
        if to.ndim != 1 or not np.all(np.isfinite(to)):
            raise ValueError(f"to must be a vector of finite numbers, got {self.to!r}")
        object.__setattr__(self, "to", to)

    def check(self, d: int, low: np.ndarray, high: np.ndarray) -> None:
        if self.to.shape != (d,):
            raise ValueError(f"StepChange.to must have {d} entries (one per parameter), got {self.to.shape[0]}")

    def truth(self, k, base, current, rng, low, high):
        return base.copy() if k < self.trial else self.to.copy()


@dataclass(frozen=True)
class RandomWalk(TruthSchedule):
    """theta_k = clip(theta_{k-1} + std * N(0, I), low, high) from theta_0 = base (std per trial,
    in units of theta)."""

    std: float

    def __post_init__(self):
        object.__setattr__(self, "std", check_positive_finite("std", self.std))

    def truth(self, k, base, current, rng, low, high):
        if k == 0:
            return base.copy()
        return np.clip(current + self.std * rng.standard_normal(current.shape[0]), low, high)


@dataclass(frozen=True)
class RandomDraw(TruthSchedule):
    """A fresh truth uniform in [low, high] (default: the action box) at every trial of a bandit
    env, or at every ``reset`` of the episodic env. The bounds are finite, low < high, with a finite
    width ``high - low``."""

    low: Any = None
    high: Any = None

    def __post_init__(self):
        for name in ("low", "high"):
            value = getattr(self, name)
            if value is not None:
                arr = real_array(name, value)
                if arr.ndim != 1 or not np.all(np.isfinite(arr)):
                    raise ValueError(f"{name} must be None or a vector of finite numbers, got {value!r}")
                object.__setattr__(self, name, arr)
        if self.low is not None and self.high is not None:
            if self.low.shape != self.high.shape:
                raise ValueError(f"low and high must have the same length, got {self.low.shape[0]} and "
                                 f"{self.high.shape[0]}")
            check_box("low", self.low, "high", self.high, self.low.shape[0])

    def check(self, d: int, low: np.ndarray, high: np.ndarray) -> None:
        """Raise ValueError unless the schedule fits d parameters and its draw's box (its own
        bounds where given, else the action box ``low``/``high``) is a valid box."""
        for name in ("low", "high"):
            value = getattr(self, name)
            if value is not None and value.shape != (d,):
                raise ValueError(f"RandomDraw.{name} must have {d} entries, got {value.shape[0]}")
        lo, hi = self.bounds(low, high)
        check_box("RandomDraw.low" if self.low is not None else "low", lo,
                  "RandomDraw.high" if self.high is not None else "high", hi, d)

    def bounds(self, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The draw's box: its own bounds where given, else the action box."""
        return (low if self.low is None else self.low), (high if self.high is None else self.high)

    def truth(self, k, base, current, rng, low, high):
        lo, hi = self.bounds(low, high)
        return rng.uniform(lo, hi)


def truth_rng(seed: int | None) -> np.random.Generator:
    """The truth generator of ``reset(seed=seed)`` (fresh entropy for None)."""
    return np.random.default_rng(None if seed is None else (int(seed), TRUTH_STREAM))
