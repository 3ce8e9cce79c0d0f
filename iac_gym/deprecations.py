"""The package's old spellings, kept for one release: each warns and does what its new name does.

The package has one name per idea: the plant's truth ``true_theta`` (``true_E`` for its matrix E),
the estimate ``theta_hat`` (``E_hat``), the box ``low``/``high``, the largest error ``max_abs_z``
(and the final one ``final_z``). The names below were spelt otherwise before; each is still
accepted, with a ``DeprecationWarning`` that names the new one, and translated here, in this one
module: nothing else in the package reads an old spelling.

- environment arguments: ``true_delta`` (``true_theta``), ``tau_max`` (``input_limit``),
  ``q_final`` (``y_final``), ``Kp``/``Kd`` (``gains``), ``Q1``/``Q2`` (``cost_weight``), a system's
  constants as ``system_kwargs={...}`` (pass them as arguments of their own: ``m1=...``), the
  episodic env's ``truth_low``/``truth_high`` (``truth_draw=RandomDraw(low, high)``);
- reset options: ``true_delta`` (``true_theta``);
- step info keys: ``delta_hat`` (``theta_hat``);
- a system module's configuration keys: ``theta_low``, ``theta_high``, ``theta_true`` (``low``,
  ``high``, ``true_theta``);
- ``TrialResult`` fields: ``max_abs_error``, ``final_error`` (``max_abs_z``, ``final_z``);
- the environments' property ``true_parameters`` (``true_theta``);
- ``TrialSimulator``'s keyword ``E_true`` (``true_E``).
"""

from __future__ import annotations

import functools
import warnings

import numpy as np

from .validate import check_array, check_psd_matrix

ENV_ARGUMENTS = {"true_delta": "true_theta", "tau_max": "input_limit", "q_final": "y_final"}
"""Environment arguments renamed one to one: old -> new."""
GAINS = ("Kp", "Kd")
"""The two-link arm's per-joint gains, now the spec's ``gains`` (one ``(Kp_i, Kd_i)`` per output)."""
WEIGHTS = ("Q1", "Q2")
"""The two-link arm's angle and velocity weights, now the blocks of the spec's ``cost_weight``."""
RESET_OPTIONS = {"true_delta": "true_theta"}
INFO_KEYS = {"delta_hat": "theta_hat"}
CONFIG_KEYS = {"theta_low": "low", "theta_high": "high", "theta_true": "true_theta"}
RESULT_FIELDS = {"max_abs_error": "max_abs_z", "final_error": "final_z"}
SIMULATOR_ARGUMENTS = {"E_true": "true_E"}


def warn(old: str, new: str, where: str, stacklevel: int = 3) -> None:
    """The one warning of an old spelling: ``where`` (e.g. "TwoLinkISSEnv argument") ``old`` is
    deprecated, use ``new``."""
    warnings.warn(f"{where} {old!r} is deprecated and will be removed in the next release: use {new}",
                  DeprecationWarning, stacklevel=stacklevel + 1)


def renamed(values: dict, names: dict, where: str, stacklevel: int = 3) -> dict:
    """``values`` with each old key of ``names`` (old -> new) replaced by its new one, warning.

    Raises:
        ValueError: an old key and its new one are both given.
    """
    out = dict(values)
    for old, new in names.items():
        if old in out:
            if new in out:
                raise ValueError(f"{old} and {new} are the same {where.split()[-1]} ({old} is the old spelling of "
                                 f"{new}): pass only {new}")
            warn(old, new, where, stacklevel + 1)
            out[new] = out.pop(old)
    return out


