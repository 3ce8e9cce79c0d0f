"""GP-UCB (Srinivas et al.) as in the paper's Sec. GP-UCB: a lower confidence bound on a finite D'.

D' is the paper's uniform grid (0.02 spacing) when it has at most ``max_grid`` points (d <= 2 on
[-1, 1]^d), else, by default, a random subset of the box (the paper's other option) of 10,000
points drawn once from the seed: a 101^4 grid does not fit in memory.
"""

from __future__ import annotations

import numpy as np

from .base import Agent, check_int, check_point, check_real
from .forgetting import check_window, recent
from .rewards import compress
from .safety import SafetyOption


def box_grid(low: np.ndarray, high: np.ndarray, spacing: float) -> np.ndarray:
    """All points of a uniform grid over the box with the given spacing, (N, d); ends included."""
    axes = [np.linspace(lo, hi, int(round((hi - lo) / spacing)) + 1) for lo, hi in zip(low, high)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(axes))


DEFAULT_RANDOM_CANDIDATES = 10_000
"""|D'| of the random candidate set used when the grid would exceed ``max_grid`` points."""


class GPUCB(SafetyOption, Agent):
    """GP-UCB for minimisation: query argmin over D' of mu - sqrt(beta_t) sigma.

    The paper's settings are the defaults: a zero-mean GP with the squared-exponential kernel
    ``exp(-|x - x'|^2 / (2 l^2))``, ``l = 0.2``, observation noise ``sigma = 0.1``, fixed (not
    fitted) hyperparameters, ``beta_t = 2 log(|D'| t^2 pi^2 / (6 delta))``, ``delta = 0.05``.
    The GP is scikit-learn's ``GaussianProcessRegressor``. Costs beyond 1e6 in magnitude are
    modelled through ``agents.rewards.compress`` (order-preserving), so that a huge cost cannot
    overflow the posterior.

    Args:
        action_space: Box of the estimates.
        seed: seeds the random candidate set (only used with ``n_candidates``).
        length_scale: l, in action units. noise_std: sigma, in units of J. delta: confidence.
        grid_spacing: spacing of the uniform grid D' over the box (0.02: 101 x 101 points on
            [-1, 1]^2).
        n_candidates: if given, D' is this many points drawn uniformly from the box instead
            (the paper's other option, a random subset of the box), once, from ``seed``.
        max_grid: the largest grid used. A grid of more points (d >= 3 at spacing 0.02: 101^3
            is a million points; 101^4 would need 800 MB) is replaced by default by the random
            D' of ``n_candidates`` points, 10,000 when not given: GP-UCB then runs on every
            environment, its beta_t using that |D'|. The paper's d = 2 keeps its grid.
        x0: the first query, before any data (the prior is flat there). Default: the box
            centre, i.e. D_hat = 0 as in the paper's MES.
        window: forgetting for a drifting truth: None (default, keep every observation) or
            the number of most recent observations the GP is fitted on (a sliding window).

    The ``estimate`` is the minimiser over D' of the posterior mean. Learned state: ``candidates_``
    (D', (N, d)), ``candidate_set_`` ("grid" or "random"), the observations ``X_``, ``y_``; with
    ``safety`` also ``safe_`` (the ``SafeSet``), ``signals_`` and ``violations_`` (trials told
    whose signal exceeded the limit). Invalid arguments raise ``ValueError`` naming them.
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
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import RBF

        for name in ("length_scale", "noise_std", "grid_spacing"):
            check_real(name, getattr(self, name), 0.0, low_open=True)
        check_window(self.window)
        check_real("delta", self.delta, 0.0, 1.0, low_open=True, high_open=True)
        check_int("max_grid", self.max_grid, 1)
        grid_size = np.prod([round((hi - lo) / self.grid_spacing) + 1.0 for lo, hi in zip(self._low, self._high)])
        if self.n_candidates is None and grid_size <= self.max_grid:
            self.candidates_, self.candidate_set_ = box_grid(self._low, self._high, self.grid_spacing), "grid"
        else:
            n = DEFAULT_RANDOM_CANDIDATES if self.n_candidates is None else check_int("n_candidates", self.n_candidates, 1)
            self.candidates_ = self.rng_.uniform(self._low, self._high, (int(n), self._low.size))
            self.candidate_set_ = "random"
        self.gp_ = GaussianProcessRegressor(kernel=RBF(self.length_scale, length_scale_bounds="fixed"),
                                            alpha=self.noise_std ** 2, optimizer=None, normalize_y=False)
        self.X_, self.y_ = [], []
        self.first_ = (0.5 * (self._low + self._high) if self.x0 is None
                       else check_point("x0", self.x0, self._low, self._high))
        self._safety_setup(self.first_)
        if self.safe_ is not None and not np.all(self.candidates_ == self.first_, axis=1).any():
            self.candidates_ = np.vstack([self.candidates_, self.first_])  # x0 is always a safe candidate

    def beta(self, t: int) -> float:
        """beta_t = 2 log(|D'| t^2 pi^2 / (6 delta)) for round t = 1, 2, ..."""
        return 2.0 * np.log(len(self.candidates_) * t ** 2 * np.pi ** 2 / (6.0 * self.delta))

    def _posterior(self, return_std: bool):
        self.gp_.fit(np.asarray(recent(self.X_, self.window)), np.asarray(recent(self.y_, self.window)))
        return self.gp_.predict(self.candidates_, return_std=return_std)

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
        from sklearn.base import clone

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
        gp = clone(self.gp_)
        while len(batch) < n:
            pts = np.asarray(X + batch)
            gp.fit(pts, np.zeros(len(pts)))
            _, sigma = gp.predict(self.candidates_, return_std=True)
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
            mu = self._posterior(return_std=False)
            if self.safe_ is not None:
                mu = np.where(self._safe_mask(self.candidates_), mu, np.inf)
            self.estimate_ = self.candidates_[int(np.argmin(mu))]
        return self.estimate_
