"""SafeOpt: Bayesian optimisation that only asks points its model deems safe.

A re-implementation of SafeOpt (Sui, Gotovos, Burdick and Krause, "Safe exploration for
optimization with Gaussian processes", ICML 2015) in the form without a Lipschitz constant and
with a separate safety constraint (Berkenkamp, Schoellig and Krause, "Safe controller
optimization for quadrotors with Gaussian processes", ICRA 2016; Berkenkamp, Krause and
Schoellig, "Bayesian optimization with safety constraints", 2016/2021, SafeOpt-MC). The
``safeopt`` package of those authors (0.16) does not install on the current numpy/scipy stack,
so this one is written on the learners' Gaussian processes (``agents.surrogate``), with the
safety model of ``agents.safety``.

On a finite candidate set D (a uniform grid over the box when small, else random points drawn
once from the seed, as GP-UCB's; the seed x0 is added to it), with a GP of the cost J and a
``SafeSet`` of the safety signal s, each trial t:

- the safe set S_t: the points whose upper bound of s is within the limit, and x0 (S_0 = {x0});
- the maximisers M_t (for minimisation): the points of S_t whose lower bound of J is at most the
  smallest upper bound of J over S_t;
- the expanders G_t: the points x of S_t such that observing s at x at its optimistic value (its
  lower bound) would make at least one point outside S_t safe (``SafeSet.expanders``);
- the query: the point of G_t and M_t with the widest confidence interval, the larger of the two
  GPs' widths, each divided by its GP's prior standard deviation (as the authors' package scales
  them by default), i.e. argmax max(sigma_J / sigma_J,prior, sigma_s / sigma_s,prior);
- the estimate: the point of S_t with the smallest upper bound of J (the papers' recommendation
  after the last trial, here after every trial).
"""

from __future__ import annotations

import warnings

import numpy as np

from .base import Agent, check_int, check_point, check_real
from .gpucb import DEFAULT_RANDOM_CANDIDATES, MAX_CANDIDATES, box_grid, grid_size
from .rewards import compress
from .safety import FIT_MIN, GPModel, SafeSet, SafetyLimit, as_limit, check_length_scale

DEFAULT_SAFETY = SafetyLimit(0.1, key="max_abs_e", probability=0.95)
"""The default limit: the trial's largest tracking error at most 0.1 rad with probability 0.95."""


