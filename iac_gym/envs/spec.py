"""``ISSBanditSpec``: everything that defines an ISS bandit environment, validated in one place.

A spec is plain data: the system (a ``ControlAffineSystem``), how the unknown parameters theta
(the action) enter its ``E`` (a linear map ``E(theta) = sum_k theta_k B_k`` with fixed basis
matrices ``B_k``, m x p), the box of theta, the plant's true theta, the reference, the ISS gains,
the cost weight, the trial length, the integrator and measurement options and the divergence
rule, plus labels and units for the info dict and the pictures. ``ISSBanditEnv(spec)`` turns it
into a Gymnasium environment; every registered id is a short function that builds one.

The same map gives the controller's estimate ``E_hat = E(theta_hat)`` and the plant's
``true_E = E(true_theta)``: the controller only ever receives ``E_hat``.
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import numbers
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import deprecations
from ..adaptation import ModelError, XSwapping
from ..control import ISSDesign
from ..engine.trials import Trials
from ..reference import PolynomialReference, preset_reference
from ..simulate import TrialSimulator, checked_terms
from ..systems.base import ControlAffineSystem
from ..validate import (
    MAX_SAMPLES,
    check_array,
    check_box,
    check_measurement,
    check_names,
    check_positive_finite,
    check_psd_matrix,
    check_trial_settings,
    real_array,
)
from .drift import TruthSchedule


@dataclass(frozen=True, eq=False)
class ISSBanditSpec:
    """The configuration of one ISS bandit environment (validated and normalised on creation).

    Args:
        system: the plant and the controller's model, a ``ControlAffineSystem`` with m outputs,
            relative degrees (r_1, ..., r_m), n = sum r_i states and a regressor Q of length p.
        basis: (d, m, p) matrices ``B_k``: ``E(theta) = sum_k theta_k B_k`` (linearly
            independent, so that every theta is a different E). Scale them so that the box is
            ``[-1, 1]^d``: Stable-Baselines3 recommends (and its checker warns otherwise) a
            normalised box, and all registered ids use one.
        low, high: (d,) bounds of theta (the action box), ``low < high``, within float32's range
            (the action space is float32) and with a finite width ``high - low``.
        true_theta: (d,) the plant's parameters. It may lie outside the box (a ``UserWarning``
            says so when the spec is made: no action reaches it). Plant and reporting side only:
            the controller and the learners never receive it.
        reference: ``PolynomialReference`` with one polynomial per output (units of y_i).
        gains: one sequence of r_i gains per output, ``K^i_1`` (on the error) first; they must make
            the companion matrix At Hurwitz (for r_i = 2: ``(Kp, Kd)`` in 1/s^2, 1/s).
        cost_weight: (n, n) symmetric PSD W of ``J = int_0^tf z^T W z dt``, z the errors in the
            state order ``[y_1 - y_1d, ..., y_1^(r_1-1) - ..., y_2 - y_2d, ...]``.
        t_final: trial length, s (> 0).
        rtol, atol, max_steps: the integrator's tolerances and step budget (``TrialSimulator``;
            None, the default: 100 000 steps plus one per hold interval of ``control_rate``).
        time_limit: the wall-clock budget of a trial, s (None: 60 s; inf: none); a trial
            running longer stops with status "time_limit" and is reported as diverged.
        divergence_threshold: a trial with any |z_j| above it stops as diverged (units of z).
        divergence_penalty: the cost J reported for a diverged trial (> 0).
        noise_std, measurement_rate: Gaussian noise (units of z) on the errors sampled at that
            rate (Hz) for the cost; ``t_final * measurement_rate`` must be in [1, 1e7] samples.
        parameter_names, parameter_units: d labels and units of theta (default ``theta_k``, "").
        output_names, output_units: m labels and units of the outputs (default ``y_i``, "").
        system_name: a short description for tables and pictures.
        control_rate, noise_in_loop, input_limit: sampled-data control at that rate (Hz; None:
            continuous), the measurement noise in the controller's samples too, and the
            plant's limits on |u_i| (None: none); see ``TrialSimulator``. All off by default.
        truth_schedule: None (the truth is ``true_theta`` forever) or a ``TruthSchedule``
            (``StepChange``, ``RandomWalk``, ``RandomDraw``): the truth of each trial.
        adaptation: None (the paper's bandit: E_hat fixed during a trial) or an
            ``iac_gym.adaptation.XSwapping``: the classical identifier adapts E_hat during each
            trial, starting from the action, and its least-squares gain carries to the next step.
        model_error: None or an ``iac_gym.adaptation.ModelError``: friction and payload the plant
            has and the controller's model has not.

    Raises:
        ValueError: any field of the wrong type, shape or range, naming it.
    """

    system: ControlAffineSystem
    basis: Any
    low: Any
    high: Any
    true_theta: Any
    reference: PolynomialReference
    gains: Any
    cost_weight: Any
    t_final: float
    rtol: float = 1e-6
    atol: float = 1e-8
    max_steps: Any = None
    divergence_threshold: float = 1e3
    divergence_penalty: float = 1e6
    noise_std: float = 0.0
    measurement_rate: float = 1000.0
    parameter_names: Any = None
    parameter_units: Any = None
    output_names: Any = None
    output_units: Any = None
    system_name: str = ""
    control_rate: Any = None
    noise_in_loop: bool = False
    input_limit: Any = None
    truth_schedule: Any = None
    adaptation: Any = None
    model_error: Any = None
    time_limit: Any = None

    def __post_init__(self):
        if not isinstance(self.system, ControlAffineSystem):
            raise ValueError(f"system must be a ControlAffineSystem, got {type(self.system).__name__}")
        if not isinstance(self.reference, PolynomialReference):
            raise ValueError(f"reference must be a PolynomialReference, got {type(self.reference).__name__}")
        m, n, p = self.system.n_outputs, self.system.n_states, self.system.n_regressors
        basis = real_array("basis", self.basis)
        if basis.ndim != 3 or basis.shape[0] < 1 or basis.shape[1:] != (m, p):
            hint = ""
            if basis.ndim == 3 and basis.shape[1] == m and basis.shape[2] != p:
                hint = (f": the system's regressor Q has p = {p} entries (its regressor_dim"
                        f"{', None: p = m' if self.system.regressor_dim is None else ''}); a basis for Q of "
                        f"{basis.shape[2]} entries needs regressor_dim = {basis.shape[2]} in the system's class")
            raise ValueError(f"basis must have shape (d, {m}, {p}) with d >= 1, got {basis.shape}{hint}")
        if not np.all(np.isfinite(basis)):
            raise ValueError("basis must be finite")
        d = basis.shape[0]
        if np.linalg.matrix_rank(basis.reshape(d, -1)) < d:
            raise ValueError("basis matrices must be linearly independent (else two actions give the same E)")
        low, high = check_box("low", self.low, "high", self.high, d, float32=True)
        if self.reference.coeffs.shape[0] != m:
            raise ValueError(f"reference must have {m} polynomials, got {self.reference.coeffs.shape[0]}")
        self.reference.derivative_table(max(self.system.relative_degrees))  # finite derivatives, or ValueError
        design = ISSDesign(self.system.relative_degrees, self.gains)  # the gains, and At Hurwitz
        settings = check_trial_settings(m, self.t_final, self.rtol, self.atol, max_steps=self.max_steps,
                                        divergence_threshold=self.divergence_threshold,
                                        control_rate=self.control_rate, noise_in_loop=self.noise_in_loop,
                                        input_limit=self.input_limit, time_limit=self.time_limit)
        noise_std, rate = check_measurement(self.noise_std, self.measurement_rate)
        samples = settings.t_final * rate
        if not 1.0 <= samples <= MAX_SAMPLES:  # the simulator's bound, and at least one sampling interval
            raise ValueError(f"t_final * measurement_rate must be between 1 and {MAX_SAMPLES:g} cost samples, "
                             f"got {samples:g}")
        gains = tuple(tuple(design.gains_flat[off:off + r].tolist())
                      for off, r in zip(design.offsets, self.system.relative_degrees))
        values = dict(
            basis=basis, low=low, high=high, gains=gains,
            true_theta=check_array("true_theta", self.true_theta, (d,), " (one per parameter)"),
            cost_weight=check_psd_matrix("cost_weight", self.cost_weight, (n, n)),
            t_final=settings.t_final, rtol=settings.rtol, atol=settings.atol,
            max_steps=None if self.max_steps is None else settings.max_steps,
            time_limit=settings.time_limit, divergence_threshold=settings.divergence_threshold,
            divergence_penalty=check_positive_finite("divergence_penalty", self.divergence_penalty),
            noise_std=noise_std, measurement_rate=rate, input_limit=settings.input_limit,
            parameter_names=check_names("parameter_names", self.parameter_names, d, "theta_{}"),
            parameter_units=check_names("parameter_units", self.parameter_units, d, ""),
            output_names=check_names("output_names", self.output_names, m, "y_{}"),
            output_units=check_names("output_units", self.output_units, m, ""),
        )
        if self.truth_schedule is not None:
            if not isinstance(self.truth_schedule, TruthSchedule):
                raise ValueError(f"truth_schedule must be None or a TruthSchedule (StepChange, RandomWalk, "
                                 f"RandomDraw), got {self.truth_schedule!r}")
            self.truth_schedule.check(d, low, high)
        if not isinstance(self.system_name, str):
            raise ValueError(f"system_name must be a string, got {self.system_name!r}")
        for name, value in values.items():
            object.__setattr__(self, name, value)
        for name in ("basis", "low", "high", "true_theta", "cost_weight"):
            getattr(self, name).setflags(write=False)
        object.__setattr__(self, "_design", design)  # derived once; not fields
        object.__setattr__(self, "_settings", settings)
        checked_terms(self.system, self.reference, self.t_final)  # a system of the user's own: a dry run
        self._check_adaptation()
        if not np.all((self.low <= self.true_theta) & (self.true_theta <= self.high)):
            warnings.warn(f"true_theta {self.true_theta.tolist()} lies outside the box [low, high] = "
                          f"[{self.low.tolist()}, {self.high.tolist()}]: no action reaches it (allowed; the best "
                          f"estimate is then on the box's boundary)", UserWarning, stacklevel=3)

    def _check_adaptation(self) -> None:
        """adaptation and model_error: None or the classes of ``iac_gym.adaptation``."""
        if self.adaptation is not None and not isinstance(self.adaptation, XSwapping):
            raise ValueError(f"adaptation must be None or an XSwapping, got {self.adaptation!r}")
        if self.model_error is not None:
            if not isinstance(self.model_error, ModelError):
                raise ValueError(f"model_error must be None or a ModelError, got {self.model_error!r}")
            self.model_error.friction(self.system.n_outputs)
            self.model_error.plant_params(self.system)
        if (self.adaptation is not None or self.model_error is not None) and (
                self.control_rate is not None or self.input_limit is not None):
            raise ValueError("adaptation and model_error run the continuous, unlimited trial: they cannot be "
                             "combined with control_rate or input_limit")

    @property
    def n_parameters(self) -> int:
        """d, the number of unknown parameters (the action's length)."""
        return int(self.basis.shape[0])

    def E(self, theta: np.ndarray) -> np.ndarray:
        """``sum_k theta_k B_k`` for theta (d,) -> (m, p), or a batch (B, d) -> (B, m, p)."""
        theta = np.asarray(theta, dtype=np.float64)  # tensordot's own reshape-and-dot, without its overhead
        d, shape = self.basis.shape[0], self.basis.shape[1:]
        if theta.shape[-1:] != (d,):
            raise ValueError(f"theta must have shape ({d},) or (B, {d}), got {theta.shape}")
        return np.dot(theta.reshape(-1, d), self.basis.reshape(d, -1)).reshape(theta.shape[:-1] + shape)

    def design(self) -> ISSDesign:
        """The ISS controller's fixed matrices for these gains (made once, with the spec)."""
        return self._design

    def simulator(self, design: ISSDesign | None = None) -> TrialSimulator:
        """A ``TrialSimulator`` of this spec's trial (for direct use: it checks its arguments again)."""
        return TrialSimulator(self.system, self.design() if design is None else design, self.reference,
                              self.cost_weight, self.t_final, rtol=self.rtol, atol=self.atol,
                              max_steps=self.max_steps, divergence_threshold=self.divergence_threshold,
                              control_rate=self.control_rate, noise_in_loop=self.noise_in_loop,
                              input_limit=self.input_limit, time_limit=self.time_limit)

    def trials(self) -> Trials:
        """The ``Trials`` of this spec's trial, made from its validated values (nothing is checked again)."""
        return Trials(self.system, self._design, self.reference, self.cost_weight, self._settings,
                      np.zeros(self.system.n_states))

    def replace(self, **changes) -> "ISSBanditSpec":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


PRESET_ARGUMENTS = ("y_final",)
"""A preset's arguments besides the spec's fields and its system's constants: ``y_final``, the
reference's final output values (one per output, or one number for all)."""


def spec_fields() -> tuple[str, ...]:
    """The names of ``ISSBanditSpec``'s fields, in their order."""
    return tuple(f.name for f in dataclasses.fields(ISSBanditSpec))


def system_arguments(factory) -> tuple[str, ...]:
    """The keyword arguments a system class (or factory) takes: its physical constants."""
    return tuple(name for name, p in inspect.signature(factory).parameters.items()
                 if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))


def check_arguments(given, allowed, where: str) -> None:
    """Raise ``ValueError`` naming each of ``given`` not in ``allowed``, with the closest valid names."""
    unknown = [name for name in given if name not in allowed]
    if unknown:
        hints = []
        for name in unknown:
            close = difflib.get_close_matches(str(name), list(allowed), n=3, cutoff=0.6)
            hints.append(f"{name!r}" + (f" (did you mean {' or '.join(map(repr, close))}?)" if close else ""))
        raise ValueError(f"unknown argument{'s' if len(unknown) > 1 else ''} of {where}: {', '.join(hints)}; "
                         f"the arguments are {', '.join(sorted(allowed))}")


def spec_from_config(config: dict, **arguments) -> ISSBanditSpec:
    """An ``ISSBanditSpec`` from a system module's recommended configuration and a preset's arguments.

    ``config`` (as ``two_link_defaults``, ``three_link_defaults`` and ``actuator_defaults`` return)
    has the keys ``system`` (a ``ControlAffineSystem`` class or factory), ``system_kwargs`` (its
    constants, usually empty: its defaults), ``gains``, ``cost_weight``, ``t_final``, ``basis``
    (d, m, p), ``low``, ``high``, ``true_theta`` (spec fields) and ``y_start``, ``y_final`` (m,):
    the reference is the rest-to-rest quintic from ``y_start`` to ``y_final`` in ``t_final``
    (``iac_gym.reference.rest_to_rest``), so a ``t_final`` argument stretches it.

    ``arguments`` are any spec field (``true_theta``, ``noise_std``, ``gains``, ``reference``, ...;
    a ``reference`` replaces the quintic), any of the system's constants (``m1=...``), and
    ``y_final`` (one number per output, or one for all). A box symmetric about 0 but not
    ``[-1, 1]`` is normalised to ``[-1, 1]`` by scaling the basis (``B_k -> h_k B_k``,
    ``theta_k -> theta_k / h_k``): the same E for every estimate, and the box Stable-Baselines3
    expects; ``true_theta`` (given or the configuration's) is in the normalised parameters then.

    Raises:
        ValueError: an unknown argument (naming the closest valid ones), or any invalid value,
            naming it.
    """
    config = deprecations.config_keys(config)
    factory = config["system"]
    constants = system_arguments(factory)
    check_arguments(arguments, (*spec_fields(), *constants, *PRESET_ARGUMENTS), "this environment")
    system = factory(**{**config.get("system_kwargs", {}),
                        **{name: value for name, value in arguments.items() if name in constants}})
    fields = {name: value for name, value in arguments.items() if name not in constants and name != "y_final"}
    basis = np.asarray(config["basis"], dtype=np.float64)
    low, high = np.asarray(config["low"], dtype=np.float64), np.asarray(config["high"], dtype=np.float64)
    truth = np.asarray(config["true_theta"], dtype=np.float64)
    half = (high - low) / 2
    if np.all(low == -high) and np.any(half != 1.0):
        basis, low, high, truth = basis * half[:, None, None], -np.ones_like(low), np.ones_like(high), truth / half
    if "reference" not in fields:
        y_final = arguments.get("y_final", config["y_final"])
        if np.ndim(y_final) == 0 and isinstance(y_final, numbers.Real):
            y_final = [y_final] * len(config["y_final"])
        fields["reference"] = preset_reference({**config, "y_final": y_final}, fields.get("t_final"))
    elif "y_final" in arguments:
        raise ValueError("y_final sets the preset's reference; a reference argument replaces it: pass one of them")
    return ISSBanditSpec(**{**dict(system=system, basis=basis, low=low, high=high, true_theta=truth,
                                   gains=list(config["gains"]), cost_weight=config["cost_weight"],
                                   t_final=config["t_final"]), **fields})
