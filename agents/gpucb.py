"""GP-UCB (Srinivas et al.) as in the paper's Sec. GP-UCB: a lower confidence bound on a finite D'.

Lengths (the kernel's length scale, the grid's spacing) are in normalised coordinates, the box
mapped to [-1, 1] per parameter, so the paper's settings mean the same on any box (on the
paper's [-1, 1]^d they are its numbers). D' is the paper's uniform grid (spacing 0.02: 101 points
per parameter) when it has at most ``max_grid`` points (d <= 2), else, by default, a random
subset of the box (the paper's other option) of 10,000 points drawn once from the seed: a 101^4
grid does not fit in memory.
"""

from __future__ import annotations

import numpy as np

from .base import Agent, check_int, check_point, check_real
from .forgetting import check_window, recent
from .rewards import compress
from .safety import STD_MAX, SafetyOption, check_length_scale
from .surrogate import GaussianProcess, SquaredExponential, UnitBox


def grid_counts(low: np.ndarray, high: np.ndarray, spacing: float) -> np.ndarray:
    """Points per parameter of the grid of ``spacing`` in normalised coordinates (the box mapped
    to [-1, 1] per parameter: 2 / spacing intervals, ends included; one point where low == high),
    (d,) float (a tiny spacing gives inf, not an overflow)."""
    with np.errstate(over="ignore", divide="ignore"):
        count = np.round(2.0 / float(spacing)) + 1.0
    return np.where(np.asarray(high) > np.asarray(low), count, 1.0)


def grid_size(low: np.ndarray, high: np.ndarray, spacing: float) -> float:
    """The number of points of that grid (inf for a spacing so tiny that it overflows)."""
    with np.errstate(over="ignore"):
        return float(np.prod(grid_counts(low, high, spacing)))


def box_grid(low: np.ndarray, high: np.ndarray, spacing: float) -> np.ndarray:
    """All points (N, d) of the uniform grid over the box of ``spacing`` in normalised
    coordinates (``grid_counts``), in action units; ends included."""
    axes = [np.linspace(lo, hi, int(n)) for lo, hi, n in zip(low, high, grid_counts(low, high, spacing))]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(axes))


DEFAULT_RANDOM_CANDIDATES = 10_000
"""|D'| of the random candidate set used when the grid would exceed ``max_grid`` points."""
MAX_CANDIDATES = 1_000_000
"""The largest candidate set (``n_candidates``, ``max_grid``): one ask holds a few (N, n) arrays."""
SUPPORTED_STD = 0.5
"""The estimate is only taken where the posterior standard deviation is at most this (the prior's
is 1): where the data have explained three quarters of the prior variance. Further out the
posterior mean is mostly the prior's zero, below any positive cost, and no evidence of one."""


