"""Safe learning's building blocks: a limit on a per-trial safety signal, and the GP model of it.

A *safety signal* is one number per trial that must stay within a limit, e.g. the environments'
``info["max_abs_e"]``, the trial's largest absolute tracking error in rad (reduced to its largest
entry over the outputs), or ``"J"``, the trial's cost itself. ``SafetyLimit`` states the limit;
``SafeSet`` models the signal as a function of the action with a Gaussian process and says
which points are safe: those where the signal's upper confidence bound is within the limit,
plus the known-safe seed ``x0`` (SafeOpt's S0), which is safe before any data.

Both are shared by the safe learners (``agents.safeopt.SafeOpt``, and ``GPUCB`` and ``QuadGP``
with their ``safety=`` option, through ``SafetyOption``); a learner with a limit names
``limit.key`` in its ``info_keys`` and never sees the true parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import check_point, check_real, real_array
from .surrogate import GaussianProcess, Matern52, UnitBox

CLIP = 4.0
"""Signals are modelled clipped to ``limit +- CLIP * signal_std`` (see ``SafeSet``)."""
JITTER = 1e-10
"""Added to the GP's covariance diagonal, relative to its prior variance (repeated points)."""
FIT_MIN = 5
"""With ``fit_hyperparameters``, the marginal likelihood is maximised from max(FIT_MIN, 2 d + 1)
observations on; before that the initial values are used."""
LENGTH_SCALE_BOUNDS = (0.02, 1.0)
"""Bounds of a fitted length scale, in normalised coordinates ([-1, 1] per parameter), widened
to include the initial value."""
AMPLITUDE_BOUNDS = (1e-2, 1e2)
"""Bounds of a fitted prior variance, relative to the initial one (``signal_std ** 2``)."""


@dataclass(frozen=True)
class SafetyLimit:
    """A limit on a per-trial safety signal: a trial is safe if ``signal <= limit``.

    Args:
        limit: the largest acceptable value of the signal, in the signal's units (rad for
            ``max_abs_e``; units of the cost for ``"J"``). Any finite number: signals are not
            assumed to be non-negative.
        key: the environment's info entry holding the signal (default ``"max_abs_e"``, one
            value per output: the trial's signal is the largest of them), any other numeric
            info key, or ``"J"``: the cost ``-reward`` itself, which needs no info entry.
        probability: with which probability, under the model, a point asked must keep the
            signal within the limit; in (0.5, 1). It sets the confidence bounds' width
            ``beta = Phi^-1(probability)`` (the standard normal quantile: 1.645 for 0.95). Below
            one half the "upper bound" would lie below the posterior mean and the prior alone
            would call every unvisited point safe.

    Invalid values raise ``ValueError`` naming the argument, on construction (``check()``
    validates again and returns the limit).
    """

    limit: float
    key: str = "max_abs_e"
    probability: float = 0.95

    def __post_init__(self):
        self.check()
        object.__setattr__(self, "limit", float(self.limit))
        object.__setattr__(self, "probability", float(self.probability))

    def check(self) -> "SafetyLimit":
        """Validate the fields (``ValueError`` naming the one that is wrong); returns ``self``."""
        check_real("limit", self.limit)
        if not isinstance(self.key, str) or not self.key.strip():
            raise ValueError(f"key must be a non-empty string naming an info entry (or 'J'), got {self.key!r:.100}")
        check_real("probability", self.probability, 0.5, 1.0, low_open=True, high_open=True)
        return self

    @property
    def beta(self) -> float:
        """``Phi^-1(probability)``: the confidence bounds are ``mean +- beta * std``."""
        from scipy.stats import norm

        return float(norm.ppf(self.probability))

    def signal(self, value) -> float:
        """The trial's signal from its info entry: the largest entry of ``value`` (a number or
        an array, booleans counting 0/1); NaN counts as +inf (unknown: unsafe). ``ValueError``
        for anything that is not real numbers, or empty."""
        try:
            arr = np.asarray(value)
        except Exception:  # ragged nesting and the like: real_array names it
            arr = None
        if arr is not None and arr.dtype.kind == "b":
            arr = arr.astype(np.float64)
        else:
            arr = real_array(f"info[{self.key!r}]", value)
        if arr.size == 0:
            raise ValueError(f"info[{self.key!r}] is empty: a safety signal needs a number")
        top = np.max(arr)
        return float(np.inf if np.isnan(top) else top)


