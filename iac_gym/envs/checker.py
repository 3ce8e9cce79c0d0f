"""The ``gym.make`` entry points of the registered ids: each environment in Gymnasium's passive checker,
with a refused call left unchecked.

Gymnasium's ``PassiveEnvChecker`` checks the first ``reset``, ``step`` and ``render`` of an
environment, but marks each as checked *before* calling it. A first ``reset`` that the environment
refuses (``reset(options={"true_theta": [nan, 0]})`` raises ``ValueError``, as it should) therefore
leaves the checker without the reset's data, and the next ``reset(seed=0)`` and ``step(action)``
then raise ``TypeError: cannot unpack non-iterable NoneType object`` from the checker itself
(``CartPole-v1`` does the same). The ids of this package are registered with Gymnasium's checker
off (``disable_env_checker=True`` in their registration) and their entry points here wrap the
environment in ``PassiveEnvChecker`` below instead: the same checks, counted as done only when the
call returns, so the environment works after any refused call. ``gym.make(id)`` gives
``OrderEnforcing<PassiveEnvChecker<Env>>`` as for any id; ``env.unwrapped`` is the environment.

An entry point is ``iac_gym.envs.checker:<class name>`` for a class exported by ``iac_gym.envs``
(``iac_gym.envs.checker:TwoLinkISSEnv``): a function of the class's keyword arguments, with the
class's ``metadata`` (which ``gym.make`` reads for the render modes) and the class as ``env_class``.
"""

from __future__ import annotations

import functools
from typing import Callable

import gymnasium as gym


class PassiveEnvChecker(gym.wrappers.PassiveEnvChecker):
    """``gymnasium.wrappers.PassiveEnvChecker`` whose first ``reset``, ``step`` and ``render`` count
    as checked only once they return: one that raises (a refused option or action) leaves its check
    to the next call instead of leaving the checker without the data it compares. Its ``spec`` is
    the environment's (the checker is part of the entry point, not a wrapper to record)."""

    def _checked_once(self, flag: str, call: Callable):
        first = not getattr(self, flag)
        try:
            return call()
        except BaseException:
            if first:
                setattr(self, flag, False)
            raise

    def reset(self, *, seed=None, options=None):
        return self._checked_once("checked_reset", lambda: super(PassiveEnvChecker, self).reset(seed=seed,
                                                                                              options=options))

    def step(self, action):
        return self._checked_once("checked_step", lambda: super(PassiveEnvChecker, self).step(action))

    def render(self):
        return self._checked_once("checked_render", lambda: super(PassiveEnvChecker, self).render())

    @property
    def spec(self):
        return self.env.spec


@functools.cache
def checked(env_class: type) -> Callable[..., gym.Env]:
    """The entry point of ``env_class``: ``env_class(**kwargs)`` in ``PassiveEnvChecker``."""

    def make(**kwargs) -> gym.Env:
        return PassiveEnvChecker(env_class(**kwargs))

    make.__name__ = make.__qualname__ = env_class.__name__
    make.__doc__ = f"``{env_class.__name__}(**kwargs)`` in the passive checker (``iac_gym.envs.checker``)."
    make.metadata = env_class.metadata
    make.env_class = env_class
    return make


def __getattr__(name: str):
    """``checked`` of the class ``name`` of ``iac_gym.envs`` (what ``gym.make`` loads for an id)."""
    from .. import envs

    env_class = getattr(envs, name, None) if name in envs.__all__ else None
    if not (isinstance(env_class, type) and issubclass(env_class, gym.Env)):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r} (not an environment class of "
                             f"iac_gym.envs)")
    return checked(env_class)