class GPUCB(SafetyOption, Agent):
    """GP-UCB for minimisation: query argmin over D' of mu - sqrt(beta_t) sigma.

    The paper's settings are the defaults: a zero-mean GP with the squared-exponential kernel
    ``exp(-|z - z'|^2 / (2 l^2))``, ``l = 0.2``, observation noise ``sigma = 0.1``, fixed (not
    fitted) hyperparameters, ``beta_t = 2 log(|D'| t^2 pi^2 / (6 delta))``, ``delta = 0.05``, with
    ``z`` the action in normalised coordinates (the box mapped to [-1, 1] per parameter; on the
    paper's [-1, 1]^d, z is the action). The GP is ``agents.surrogate.GaussianProcess`` on the unit
    cube (the length scale halved there), conditioned on the observations for each ask.
    Costs beyond 1e6 in magnitude are modelled through ``agents.rewards.compress``
    (order-preserving), so that a huge cost cannot overflow the posterior.

    Args:
        action_space: Box of the estimates.
        seed: seeds the random candidate set (only used with ``n_candidates``).
        length_scale: l, in normalised coordinates (a number, or one per parameter, in
            [1e-3, 1e3]; 0.2 is a tenth of the box's width). noise_std: sigma, in units of J
            (positive, at most ``agents.safety.STD_MAX``). delta: confidence.
        grid_spacing: spacing of the uniform grid D' over the box, in normalised coordinates
            (0.02: 101 points per parameter, 101 x 101 at d = 2).
        n_candidates: if given, D' is this many points drawn uniformly from the box instead
            (the paper's other option, a random subset of the box), once, from ``seed``.
        max_grid: the largest grid used. A grid of more points (d >= 3 at spacing 0.02: 101^3
            is a million points; 101^4 would need 800 MB) is replaced by default by the random
            D' of ``n_candidates`` points, 10,000 when not given: GP-UCB then runs on every
            environment, its beta_t using that |D'|. The paper's d = 2 keeps its grid.
        x0: the first query, before any data (the prior is flat there). Default: the box
            centre, i.e. theta_hat = 0 as in the paper's MES.
        window: forgetting for a drifting truth: None (default, keep every observation) or
            the number of most recent observations the GP is fitted on (a sliding window).

    The ``estimate`` is the minimiser of the posterior mean over the points of D' where the data
    support the model (posterior standard deviation at most ``SUPPORTED_STD``, half the prior's)
    and over the observed points: so by the model's own posterior it is never worse than the best
    observation, and it is never a point where the mean is only the prior's zero (far from the
    data a zero-mean GP's mean is 0, below any positive cost). Learned state: ``candidates_``
    (D', (N, d), action units), ``candidate_set_`` ("grid" or "random"), the observations ``X_``,
    ``y_``; with ``safety`` also ``safe_`` (the ``SafeSet``), ``signals_`` and ``violations_``
    (trials told whose signal exceeded the limit). Invalid arguments raise ``ValueError`` naming
    them.
    """

    def __init__(self, action_space, seed: int | None = None, length_scale: float = 0.2,
                 noise_std: float = 0.1, delta: float = 0.05, grid_spacing: float = 0.02,
                 n_candidates: int | None = None, x0=None, max_grid: int = 100_000, window: int | None = None,
                 safety=None, safety_model=None):
        super().__init__(action_space, seed)
        self.safety, self.safety_model = safety, safety_model
        self.length_scale, self.noise_std, self.delta = length_scale, noise_std, delta
        self.grid_spacing, self.n_candidates, self.x0 = grid_spacing, n_candidates, x0
        self.max_grid = max_grid
        self.window = window

    def _setup(self) -> None:
        length_scale = check_length_scale(self.length_scale, self._low.size)
        check_real("noise_std", self.noise_std, 0.0, STD_MAX, low_open=True)
        check_real("grid_spacing", self.grid_spacing, 0.0, low_open=True)
        check_window(self.window)
        check_real("delta", self.delta, 0.0, 1.0, low_open=True, high_open=True)
        check_int("max_grid", self.max_grid, 1, MAX_CANDIDATES)
        if self.n_candidates is None and grid_size(self._low, self._high, self.grid_spacing) <= self.max_grid:
            self.candidates_, self.candidate_set_ = box_grid(self._low, self._high, self.grid_spacing), "grid"
        else:
            n = DEFAULT_RANDOM_CANDIDATES if self.n_candidates is None else self.n_candidates
            n = check_int("n_candidates", n, 1, MAX_CANDIDATES)
            self.candidates_ = self.rng_.uniform(self._low, self._high, (int(n), self._low.size))
            self.candidate_set_ = "random"
        self.box_ = UnitBox(self._low, self._high)
        self.gp_ = GaussianProcess(SquaredExponential(1.0, UnitBox.length(length_scale)), float(self.noise_std) ** 2)
        self.X_, self.y_ = [], []
        self.first_ = (0.5 * (self._low + self._high) if self.x0 is None
                       else check_point("x0", self.x0, self._low, self._high))
        self._safety_setup(self.first_)
        if self.safe_ is not None and not np.all(self.candidates_ == self.first_, axis=1).any():
            self.candidates_ = np.vstack([self.candidates_, self.first_])  # x0 is always a safe candidate

    def beta(self, t: int) -> float:
        """beta_t = 2 log(|D'| t^2 pi^2 / (6 delta)) for round t = 1, 2, ..."""
        return 2.0 * np.log(len(self.candidates_) * t ** 2 * np.pi ** 2 / (6.0 * self.delta))

    def _posterior(self, return_std: bool, points: np.ndarray | None = None):
        """The GP fitted on the (windowed) observations, its mean (and std) at ``points`` (default D')."""
        X, y = np.asarray(recent(self.X_, self.window)), np.asarray(recent(self.y_, self.window))
        self.gp_.fit(self.box_.to_unit(X), y)
        U = self.box_.to_unit(self.candidates_ if points is None else points)
        return (self.gp_.mean(U), self.gp_.std(U)) if return_std else self.gp_.mean(U)

    def _ask(self) -> np.ndarray:
        if not self.X_:
            return self.first_
        mu, sigma = self._posterior(return_std=True)
        t = len(self.X_) + 1
        score = mu - np.sqrt(self.beta(t)) * sigma
        if self.safe_ is not None:
            score = np.where(self._safe_mask(self.candidates_), score, np.inf)
        return self.candidates_[int(np.argmin(score))]

    def _ask_batch(self, n: int) -> np.ndarray:
        """GP-BUCB (Desautels, Krause, Burdick, JMLR 2014): hallucinated observations.

        The k-th point of the batch minimises mu - sqrt(beta_t) sigma where mu is the posterior
        mean of the real data and sigma the posterior standard deviation once the batch's first
        k - 1 points are treated as observed (sigma does not depend on the values; t counts
        the batch's points too). Points are distinct: a chosen point's sigma drops to ~noise.
        """
        if self.safe_ is not None:
            raise ValueError("ask(n): GPUCB with safety proposes one point at a time (use ask() without n)")
        if n > len(self.candidates_):
            raise ValueError(f"ask(n) takes at most the {len(self.candidates_)} points of the candidate set (distinct "
                             f"points), got n = {n}; use a finer grid_spacing or more n_candidates")
        X = [np.asarray(x) for x in recent(self.X_, self.window)]
        if not X:  # no data: start at x0, hallucinate from there
            batch = [self.first_]
            mu = np.zeros(len(self.candidates_))
        else:
            batch = []
            mu = self._posterior(return_std=False)
        gp = GaussianProcess(self.gp_.kernel, self.gp_.noise_variance)
        candidates = self.box_.to_unit(self.candidates_)
        while len(batch) < n:
            pts = np.asarray(X + batch)
            sigma = gp.fit(self.box_.to_unit(pts), np.zeros(len(pts))).std(candidates)
            t = len(pts) + 1
            score = mu - np.sqrt(self.beta(t)) * sigma
            for b in batch:  # never repeat a point of this batch
                score[np.all(self.candidates_ == b, axis=1)] = np.inf
            batch.append(self.candidates_[int(np.argmin(score))])
        return np.asarray(batch)

    def _tell(self, action: np.ndarray, reward: float) -> None:
        self.X_.append(action)
        self.y_.append(float(compress(-reward)))  # the GP models the cost J (compressed beyond 1e6: no overflow)
        if self.safe_ is not None:
            self._safety_record(action, -float(reward))
        self.estimate_ = None

    def _estimate(self) -> np.ndarray:
        if not self.X_:
            return self.first_
        if getattr(self, "estimate_", None) is None:
            self.estimate_ = self._supported_minimiser()
        return self.estimate_

    def _supported_minimiser(self) -> np.ndarray:
        """The minimiser of the posterior mean over the points of D' and the observed points
        where the data support the model (posterior std at most ``SUPPORTED_STD`` of the prior's;
        safe points only, under safety). The observed points always qualify, so by the model the
        estimate is never worse than the best of them."""
        points = np.vstack([self.candidates_, np.asarray(recent(self.X_, self.window))])
        mu, sd = self._posterior(return_std=True, points=points)
        supported = sd <= SUPPORTED_STD
        supported[len(self.candidates_):] = True
        if self.safe_ is not None:
            safe = self._safe_mask(points)
            # a window can drop every observation near the safe set: then any safe point (x0 is one)
            supported = supported & safe if np.any(supported & safe) else safe
        return points[int(np.argmin(np.where(supported, mu, np.inf)))]