def as_limit(safety, name: str = "safety") -> SafetyLimit:
    """A ``SafetyLimit`` as is, or a number as the limit on ``max_abs_e`` (rad)."""
    if isinstance(safety, SafetyLimit):
        return safety.check()
    try:
        return SafetyLimit(check_real(name, safety))
    except ValueError:
        raise ValueError(f"{name} must be a SafetyLimit or a finite number (the limit on max_abs_e, rad), "
                         f"got {safety!r:.100}") from None


LENGTH_SCALE_RANGE = (1e-3, 1e3)
"""Accepted length scales, in normalised coordinates (the box is 2 wide in each)."""
STD_MAX = 1e100
"""The largest ``signal_std`` and ``noise_std`` accepted (their bounds stay finite beyond any limit)."""
BETA_MAX = 100.0
"""The widest confidence bounds accepted, in standard deviations."""


def check_length_scale(value, d: int) -> np.ndarray:
    """A length scale in ``LENGTH_SCALE_RANGE``, or one per parameter (d,): (d,) float64."""
    lo, hi = LENGTH_SCALE_RANGE
    if np.ndim(value) == 0:
        return np.full(d, check_real("length_scale", value, lo, hi))
    arr = real_array("length_scale", value)
    if arr.shape != (d,) or not np.all(np.isfinite(arr)) or np.any(arr < lo) or np.any(arr > hi):
        raise ValueError(f"length_scale must be a number in [{lo:g}, {hi:g}] or {d} of them, got {value!r:.100}")
    return arr


