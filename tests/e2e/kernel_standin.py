"""A stand-in for the kernel's entry points in the cache tests.

It is made as they are (``iac_gym.engine.cache.jit`` and ``kernel.EntryPoint``, called with a
system's ``function_addresses`` first), so the package's code caches it, checks its files, discards
and rebuilds it when damaged and compiles it in memory when the folder is refused; but it
compiles in a fraction of a second, where the closed-loop field takes the better part of a
minute. The tests whose point is one of those rules use it; the tests of the kernel itself
(compiled once, shared by every system) use the kernel.
"""

import numpy as np

from iac_gym.engine.cache import jit
from iac_gym.engine.kernel import EntryPoint, function_addresses
from iac_gym.systems.base import system_terms


def no_terms(xi, t, params, b, A, Q):
    """A system's ``affine_terms`` that writes nothing (the stand-in does not call it)."""


@jit(error_model="numpy")
def doubled_sum(system, x):
    """2 sum(x) for x (N,)."""
    total = 0.0
    for value in x:
        total += value
    return 2.0 * total


entry = EntryPoint(doubled_sum)


def call() -> float:
    """The stand-in's value at (0, 1, 2): 6.0."""
    return entry(function_addresses(system_terms(no_terms)), np.arange(3.0))