def preset_arguments(arguments: dict, config: dict, where: str) -> dict:
    """A preset's keyword ``arguments`` with the old spellings translated (see the module docstring),
    given its system module's ``config`` (for the gains and weights an old spelling leaves out)."""
    out = renamed(arguments, ENV_ARGUMENTS, where, stacklevel=5)
    if "system_kwargs" in out:
        constants = out.pop("system_kwargs")
        warn("system_kwargs", "the constants as arguments of their own (e.g. m1=...)", where, stacklevel=5)
        if constants is not None and not isinstance(constants, dict):
            raise ValueError(f"system_kwargs must be a dict of physical constants, got {constants!r}")
        for name, value in (constants or {}).items():
            if name in out:
                raise ValueError(f"{name} is given twice (as an argument and in system_kwargs)")
            out[name] = value
    m = len(config["gains"])
    if any(name in out for name in GAINS):
        if "gains" in out:
            raise ValueError("Kp and Kd are the old spelling of gains: pass only gains")
        warn("Kp/Kd", "gains (one (Kp, Kd) pair per output)", where, stacklevel=5)
        default = np.array([tuple(k) for k in config["gains"]], dtype=np.float64)
        kp = check_array("Kp", out.pop("Kp"), (m,), " (one per joint)") if "Kp" in out else default[:, 0]
        kd = check_array("Kd", out.pop("Kd"), (m,), " (one per joint)") if "Kd" in out else default[:, 1]
        out["gains"] = [(float(p), float(d)) for p, d in zip(kp, kd)]
    if any(name in out for name in WEIGHTS):
        if "cost_weight" in out:
            raise ValueError("Q1 and Q2 are the old spelling of cost_weight: pass only cost_weight")
        warn("Q1/Q2", "cost_weight (the (n, n) weight of z = [e1, e1', e2, e2', ...])", where, stacklevel=5)
        W = np.array(config["cost_weight"], dtype=np.float64)
        for name, rows in (("Q1", slice(0, None, 2)), ("Q2", slice(1, None, 2))):
            if name in out:
                W[rows, rows] = check_psd_matrix(name, out.pop(name), (m, m))
        out["cost_weight"] = W
    return out


def truth_draw_arguments(arguments: dict, where: str, draw) -> dict:
    """The episodic env's ``truth_low``/``truth_high`` as ``truth_draw=draw(low, high)``, ``draw``
    the caller's ``iac_gym.envs.drift.RandomDraw``."""
    if "truth_low" not in arguments and "truth_high" not in arguments:
        return arguments
    out = dict(arguments)
    if "truth_draw" in out:
        raise ValueError("truth_low and truth_high are the old spelling of truth_draw: pass only truth_draw")
    warn("truth_low/truth_high", "truth_draw=RandomDraw(low, high)", f"{where} argument", stacklevel=4)
    out["truth_draw"] = draw(out.pop("truth_low", None), out.pop("truth_high", None))
    return out


def config_keys(config: dict) -> dict:
    """A system module's configuration with the old key spellings translated."""
    return renamed(config, CONFIG_KEYS, "configuration key", stacklevel=4)


class StepInfo(dict):
    """A step's info dict that still answers its old keys (``INFO_KEYS``), warning; they are not
    stored, so iterating, ``in`` and copies see the new keys only."""

    def __missing__(self, key):
        new = INFO_KEYS.get(key)
        if new is None or new not in self:
            raise KeyError(key)
        warn(key, new, "step info key", stacklevel=2)
        return self[new]

    def get(self, key, default=None):
        return self[key] if key in self or key in INFO_KEYS and INFO_KEYS[key] in self else default


def old_property(old: str, new: str) -> property:
    """The property ``old`` of a class, kept for one release: ``self.<new>``, with the warning."""

    def getter(self):
        warn(old, new, f"{type(self).__name__} attribute", stacklevel=2)
        return getattr(self, new)

    return property(getter, doc=f"Deprecated: the old spelling of ``{new}``.")


def old_keywords(names: dict):
    """Decorate a function whose keyword arguments ``names`` (old -> new) were renamed."""

    def decorate(func):
        @functools.wraps(func)
        def wrapper(*args, **kwargs):
            if any(old in kwargs for old in names):
                kwargs = renamed(kwargs, names, f"{func.__qualname__} argument", stacklevel=3)
            return func(*args, **kwargs)

        return wrapper

    return decorate