class GPModel:
    """A zero-mean GP on targets already scaled to unit prior variance, on the unit cube.

    The kernel is ``C * Matern(nu=2.5, length_scale)`` plus white noise ``noise_var``
    (``agents.surrogate``: ``Matern52`` on a ``GaussianProcess``), C = 1 and the length scales
    (one per input, given in normalised coordinates, the box mapped to [-1, 1]) and noise fixed,
    or all three fitted by maximising the marginal likelihood (L-BFGS-B, warm-started from the
    last fit, no restarts) within ``AMPLITUDE_BOUNDS``, ``LENGTH_SCALE_BOUNDS`` and [1e-10, 1]
    (each widened to hold the initial value), once ``fit_min`` observations are there. The
    posterior it gives is the latent function's: the white noise is not part of the predictive
    variance; ``JITTER`` is added to the kernel matrix's diagonal.
    """

    def __init__(self, length_scale: np.ndarray, noise_var: float, fit: bool, fit_min: int):
        self.fit_hyperparameters, self.fit_min = fit, fit_min
        lo, hi = LENGTH_SCALE_BOUNDS
        ls_bounds = (min(lo, float(np.min(length_scale))), max(hi, float(np.max(length_scale))))
        noise_bounds = (min(1e-10, noise_var), max(1.0, noise_var))
        kernel = Matern52(1.0, UnitBox.length(length_scale), AMPLITUDE_BOUNDS, tuple(UnitBox.length(ls_bounds)))
        self.initial = GaussianProcess(kernel, noise_var, noise_bounds=noise_bounds, jitter=JITTER)
        self.gp = self.initial
        self.fitted = GaussianProcess(kernel, noise_var, noise_bounds=noise_bounds, jitter=JITTER)
        self.n = 0

    @property
    def prior_var(self) -> float:
        """The latent function's prior variance C."""
        return float(self.gp.kernel.variance)

    @property
    def noise_var(self) -> float:
        return float(self.gp.noise_variance)

    def kernel(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """The prior covariance of the latent function between unit-cube points A and B."""
        return self.gp.kernel(A, B)

    def fit(self, U: np.ndarray, y: np.ndarray) -> None:
        """Condition on unit-cube inputs U (n, d) and finite targets y (n,)."""
        self.n = len(y)
        fit = self.fit_hyperparameters and self.n >= self.fit_min
        self.gp = self.fitted if fit else self.initial
        self.gp.fit(U, np.asarray(y, dtype=np.float64), optimise=fit)

    def posterior(self, U: np.ndarray, return_v: bool = False):
        """Latent mean and variance at U (N, d), and ``v = L^-1 k(X, U)`` (n, N) if asked."""
        return self.gp.latent(U, return_v)


class SafeSet:
    """The GP model of a safety signal, and the points it deems safe.

    The signal s(x) is modelled as ``limit + signal_std * f(z)`` with f a zero-mean, unit-variance
    GP over the action in the unit cube (``agents.surrogate.UnitBox``). So the prior puts every
    unvisited point exactly at the limit, with the prior's full uncertainty: no point is safe by
    the prior alone, only where data pull the upper bound below the limit (the papers' zero-mean
    GP on the constraint's margin).

    Kernel: Matern(nu = 2.5) times a constant, plus a WhiteKernel for the measurement noise.
    Signals such as the largest error of a trial are maxima over time and over outputs: continuous
    but with kinks where the maximiser switches, not the analytic functions a squared-exponential
    (RBF) prior assumes; an RBF prior extrapolates such a function with too much confidence, which
    a safety model must not. Matern 5/2 (twice-differentiable draws) is the usual choice in the
    SafeOpt papers' experiments.

    Hyperparameters: fixed by default (the papers assume them known): ``length_scale`` in
    normalised coordinates (in [1e-3, 1e3]), ``signal_std`` the prior std of the signal about the
    limit (signal units, at most 1e100; default ``|limit|``, or 1 if the limit is 0) and
    ``noise_std`` its measurement noise (default ``signal_std / 100``). With
    ``fit_hyperparameters=True`` all three are fitted by the marginal likelihood (``GPModel``),
    which with few observations tends to overconfident length scales: prefer fixed,
    prior-informed values when a violation is costly.

    Confidence bounds: ``mean -+ beta * std`` with ``beta = Phi^-1(probability)`` (the standard
    normal quantile; ``beta`` in (0, 100] overrides it), a bound that holds pointwise with that probability
    under the posterior, not the papers' ``beta_t`` of a union bound over all points and trials
    (which their own experiments replace by a constant, 2 or 3).

    Observed signals are clipped to ``limit +- CLIP * signal_std`` before they reach the GP: a
    point that far beyond the limit is unsafe whatever its value (NaN and infinity included), and
    an outlier of many prior standard deviations would make the posterior mean ring around it.

    Work: each ``fit`` refits the GP on every observation given (``n`` up to a few hundred: one
    Cholesky factorisation, O(n^3)); ``bounds`` costs O(N n^2) for N points.

    Args:
        safety: a ``SafetyLimit`` (or a number: the limit on ``max_abs_e``, rad).
        low, high: the action box (d,).
        x0: the known-safe seed (d,) inside the box, default the box centre.
        length_scale, signal_std, noise_std, fit_hyperparameters, beta: as above.

    Invalid arguments raise ``ValueError`` naming them.
    """

    def __init__(self, safety, low, high, x0=None, length_scale=0.2, signal_std=None, noise_std=None,
                 fit_hyperparameters: bool = False, beta=None):
        self.limit = as_limit(safety)
        self.low, self.high = real_array("low", low).reshape(-1), real_array("high", high).reshape(-1)
        if (self.low.shape != self.high.shape or not np.all(np.isfinite(self.low))
                or not np.all(np.isfinite(self.high)) or np.any(self.low > self.high)):
            raise ValueError("low and high must be finite bounds of one box, low <= high")
        d = self.low.size
        self.x0 = 0.5 * (self.low + self.high) if x0 is None else check_point("x0", x0, self.low, self.high)
        self.length_scale = check_length_scale(length_scale, d)
        default_std = min(abs(self.limit.limit), STD_MAX) if self.limit.limit != 0 else 1.0
        self.signal_std = default_std if signal_std is None else check_real("signal_std", signal_std, 0.0, STD_MAX,
                                                                            low_open=True)
        self.noise_std = self.signal_std / 100 if noise_std is None else check_real("noise_std", noise_std, 0.0,
                                                                                    STD_MAX, low_open=True)
        if not isinstance(fit_hyperparameters, (bool, np.bool_)):
            raise ValueError(f"fit_hyperparameters must be True or False, got {fit_hyperparameters!r:.100}")
        self.beta = self.limit.beta if beta is None else check_real("beta", beta, 0.0, BETA_MAX, low_open=True)
        with np.errstate(over="ignore", under="ignore"):  # a tiny or huge ratio: the jitter floor or 1e300
            noise_var = float(np.clip(np.square(np.float64(self.noise_std) / self.signal_std), 1e-12, 1e300))
        self.gp = GPModel(self.length_scale, noise_var, bool(fit_hyperparameters), max(FIT_MIN, 2 * d + 1))
        self.box = UnitBox(self.low, self.high)
        self.n_observations = 0

    # -- data -------------------------------------------------------------------------------------
    def targets(self, values) -> np.ndarray:
        """The GP's targets for observed signals: ``(clip(s) - limit) / signal_std``."""
        s = np.asarray(values, dtype=np.float64)
        s = np.where(np.isnan(s), np.inf, s)
        with np.errstate(over="ignore", invalid="ignore"):  # beyond float range: +-inf, then clipped
            return np.clip((s - self.limit.limit) / self.signal_std, -CLIP, CLIP)

    def fit(self, points, values) -> "SafeSet":
        """Condition on the observed signals ``values`` (n,) at ``points`` (n, d), replacing any
        earlier data; returns ``self``."""
        X = np.asarray(points, dtype=np.float64).reshape(-1, self.low.size)
        self.gp.fit(self.box.to_unit(X), self.targets(values).reshape(len(X)))
        self.n_observations = len(X)
        return self

    # -- the model --------------------------------------------------------------------------------
    def _latent(self, points, return_v: bool = False):
        return self.gp.posterior(self.box.to_unit(np.asarray(points, dtype=np.float64).reshape(-1, self.low.size)),
                                 return_v)

    def posterior(self, points) -> tuple[np.ndarray, np.ndarray]:
        """The signal's posterior mean and standard deviation at ``points`` (N, d), signal units."""
        mean, var = self._latent(points)
        return self.limit.limit + self.signal_std * mean, self.signal_std * np.sqrt(var)

    def relative_std(self, points) -> np.ndarray:
        """Posterior over prior standard deviation at ``points`` (in [0, 1])."""
        _, var = self._latent(points)
        return np.sqrt(var / self.gp.prior_var) if self.gp.n else np.ones(len(var))

    def bounds(self, points, return_relative_std: bool = False):
        """Lower and upper confidence bounds of the signal at ``points`` (N, d): mean -+ beta std;
        with ``return_relative_std`` also ``relative_std(points)`` (one posterior computation)."""
        mean, var = self._latent(points)
        mean, std = self.limit.limit + self.signal_std * mean, self.signal_std * np.sqrt(var)
        lower, upper = mean - self.beta * std, mean + self.beta * std
        if not return_relative_std:
            return lower, upper
        return lower, upper, (np.sqrt(var / self.gp.prior_var) if self.gp.n else np.ones(len(var)))

    def is_seed(self, points) -> np.ndarray:
        """Which of ``points`` (N, d) are the seed x0."""
        return np.all(np.asarray(points, dtype=np.float64).reshape(-1, self.low.size) == self.x0, axis=1)

    def safe_mask(self, points) -> np.ndarray:
        """Which of ``points`` (N, d) are safe: upper bound <= limit, or the seed x0 (before any
        data, x0 alone)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, self.low.size)
        seed = self.is_seed(points)
        if self.n_observations == 0:
            return seed
        return seed | (self.bounds(points)[1] <= self.limit.limit)

    def expanders(self, candidates, others, first_only: bool = False, chunk: int = 32) -> np.ndarray:
        """Which ``candidates`` (C, d) would make at least one of ``others`` (K, d) safe, were the
        signal observed there at its optimistic value (its lower confidence bound).

        The GP-based expander of SafeOpt without a Lipschitz constant: the hypothetical
        observation at c (value l(c), the model's noise) updates the posterior at the others by
        the rank-one formulas ``m'(z) = m(z) + k(z, c) (l(c) - m(c)) / (v(c) + noise)`` and ``v'(z)
        = v(z) - k(z, c)^2 / (v(c) + noise)`` with the posterior covariance k; z becomes safe if
        ``m'(z) + beta sqrt(v'(z)) <= limit``. Work: O((C + K) n^2 + C K n) for n observations.
        With ``first_only`` the candidates are checked in their order, ``chunk`` at a time, and
        the mask has at most the first expander set.
        """
        candidates = np.asarray(candidates, dtype=np.float64).reshape(-1, self.low.size)
        others = np.asarray(others, dtype=np.float64).reshape(-1, self.low.size)
        found = np.zeros(len(candidates), dtype=bool)
        if len(candidates) == 0 or len(others) == 0:
            return found
        beta, gp = self.beta, self.gp
        Zo = self.box.to_unit(others)
        m_o, v_o, V_o = gp.posterior(Zo, return_v=True)
        for start in range(0, len(candidates), chunk):
            Zc = self.box.to_unit(candidates[start:start + chunk])
            m_c, v_c, V_c = gp.posterior(Zc, return_v=True)
            prior_cross = gp.kernel(Zo, Zc)  # (K, c)
            cross = prior_cross - V_o.T @ V_c
            denom = v_c + gp.noise_var + JITTER
            shift = -beta * np.sqrt(v_c)  # l(c) - m(c), latent units
            m_new = m_o[:, None] + cross * (shift / denom)[None, :]
            v_new = np.maximum(v_o[:, None] - cross ** 2 / denom[None, :], 0.0)
            hits = np.any(m_new + beta * np.sqrt(v_new) <= 0.0, axis=0)  # latent margin: limit at 0
            found[start:start + len(hits)] = hits
            if first_only and hits.any():
                first = start + int(np.argmax(hits))
                found[:] = False
                found[first] = True
                return found
        return found



class SafetyOption:
    """The ``safety=`` option of a learner (``GPUCB``, ``QuadGP``): a mixin for ``agents.base.Agent``.

    The learner stores ``safety`` (None, a ``SafetyLimit`` or a number: the limit on
    ``max_abs_e``, rad), ``x0`` (the known-safe start) and ``safety_model`` (None or a dict of
    ``SafeSet`` keyword arguments: ``length_scale``, ``signal_std``, ``noise_std``,
    ``fit_hyperparameters``, ``beta``). With ``safety=None`` nothing here runs: ``info_keys`` is
    empty and ``observe``/``tell`` are the base class's. With a limit, ``observe`` stores the
    trial's signal, ``tell`` pairs it with the action (``_safety_record``), and ``_safe_mask``
    says which points the ``SafeSet`` fitted on all signals so far deems safe (x0 included).
    """

    safety = None
    safety_model = None

    @property
    def info_keys(self) -> tuple[str, ...]:
        """``(safety.key,)`` with a limit on an info entry; empty without ``safety`` or for key "J"."""
        if self.safety is None:
            return ()
        limit = as_limit(self.safety)
        return () if limit.key == "J" else (limit.key,)

    def _safety_setup(self, x0: np.ndarray) -> None:
        """Create ``safe_`` (the ``SafeSet``, None without ``safety``) seeded at x0 (box units)."""
        self.safe_ = None
        if self.safety is None:
            return
        options = {} if self.safety_model is None else self.safety_model
        if not isinstance(options, dict) or not set(options) <= {"length_scale", "signal_std", "noise_std",
                                                                 "fit_hyperparameters", "beta"}:
            raise ValueError("safety_model must be None or a dict with keys among length_scale, signal_std, "
                             f"noise_std, fit_hyperparameters, beta; got {options!r:.100}")
        self.safe_ = SafeSet(as_limit(self.safety), self._low, self._high, x0=x0, **options)
        self.safe_X_, self.signals_ = [], []
        self.violations_ = 0
        self.observed_ = None
        self.safe_fitted_ = 0

    def observe(self, info: dict) -> None:
        """Store the trial's safety signal ``info[safety.key]`` (the largest of its entries) for the
        ``tell`` that follows (only with ``safety`` on an info entry)."""
        self._ensure_setup()
        if self.safe_ is None or self.safe_.limit.key == "J":
            return super().observe(info)
        if not self.pending_:
            raise RuntimeError("observe() reports the trial of the last ask(): call ask() first")
        key = self.safe_.limit.key
        if not isinstance(info, dict) or key not in info:
            raise ValueError(f"observe() needs info[{key!r}], the safety signal; got {info!r:.200}")
        self.observed_ = self.safe_.limit.signal(info[key])

    def tell(self, action, reward) -> None:
        self._ensure_setup()
        if self.safe_ is not None and self.info_keys and self.observed_ is None and self.pending_:
            raise RuntimeError(f"{type(self).__name__} with safety needs observe({{{self.safe_.limit.key!r}: ...}}) "
                               f"before each tell() (agents.run does that)")
        super().tell(action, reward)

    def _safety_record(self, action: np.ndarray, cost: float) -> None:
        """Pair the observed signal (or the cost, for key "J") with the action told."""
        limit = self.safe_.limit
        signal = cost if limit.key == "J" else self.observed_
        self.safe_X_.append(np.asarray(action, dtype=np.float64))
        self.signals_.append(float(signal))
        self.observed_ = None
        if not signal <= limit.limit:
            self.violations_ += 1

    def _safe_mask(self, points) -> np.ndarray:
        """Which of ``points`` (N, d, box units) are safe under the signals told so far."""
        if self.safe_fitted_ != len(self.signals_):
            self.safe_.fit(np.asarray(self.safe_X_), np.asarray(self.signals_))
            self.safe_fitted_ = len(self.signals_)
        return self.safe_.safe_mask(points)
