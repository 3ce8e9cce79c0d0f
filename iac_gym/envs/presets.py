"""``ConfiguredISSEnv``: a registered id as data, a system module's configuration plus labels."""

from __future__ import annotations

import dataclasses
import inspect
import numbers
from typing import Callable

import numpy as np

from .. import deprecations
from .iss_bandit import ISSBanditEnv
from .spec import ISSBanditSpec, spec_fields, spec_from_config, system_arguments


class ConfiguredISSEnv(ISSBanditEnv):
    """An ``ISSBanditEnv`` whose spec comes from a system module's configuration (``spec_from_config``).

    A preset sets ``config`` (a function returning the configuration dict: system, gains, weights,
    reference, box, truth), ``labels`` (``parameter_names``, ``parameter_units``,
    ``output_names``, ``output_units``, ``system_name``: a dict, or a function returning one where
    the labels come from data read when the env is made, as the robots' joint names) and, for
    names of its own in the infos, ``info_views`` and ``trajectory_views``; ``spec_defaults``, the
    spec fields it sets unless the caller does (a smaller ``max_steps``); nothing else.

    Keyword arguments: ``render_mode``, ``record_trajectory``; any ``ISSBanditSpec`` field
    (``true_theta``, ``noise_std``, ``gains``, ``cost_weight``, ``t_final``, ``input_limit``, ...);
    the system's constants (e.g. ``m1=...`` for the arms); ``y_final``, the reference's final
    output values (the reference is the configuration's rest-to-rest quintic, which a
    ``t_final`` stretches; a ``reference=`` replaces it). An unknown name raises ``ValueError``
    naming the closest valid ones.
    """

    config: Callable[[], dict]
    labels: dict | Callable[[], dict] = {}
    spec_defaults: dict = {}

    def __init__(self, render_mode: str | None = None, record_trajectory: bool = False, **arguments):
        super().__init__(self.build_spec(**arguments), render_mode=render_mode, record_trajectory=record_trajectory)

    @classmethod
    def build_spec(cls, **arguments) -> ISSBanditSpec:
        """The spec of ``config()`` with ``arguments`` (see the class docstring)."""
        config = cls.config()
        arguments = deprecations.preset_arguments(arguments, config, f"{cls.__name__} argument")
        labels = cls.labels() if callable(cls.labels) else cls.labels
        return spec_from_config(config, **{**labels, **cls.spec_defaults, **arguments})


@dataclasses.dataclass(frozen=True)
class Argument:
    """One keyword argument of a preset: its name, its default (as text) and what it means (units)."""

    name: str
    default: str
    meaning: str


ENV_ARGUMENTS = {
    "render_mode": (None, 'None or "rgb_array": a plot of the last trial (every output, its reference and its rate)'),
    "record_trajectory": (False, 'put the trial\'s time series in info["trajectory"]'),
    "y_final": (None, "the reference's final output values (one per output, or one number for all), units of the "
                      "outputs: the reference is the rest-to-rest quintic from the configuration's start to y_final "
                      "in t_final"),
}
"""The arguments of every preset besides the spec's fields and the system's constants."""


def docstring_arguments(obj) -> dict[str, str]:
    """The entries of the Google-style ``Args:`` section of ``obj``'s docstring: name -> text (an
    entry ``"a, b: text"`` gives both names the text; continuation lines are joined)."""
    lines = inspect.cleandoc(obj.__doc__ or "").splitlines()
    out: dict[str, str] = {}
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "Args:")
    except StopIteration:
        return out
    names: list[str] = []
    for line in lines[start + 1:]:
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip())
        if indent == 0:
            break  # the next section
        head, sep, text = line.strip().partition(": ")
        if indent == 4 and sep and all(n.strip().isidentifier() for n in head.split(",")):
            names = [n.strip() for n in head.split(",")]
            for name in names:
                out[name] = text.strip()
        else:
            for name in names:
                out[name] += " " + line.strip()
    return out


def _short(value) -> str:
    """A default as short text: numbers with %g, a multiple of the identity as ``c I``, arrays as lists."""
    if value is None or isinstance(value, (bool, str)):
        return repr(value)
    if isinstance(value, numbers.Real):
        return f"{value:g}"
    if isinstance(value, (tuple, list)) and value and all(isinstance(v, str) for v in value):
        return ", ".join(map(repr, value))
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 2 and arr.shape[0] == arr.shape[1] and np.array_equal(arr, arr[0, 0] * np.eye(len(arr))):
        return f"{arr[0, 0]:g} I ({len(arr)}x{len(arr)})"
    if arr.ndim == 2 and arr.shape[0] == arr.shape[1] and np.count_nonzero(arr - np.diag(np.diag(arr))) == 0:
        return "diag(" + ", ".join(f"{v:g}" for v in np.diag(arr)) + ")"
    if arr.ndim == 1 and arr.size and np.all(arr == arr[0]):
        return f"{arr[0]:g} (each of {arr.size})"
    if arr.ndim >= 3:
        return f"an array of shape {arr.shape}"
    text = np.array2string(arr, separator=", ", threshold=12, formatter={"float_kind": lambda v: f"{v:g}"})
    return " ".join(text.split())


def preset_arguments(preset: type[ConfiguredISSEnv]) -> list[Argument]:
    """Every keyword argument of ``preset`` (a ``ConfiguredISSEnv`` subclass), in the order of the
    spec's fields, then the system's constants, then ``ENV_ARGUMENTS``: the table of the
    environments guide is made from this (the meanings are the docstrings of ``ISSBanditSpec``
    and of the system class)."""
    config = preset.config()
    spec = preset.build_spec()
    spec_docs = docstring_arguments(ISSBanditSpec)
    rows = []
    for name in spec_fields():
        if name == "system":
            continue
        if name == "reference":
            default = "the rest-to-rest quintic to y_final in t_final"
        else:
            default = _short(getattr(spec, name))
        rows.append(Argument(name, default, spec_docs[name]))
    system = config["system"]
    system_docs = docstring_arguments(system)
    parameters = inspect.signature(system).parameters
    for name in system_arguments(system):
        value = config.get("system_kwargs", {}).get(name, parameters[name].default)
        rows.append(Argument(name, _short(value), f"{system.__name__}: {system_docs.get(name, '')}".strip()))
    for name, (default, meaning) in ENV_ARGUMENTS.items():
        rows.append(Argument(name, _short(config["y_final"] if name == "y_final" else default), meaning))
    return rows