class SafeOpt(Agent):
    """SafeOpt (GP-based expanders, a separate safety constraint) on a finite candidate set.

    See the module's description for the algorithm. Confidence bounds of both GPs are ``mean -+
    beta std`` with ``beta = Phi^-1(safety.probability)`` (1.645 for 0.95) unless ``beta`` is
    given. The cost J (``-reward``, through ``agents.rewards.compress``) is modelled standardised
    (mean and standard deviation of the costs told) with a zero-mean GP of the same kernel as the
    safety model (Matern 5/2, see ``agents.safety.SafeSet``).

    What it sees: the rewards and, unless ``safety.key`` is ``"J"``, the info entry
    ``safety.key`` of each trial (``info_keys``), which ``agents.run`` hands to ``observe``
    before ``tell``; without that ``observe`` ``tell`` raises ``RuntimeError``. With key ``"J"``
    the constraint is on the cost itself and ``info_keys`` is empty.

    Args:
        action_space: Box of the estimates.
        seed: seeds the random candidate set (only used when D is not the grid).
        safety: a ``agents.safety.SafetyLimit``, or a number: the limit on ``max_abs_e`` (rad).
            Default ``SafetyLimit(0.1)``: the trial's largest tracking error at most 0.1 rad,
            about twice that of TwoLinkISS-v0's trial at the box centre (0.055 rad); state the
            limit of your plant.
        x0: the known-safe seed, the first query (default the box centre). If its observed
            signal exceeds the limit, a ``UserWarning`` says so; it stays in the safe set.
        beta: the confidence bounds' width in standard deviations, in (0, 100] (default from
            ``safety.probability``).
        length_scale: Matern length scale(s) of both GPs in normalised coordinates (the box
            mapped to [-1, 1] per parameter): a number in [1e-3, 1e3] or one per parameter.
            Default 0.2.
        signal_std: prior standard deviation of the safety signal about the limit, in its units
            (default ``|limit|``, 1 if the limit is 0; at most 1e100). noise_std: its measurement
            noise, same units (default ``signal_std / 100``; at most 1e100).
        cost_noise: the cost's noise standard deviation relative to the standard deviation of
            the costs told (default 0.01).
        fit_hyperparameters: fit both GPs' amplitude, length scales and noise by the marginal
            likelihood (from max(5, 2 d + 1) trials on) instead of keeping the values above
            (default False: the papers assume them known).
        grid_spacing: spacing of the grid D in normalised coordinates (the box mapped to
            [-1, 1] per parameter; default 0.02: 101 points per parameter).
        n_candidates: if given, D is this many points drawn uniformly from the box once from
            ``seed`` instead of the grid; also the size of D when the grid would exceed
            ``max_grid`` (default 10,000 then); at most 1,000,000.
        max_grid: the largest grid used (default 20,000 points: d <= 2 at spacing 0.02; at most
            1,000,000).
        max_expander_checks: the work bound of one ask: at most this many points of S_t are
            tested as expanders (each test costs O(|D| n) for n trials), those whose confidence
            interval is wider than every maximiser's, widest first; the first expander found is
            the query (no point tested later could be wider). Default 100.

    Learned state: ``candidates_`` (D, (N, d)), ``candidate_set_`` ("grid" or "random"), the
    observations ``X_``, ``costs_``, ``signals_``, ``violations_`` (trials told whose signal
    exceeded the limit), ``safety_`` (the ``SafeSet``). ``safe_set()`` returns S_t's points.
    """

    def __init__(self, action_space, seed: int | None = None, safety=None, x0=None, beta=None,
                 length_scale=0.2, signal_std=None, noise_std=None, cost_noise: float = 0.01,
                 fit_hyperparameters: bool = False, grid_spacing: float = 0.02, n_candidates: int | None = None,
                 max_grid: int = 20_000, max_expander_checks: int = 100):
        super().__init__(action_space, seed)
        self.safety, self.x0, self.beta = safety, x0, beta
        self.length_scale, self.signal_std, self.noise_std, self.cost_noise = length_scale, signal_std, noise_std, \
            cost_noise
        self.fit_hyperparameters = fit_hyperparameters
        self.grid_spacing, self.n_candidates, self.max_grid = grid_spacing, n_candidates, max_grid
        self.max_expander_checks = max_expander_checks

    @property
    def info_keys(self) -> tuple[str, ...]:
        """``(safety.key,)``, or nothing when the constraint is on the cost (key ``"J"``)."""
        limit = self._limit()
        return () if limit.key == "J" else (limit.key,)

    def _limit(self) -> SafetyLimit:
        return DEFAULT_SAFETY if self.safety is None else as_limit(self.safety)

    # -- set-up -----------------------------------------------------------------------------------
    def _setup(self) -> None:
        low, high = self._low, self._high
        d = low.size
        limit = self._limit()
        x0 = 0.5 * (low + high) if self.x0 is None else check_point("x0", self.x0, low, high)
        self.safety_ = SafeSet(limit, low, high, x0=x0, length_scale=self.length_scale, signal_std=self.signal_std,
                               noise_std=self.noise_std, fit_hyperparameters=self.fit_hyperparameters, beta=self.beta)
        cost_noise = check_real("cost_noise", self.cost_noise, 0.0, low_open=True)
        spacing = check_real("grid_spacing", self.grid_spacing, 0.0, low_open=True)
        check_int("max_grid", self.max_grid, 1, MAX_CANDIDATES)
        check_int("max_expander_checks", self.max_expander_checks, 1)
        if self.n_candidates is not None:
            check_int("n_candidates", self.n_candidates, 1, MAX_CANDIDATES)
        if self.n_candidates is None and grid_size(low, high, spacing) <= self.max_grid:  # a tiny spacing: inf
            candidates, self.candidate_set_ = box_grid(low, high, spacing), "grid"
        else:
            n = DEFAULT_RANDOM_CANDIDATES if self.n_candidates is None else int(self.n_candidates)
            candidates, self.candidate_set_ = self.rng_.uniform(low, high, (n, d)), "random"
        seed_row = np.all(candidates == x0, axis=1)
        if not seed_row.any():
            candidates = np.vstack([candidates, x0])
        self.candidates_ = candidates
        self.x0_index_ = int(np.flatnonzero(np.all(candidates == x0, axis=1))[0])
        self.Z_ = self.safety_.box.to_unit(candidates)
        with np.errstate(over="ignore", under="ignore"):
            cost_var = float(np.clip(cost_noise ** 2, 1e-12, 1e300))
        self.cost_gp_ = GPModel(check_length_scale(self.length_scale, d), cost_var, bool(self.fit_hyperparameters),
                                max(FIT_MIN, 2 * d + 1))
        self.X_, self.costs_, self.signals_ = [], [], []
        self.violations_ = 0
        self.warned_ = False
        self.observed_ = None
        self.state_ = None  # the sets and the next query of the current data, computed once

    # -- the safety signal ------------------------------------------------------------------------
    def observe(self, info: dict) -> None:
        """Store the trial's safety signal ``info[safety.key]`` (the largest of its entries) for the
        ``tell`` that follows."""
        self._ensure_setup()
        limit = self.safety_.limit
        if limit.key == "J":
            super().observe(info)
        if not self.pending_:
            raise RuntimeError("observe() reports the trial of the last ask(): call ask() first")
        if not isinstance(info, dict) or limit.key not in info:
            raise ValueError(f"observe() needs info[{limit.key!r}], the safety signal; got {info!r:.200}")
        self.observed_ = limit.signal(info[limit.key])

    def tell(self, action, reward) -> None:
        self._ensure_setup()
        if self.info_keys and self.observed_ is None and self.pending_:
            raise RuntimeError(f"SafeOpt needs observe({{{self.safety_.limit.key!r}: ...}}) before each tell() "
                               f"(agents.run does that)")
        super().tell(action, reward)

    def _tell(self, action: np.ndarray, reward: float) -> None:
        cost = float(compress(-reward))
        limit = self.safety_.limit
        signal = cost if limit.key == "J" else self.observed_
        self.X_.append(action)
        self.costs_.append(cost)
        self.signals_.append(signal)
        self.observed_ = None
        self.state_ = None
        if not signal <= limit.limit:
            self.violations_ += 1
            x0 = self.candidates_[self.x0_index_].astype(self.action_space.dtype).astype(np.float64)
            if np.array_equal(action, x0) and not self.warned_:
                self.warned_ = True
                warnings.warn(f"SafeOpt: the signal {limit.key} observed at x0 ({signal:.4g}) exceeds the limit "
                              f"({limit.limit:.4g}); x0 is assumed safe regardless", UserWarning, stacklevel=4)

    # -- the sets ---------------------------------------------------------------------------------
    def _cost_model(self) -> tuple[float, float]:
        y = np.asarray(self.costs_)
        centre, scale = float(np.mean(y)), float(np.std(y))
        scale = scale if scale > 0 and np.isfinite(scale) else 1.0
        self.cost_gp_.fit(self.safety_.box.to_unit(np.asarray(self.X_)), (y - centre) / scale)
        return centre, scale

    def _compute(self) -> dict:
        if self.state_ is not None:
            return self.state_
        if not self.X_:
            safe = np.zeros(len(self.candidates_), dtype=bool)
            safe[self.x0_index_] = True
            self.state_ = dict(safe=safe, query=self.x0_index_, estimate=self.x0_index_, n_checked=0)
            return self.state_
        safety = self.safety_
        safety.fit(np.asarray(self.X_), np.asarray(self.signals_))
        _, upper_s, relative_s = safety.bounds(self.candidates_, return_relative_std=True)
        safe = upper_s <= safety.limit.limit
        safe[self.x0_index_] = True
        idx = np.flatnonzero(safe)
        centre, scale = self._cost_model()
        beta = safety.beta
        mean_j, var_j = self.cost_gp_.posterior(self.Z_[idx])
        std_j = np.sqrt(var_j)
        lower_j, upper_j = mean_j - beta * std_j, mean_j + beta * std_j  # standardised units: order is J's
        maximisers = lower_j <= np.min(upper_j)
        width = np.maximum(std_j / np.sqrt(self.cost_gp_.prior_var), relative_s[idx])
        best_m = int(np.argmax(np.where(maximisers, width, -np.inf)))
        query, n_checked = int(idx[best_m]), 0
        outside = np.flatnonzero(~safe)
        wider = np.flatnonzero(width > width[best_m])
        if len(outside) and len(wider):
            order = wider[np.argsort(-width[wider], kind="stable")][: int(self.max_expander_checks)]
            found = safety.expanders(self.candidates_[idx[order]], self.candidates_[outside], first_only=True)
            n_checked = len(order) if not found.any() else int(np.argmax(found)) + 1
            if found.any():
                query = int(idx[order[int(np.argmax(found))]])
        estimate = int(idx[int(np.argmin(upper_j))])
        self.state_ = dict(safe=safe, query=query, estimate=estimate, n_checked=n_checked,
                           maximisers=idx[maximisers], cost_scale=(centre, scale))
        return self.state_

    def safe_set(self) -> np.ndarray:
        """The points of the current safe set S_t, (k, d) (before any trial: x0 alone)."""
        self._ensure_setup()
        return self.candidates_[self._compute()["safe"]].copy()

    def _ask(self) -> np.ndarray:
        return self.candidates_[self._compute()["query"]]

    def _estimate(self) -> np.ndarray:
        return self.candidates_[self._compute()["estimate"]]
