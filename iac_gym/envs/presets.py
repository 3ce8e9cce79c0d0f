"""``ConfiguredISSEnv``: the base of the presets built from a system module's recommended configuration."""

from __future__ import annotations

import dataclasses
from typing import Callable

from .iss_bandit import ISSBanditEnv
from .spec import ISSBanditSpec, spec_from_config


class ConfiguredISSEnv(ISSBanditEnv):
    """An ``ISSBanditEnv`` whose spec comes from ``config()`` (see ``spec_from_config``).

    Subclasses set ``config`` (a function returning the configuration dict) and ``labels``
    (``parameter_names``, ``parameter_units``, ``output_names``, ``output_units``,
    ``system_name``), or, for arguments of their own, override ``build_spec``; ``info_views``
    and ``trajectory_views`` add their own names to the infos. Keyword arguments: ``render_mode``,
    ``record_trajectory``, ``system_kwargs`` (the system's physical constants) and any ``ISSBanditSpec`` field
    (``true_theta``, ``noise_std``, ``rtol``, ``cost_weight``, ...); any other name is refused with
    an ``iac_gym.validate.UnknownArgumentError`` naming the closest ones (``spec_of``). The reference is the
    configuration's: a different ``t_final`` shortens or extends the trial, it does not
    rescale the reference (pass ``reference=`` too). ``true_delta``, the two-link arm's alias
    of ``true_theta``, is refused here with a ``ValueError`` that says to use ``true_theta``.
    """

    config: Callable[[], dict]
    labels: dict = {}

    def __init__(self, render_mode: str | None = None, record_trajectory: bool = False, **arguments):
        super().__init__(self.spec_of(arguments, ("render_mode", "record_trajectory")), render_mode=render_mode,
                         record_trajectory=record_trajectory)

    @classmethod
    def argument_names(cls) -> tuple[str, ...]:
        """The keyword arguments ``build_spec`` takes: its own, or for this class's ``build_spec``
        ``system_kwargs`` and every field of ``ISSBanditSpec``."""
        names = super().argument_names()
        if names is None:
            names = ("system_kwargs", *(f.name for f in dataclasses.fields(ISSBanditSpec)))
        return names

    @classmethod
    def build_spec(cls, system_kwargs: dict | None = None, **spec_fields) -> ISSBanditSpec:
        """The spec of ``config()`` with the system's constants ``system_kwargs`` and the spec
        fields ``spec_fields`` changed (see the class docstring)."""
        if system_kwargs is not None and not isinstance(system_kwargs, dict):
            raise ValueError(f"system_kwargs must be a dict of physical constants, got {system_kwargs!r}")
        if "true_delta" in spec_fields:
            raise ValueError(f"true_delta is not an argument of {cls.__name__}: use true_theta for the "
                             f"plant's true parameters")
        return spec_from_config(cls.config(), system_kwargs, **{**cls.labels, **spec_fields})
