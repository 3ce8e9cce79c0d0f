"""The project's recommended sample-efficient learner: Bayesian optimisation with a quadratic prior.

Why this design (see the README for the measured comparison): for small estimation errors the
ISS error dynamics are linear in ``E - E_hat``, so the cost is close to a quadratic bowl around
the true parameters; over the whole box it is not quite one. So the surrogate
(``agents.surrogate.QuadraticGP``) is a Gaussian process whose prior covariance holds every
quadratic (a degree-2 polynomial kernel) plus a squared-exponential term for the rest, with a
fitted white-noise level: it needs no full quadratic's worth of points before it models
anything, and under measurement noise it smooths instead of chasing the noise. The next query
minimises a lower confidence bound (under noise: a local design that locates the minimiser), the
estimate is the minimiser of the posterior mean where the data supports it, both continuously
(L-BFGS-B with analytic gradients, from several starts). ``credible_region`` reports
how sure the estimate is. It only ever sees actions and costs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from .base import Agent, check_int, check_point, check_real
from .forgetting import check_window, recent
from .rewards import compress
from .safety import SafetyOption
from .surrogate import NOISE_BOUNDS, QuadraticGP, one_blas_thread

THOMPSON_DRAWS, THOMPSON_POINTS = 64, 300
"""Posterior draws and points behind one Thompson-sampling query."""
RESTART_GROWTH = 1.25
"""The hyperparameters get random restarts each time the data has grown by this factor."""
FIT_EVERY_TRIAL_UNTIL = 100
"""Up to this many observations the hyperparameters are fitted anew after every trial (each fit
O(n^3)); beyond, only when the data has grown by ``RESTART_GROWTH`` since the last fit, and in
between the posterior takes each new trial with the hyperparameters kept (``QuadraticGP.append``,
O(n^2)): the work per trial then grows as n^2 (amortised), not n^3. Not with a ``window``."""
NOISE_MATERIAL = 1e-6
"""Fitted noise variance, relative to the costs' variance, from which ``acquisition="auto"`` queries
the local design, from (d + 1)(d + 2) trials on (exact costs fit the lower bound, 1e-13, once the
bowl is pinned down, but up to about 1e-6 before: a misfit called noise)."""
NOISE_PERSISTENT = 1e-8
"""... or, from 1.5 (d + 1)(d + 2) trials on, this level in each of the last ``NOISE_PERSISTENCE`` fits:
measured on TwoLinkISS-v0, noise of std 0.01 fits 2e-7 to 1e-5 (10 % and 90 % quantiles), the
costs' variance being that of the whole box, so at 1e-6 alone half of those trials missed the design."""
NOISE_IMPLAUSIBLE = 0.25
"""... and below which (a fit that calls a quarter of the costs' variance noise has failed)."""
NOISE_PERSISTENCE = 3
"""Consecutive fits behind ``NOISE_PERSISTENT``."""
MAX_INIT = 10_000
"""The largest initial design (``n_init``): it is drawn, and held, up front."""
MAX_STARTS = 100
"""The most ``n_starts`` and ``gp_restarts``: each is a local optimisation in every trial."""
MAX_REGION_SAMPLES = 10_000
"""The most posterior draws of ``credible_region`` (``n_samples``)."""
MAX_REGION_POINTS = 4_000
"""The most points of ``credible_region``'s draws (``n_points``): each draw needs their (n, n)
covariance's Cholesky factor."""
DESIGN_RADIUS_MAX = 0.25
"""The local design's largest radius, in box widths."""
DESIGN_SIGNAL = 4.0
"""The design's radius along an eigenvector is at least where the bowl rises by this many noise
standard deviations (lambda r^2 / 2 = 4 sigma_n): closer points say little about the minimiser."""
SUPPORT_RADIUS = 0.1
"""An estimate within this distance (box widths) of an observation is supported by it."""
FACE_DISTANCE = 0.01
"""An estimate within this distance (box widths) of a face is on it (it needs an observation near)."""
REPEAT_DISTANCE = 1e-3
"""A query within this distance (box widths, per coordinate) of an observed point repeats it."""
ACQUISITIONS = ("auto", "lcb", "thompson")
RADIUS_STEPS = 24
"""Radii tried, up to ``DESIGN_RADIUS_MAX``, for where the model's quadratic holds."""
SAFE_GRID = {1: 1001, 2: 101}
"""Under ``safety``: points per parameter of the candidate grid for d <= 2 (spacing 0.001 and 0.01
box widths: 1,001 and 10,201 points). A point is only deemed safe within about 0.02 normalised
units of a trial at the default ``SafeSet`` length scale and a margin of a third of the limit, so
the grid must be that fine for the safe set to grow."""
SAFE_RANDOM, SAFE_CLOUD, SAFE_CLOUD_STD = 5000, 1000, 0.03
"""Under ``safety``, d >= 3: the candidates are SAFE_RANDOM points drawn uniformly once from the
seed, plus, each trial, SAFE_CLOUD points of Gaussian clouds (std SAFE_CLOUD_STD box widths, per
coordinate), half around the estimate and half around the last query: at most 6,001 points (with x0)."""
SAFE_STALL = 3
"""Under ``safety``: an expander is queried when the safe set has not grown over this many trials
and the lower confidence bound's minimiser is interior to it."""
SAFE_INTERIOR = 0.1
"""... interior: no unsafe candidate within this distance (box widths, per coordinate)."""
SAFE_EXPANDER_CHECKS = 100
"""... at most this many safe candidates (the widest signal posteriors first) are tested as expanders."""


@dataclass(frozen=True)
class CredibleRegion:
    """Where the minimiser of the cost is, given the data: from joint posterior draws of the cost.

    Attributes:
        level: the nominal probability of each region (e.g. 0.9).
        samples: (n, d) minimisers of the posterior draws, in action units.
        lower, upper: (d,) equal-tailed per-coordinate credible intervals at ``level``.
        centre: (d,) the samples' mean. scale: (d, d) their covariance.
        radius: the ``level`` quantile of the samples' Mahalanobis distances to ``centre``: the
            joint region is the ellipsoid ``(x - centre)^T scale^-1 (x - centre) <= radius^2``.
    """

    level: float
    samples: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    centre: np.ndarray
    scale: np.ndarray
    radius: float

    def distance(self, x) -> float:
        """Mahalanobis distance of a point (d,) to ``centre`` under ``scale``."""
        r = np.asarray(x, dtype=np.float64) - self.centre
        return float(np.sqrt(max(r @ np.linalg.pinv(self.scale) @ r, 0.0)))

    def contains(self, x) -> bool:
        """Whether a point (d,) lies in the joint (ellipsoidal) credible region."""
        return self.distance(x) <= self.radius

    def covers(self, x) -> np.ndarray:
        """Per coordinate, whether a point (d,) lies in the credible interval: (d,) bool."""
        x = np.asarray(x, dtype=np.float64)
        return (self.lower <= x) & (x <= self.upper)


class QuadGP(SafetyOption, Agent):
    """Bayesian optimisation with a quadratic-plus-squared-exponential GP prior and fitted noise.

    Args:
        action_space: Box of the estimates (any dimension d).
        seed: seeds the initial design, the hyperparameter restarts and the random starts of
            the inner minimisations.
        n_init: size of the initial design, 2 to ``MAX_INIT``; default 2d + 1 (5 at d = 2, 19 at
            d = 9): the box centre plus a scrambled Latin hypercube. The polynomial prior lets
            the model start before a quadratic's (d + 1)(d + 2) / 2 points.
        kappa: weight of the posterior standard deviation in the lower confidence bound
            mu - kappa sigma of the next query (small: the bowl is found early; the rest refines).
        n_starts: L-BFGS-B starts for each inner minimisation (best observed point, current
            estimate, the rest uniform in the box), 1 to ``MAX_STARTS``.
        gp_restarts: random restarts of the marginal-likelihood fit, besides the start from the
            previous fit, 0 to ``MAX_STARTS``.
        length_scale_bounds: bounds of the fitted length scales, in units of the box width.
        noise_bounds: bounds of the fitted noise variance, relative to the costs' variance.
        kappa_estimate: the estimate minimises mu + kappa_estimate sigma; 0 (default): the
            posterior mean.
        acquisition: ``"auto"`` (default): the minimiser of the lower confidence bound
            mu - kappa sigma, until the fitted noise is material (``NOISE_MATERIAL``, from
            (d + 1)(d + 2) trials on); then a local design around the estimate (``_design_point``:
            +- r along the posterior mean's principal axes, r as far as the model's quadratic holds
            to the noise level, the point that most lowers the minimiser's Cramér–Rao covariance),
            so that repeated trials keep locating the minimiser instead of re-measuring the cost
            at it. ``"lcb"``: the lower confidence bound only. ``"thompson"``: the minimiser of
            one posterior draw of the cost (Thompson sampling). A lower-confidence-bound query that
            repeats an observation on a face of the box becomes a Thompson draw.
        window: forgetting for a drifting truth: None (default, keep every observation) or
            the number of most recent observations the model is fitted on (a sliding window;
            the best point seen is taken from the window too).
        x0: the first query, box units (default the box centre, the design's first point).
        safety: None (default: everything above, no safety code runs), or a limit on a per-trial
            safety signal: an ``agents.safety.SafetyLimit`` or a number, the limit on
            ``info["max_abs_e"]`` (rad). A safe variant of this learner, in the spirit of
            SafeOpt's safe set with this learner's acquisition inside it: a ``SafeSet`` (a GP of
            the signal, ``agents.safety``) is fitted on the signals seen; a point is safe if the
            signal's upper bound there is within the limit at ``safety.probability``, and x0 (the
            known-safe start, before any data the only safe point). The initial design is x0
            alone; each query is the minimiser of the lower confidence bound mu - kappa sigma of
            J over the safe points of a candidate set (a grid of ``SAFE_GRID`` points for d <= 2;
            for d >= 3 ``SAFE_RANDOM`` points drawn once from the seed plus clouds of
            ``SAFE_CLOUD`` around the estimate and the last query), refined by L-BFGS-B from there
            and kept if still safe; it is an expander (``SafeSet.expanders``: a safe point whose optimistic signal
            would make an unsafe candidate safe, the widest signal posterior first) while no model
            is fitted (one trial), and whenever that minimiser is interior to the safe set (no
            unsafe candidate within ``SAFE_INTERIOR`` box widths) and the safe set has not grown
            over the last ``SAFE_STALL`` trials. The estimate minimises the posterior mean over the
            safe candidates the same way (then the support check below). ``acquisition`` and the
            local design are not used under safety. ``info_keys`` is
            ``(safety.key,)`` (empty for key ``"J"``): ``agents.run`` hands ``observe`` the signal
            before each ``tell``.
        safety_model: None (the ``SafeSet`` defaults: length scale 0.2 in normalised
            coordinates, the box mapped to [-1, 1] per parameter; signal std ``|limit|``; noise
            std a hundredth of that) or a dict of ``SafeSet`` keyword arguments (``length_scale``,
            ``signal_std``, ``noise_std`` in the signal's units, ``fit_hyperparameters``,
            ``beta``). Only used with ``safety``.

    The ``estimate`` is the minimiser of the posterior mean over the box (before any data: the
    box centre), unless it lies on a face of the box with no observation within
    ``SUPPORT_RADIUS`` box widths: then the best observed point (the observation with the lowest
    posterior mean), so that an estimate extrapolated to a box edge before the bowl is pinned
    down does not reach the plant. A fit that calls most of the costs' variance noise
    (``NOISE_IMPLAUSIBLE``, from (d + 1)(d + 2) observations on: e.g. a sliding window that holds
    only near-identical costs at the minimiser) leaves the estimate where it was. Costs beyond 1e6 in magnitude
    are modelled through ``agents.rewards.compress`` (logarithmic beyond 1e6, order-preserving),
    so that any finite cost keeps the fit finite.
    Learned state: ``model_`` (the fitted ``QuadraticGP``), ``U_``/``y_`` (observations, unit
    cube), ``design_``, ``estimate_``, ``noise_fits_`` (the fitted noise variance after each
    trial); with ``safety`` also ``safe_`` (the ``SafeSet``), ``signals_``, ``violations_``
    (trials told whose signal exceeded the limit) and ``safe_candidates_`` (box units). Invalid
    arguments raise ``ValueError`` naming them.
    """

    def __init__(self, action_space, seed: int | None = None, n_init: int | None = None, kappa: float = 1.5,
                 n_starts: int = 5, gp_restarts: int = 1, length_scale_bounds=(0.02, 20.0),
                 noise_bounds=NOISE_BOUNDS, kappa_estimate: float = 0.0, acquisition: str = "auto",
                 window: int | None = None, x0=None, safety=None,
                 safety_model=None):
        super().__init__(action_space, seed)
        self.x0, self.safety, self.safety_model = x0, safety, safety_model
        self.window = window
        self.acquisition = acquisition
        self.kappa_estimate = kappa_estimate
        self.n_init, self.kappa, self.n_starts = n_init, kappa, n_starts
        self.gp_restarts, self.length_scale_bounds, self.noise_bounds = gp_restarts, length_scale_bounds, noise_bounds

    def _setup(self) -> None:
        from scipy.stats import qmc

        d = self._low.size
        n_init = 2 * d + 1 if self.n_init is None else check_int("n_init", self.n_init, 2, MAX_INIT)  # a GP needs 2
        for name in ("kappa", "kappa_estimate"):
            check_real(name, getattr(self, name), 0.0)
        check_int("n_starts", self.n_starts, 1, MAX_STARTS)
        check_int("gp_restarts", self.gp_restarts, 0, MAX_STARTS)
        if self.acquisition not in ACQUISITIONS:
            raise ValueError(f"acquisition must be one of {', '.join(map(repr, ACQUISITIONS))}, "
                             f"got {self.acquisition!r}")
        check_window(self.window)
        design = [np.full(d, 0.5)]
        if n_init > 1:
            design.extend(qmc.LatinHypercube(d, seed=self.rng_).random(n_init - 1))
        self.design_ = [self._to_box(u) for u in design]
        self.U_, self.y_ = [], []
        self.model_ = None
        self.restarted_at_ = 0
        self.noise_fits_ = []
        self.estimate_ = self._to_box(np.full(d, 0.5))
        if self.x0 is not None:
            self.design_[0] = self.estimate_ = check_point("x0", self.x0, self._low, self._high)
        self._safety_setup(self.design_[0])
        if self.safe_ is not None:
            self.design_ = self.design_[:1]
            if d in SAFE_GRID:
                axis = np.linspace(0.0, 1.0, SAFE_GRID[d])
                fixed = np.stack(np.meshgrid(*[axis] * d, indexing="ij"), axis=-1).reshape(-1, d)
            else:
                fixed = self.rng_.uniform(0.0, 1.0, (SAFE_RANDOM, d))
            self.safe_fixed_ = np.vstack([self._to_box(fixed), self.design_[0]])
            self.safe_sizes_ = []
            self._safe_candidates_update()

    # Work in the unit cube u = (x - low) / (high - low).
    def _to_unit(self, x):
        return (np.asarray(x) - self._low) / (self._high - self._low)

    def _to_box(self, u):
        return self._low + np.asarray(u) * (self._high - self._low)

    def _fit(self) -> None:
        n = len(self.U_)
        # Random restarts of the hyperparameter fit when the data has grown by a quarter since the
        # last ones (a geometric schedule); in between the fit starts from the previous optimum only.
        restart = self.model_ is None or n >= RESTART_GROWTH * self.restarted_at_
        if not restart and n > FIT_EVERY_TRIAL_UNTIL and self.window is None:
            self.model_.append(self.U_[-1], self.y_[-1])
            return
        if restart:
            self.restarted_at_ = n
        model = QuadraticGP(self.length_scale_bounds, self.noise_bounds)
        U, y = np.asarray(recent(self.U_, self.window)), np.asarray(recent(self.y_, self.window))
        self.model_ = model.fit(U, y, int(self.rng_.integers(2**31)),
                                previous=self.model_, restarts=int(self.gp_restarts) if restart else 0)

    def _minimise(self, kappa: float) -> np.ndarray:
        d = self._low.size
        U, y = recent(self.U_, self.window), recent(self.y_, self.window)
        starts = [U[int(np.argmin(y))], self._to_unit(self.estimate_)]
        starts += list(self.rng_.uniform(0, 1, (max(0, int(self.n_starts) - 2), d)))
        best_u, best_f = None, np.inf
        for u0 in starts:
            res = minimize(self.model_.bound_and_gradient, np.clip(u0, 0, 1), args=(kappa,), jac=True,
                           method="L-BFGS-B", bounds=[(0.0, 1.0)] * d)
            if res.fun < best_f:
                best_u, best_f = res.x, res.fun
        return self._to_box(best_u)

    def _credible(self, x: np.ndarray) -> np.ndarray:
        """The estimate x (box units), unless it lies on a face of the box (``FACE_DISTANCE``)
        with no observation within ``SUPPORT_RADIUS``: then the best observed point (the
        observation with the lowest posterior mean). A minimiser extrapolated to a box edge before
        the bowl is pinned down is no estimate to hand to the plant. Interior estimates are kept:
        in d >= 3 the nearest observation is rarely that close, and replacing them by observed
        points made the final estimates worse."""
        u = self._to_unit(x)
        if not self._on_face(u):
            return x
        U = np.asarray(recent(self.U_, self.window))
        if np.min(np.linalg.norm(U - u, axis=1)) <= SUPPORT_RADIUS:
            return x
        return self._to_box(U[int(np.argmin(self.model_.mean(U)))])

    def _repeats_face_point(self, x: np.ndarray) -> bool:
        """Whether x (box units) is an observed point on a face of the box (within
        ``REPEAT_DISTANCE`` and ``FACE_DISTANCE``): the lower confidence bound can stick to a box
        face or corner so, repeating a cost that says little new; a Thompson draw is asked instead
        (it still comes back there if the posterior puts the minimiser there)."""
        U, u = np.asarray(recent(self.U_, self.window)), self._to_unit(x)
        near = np.min(np.max(np.abs(U - u), axis=1)) <= REPEAT_DISTANCE
        return bool(near) and self._on_face(u)

    @staticmethod
    def _on_face(u: np.ndarray) -> bool:
        """Whether a unit-cube point lies within ``FACE_DISTANCE`` of a face of the box."""
        return bool(np.any(np.minimum(u, 1.0 - u) <= FACE_DISTANCE))

    def _fitted_and_needed(self) -> tuple[int, int]:
        """The number of observations the model is fitted on (a window's, with one) and twice a
        quadratic's number of coefficients, (d + 1)(d + 2): from that many on, the noise level
        can be told from the bowl's shape."""
        d = self._low.size
        return len(recent(self.U_, self.window)), (d + 1) * (d + 2)

    def _noise_is_material(self) -> bool:
        """Whether the queries should be the local design: from (d + 1)(d + 2) observations on,
        the fitted noise is above ``NOISE_MATERIAL``, or from 1.5 times as many on (when exact
        costs no longer fit as noise) it has been above ``NOISE_PERSISTENT`` in each of the last
        ``NOISE_PERSISTENCE`` fits; and the fit has not failed (``_fit_has_failed``)."""
        n, m = self._fitted_and_needed()
        if n < m or self._fit_has_failed():
            return False
        last = self.noise_fits_[-NOISE_PERSISTENCE:]
        noise = self.noise_fits_[-1]
        return noise > NOISE_MATERIAL or (2 * n >= 3 * m and min(last) > NOISE_PERSISTENT)

    def _fit_has_failed(self) -> bool:
        """Whether the fit calls most of the costs' variance noise (``NOISE_IMPLAUSIBLE``) with
        at least (d + 1)(d + 2) observations: its posterior mean is then nearly flat and its
        minimiser says nothing, so the estimate stays where the last credible fit put it. A
        sliding window full of near-identical costs at the minimiser fits so."""
        n, m = self._fitted_and_needed()
        return n >= m and self.noise_fits_[-1] >= NOISE_IMPLAUSIBLE

    def _design_point(self) -> np.ndarray | None:
        """The next point (unit cube) of a design around the estimate for locating the minimiser
        under noise, or None where the posterior mean is not a bowl there or the estimate is on a
        face of the box.

        Candidates: the estimate +- r_k v_k along the eigenvectors v_k of the posterior mean's
        Hessian, r_k as far as the model's own quadratic holds to the fitted noise level. Of
        those, the one that most lowers the trace of the minimiser's Cramér–Rao covariance given
        the observations near the estimate (sequential A-optimal design: it balances the signs
        and gives flatter directions more points)."""
        c = self._to_unit(self.estimate_)
        if self._on_face(c):  # a design around a minimiser on the box's edge is half outside it
            return None
        H = self.model_.mean_hessian(c)
        values, vectors = np.linalg.eigh(H)
        if values[0] <= 0:
            return None
        noise = self.model_.noise_std
        slope = self.model_.bound_and_gradient(c, 0.0)[1]
        radii = np.array([self._valid_radius(c, lam, v, slope, noise) for lam, v in zip(values, vectors.T)])
        candidates = np.clip([c + sign * r * v for r, v in zip(radii, vectors.T) for sign in (1.0, -1.0)], 0, 1)
        U = np.asarray(recent(self.U_, self.window))
        near = U[np.linalg.norm(U - c, axis=1) <= 2.0 * radii.max()]
        G = np.column_stack([np.ones(len(near)), -(near - c) @ H])
        F = G.T @ G
        F += 1e-9 * max(np.trace(F), 1.0) * np.eye(len(F))
        scores = []
        for x in candidates:
            g = np.r_[1.0, -H @ (x - c)]
            scores.append(np.trace(np.linalg.inv(F + np.outer(g, g))[1:, 1:]))
        return candidates[int(np.argmin(scores))]

    def _valid_radius(self, c, lam: float, v, slope, noise: float) -> float:
        """How far from c along +-v (unit cube) the posterior mean stays within ``noise`` of its
        quadratic model f(c) + slope.(r v) + lam r^2 / 2, up to ``DESIGN_RADIUS_MAX`` and the box;
        at least where the bowl rises by ``DESIGN_SIGNAL`` noise levels."""
        radii = np.linspace(DESIGN_RADIUS_MAX / RADIUS_STEPS, DESIGN_RADIUS_MAX, RADIUS_STEPS)
        centre = self.model_.mean(c)[0]
        valid = DESIGN_RADIUS_MAX
        for sign in (1.0, -1.0):
            points = c + sign * radii[:, None] * v
            inside = np.all((points >= 0) & (points <= 1), axis=1)
            model = centre + sign * radii * float(slope @ v) + 0.5 * lam * radii**2
            ok = inside & (np.abs(self.model_.mean(points) - model) <= noise)
            first_bad = int(np.argmin(ok)) if not ok.all() else RADIUS_STEPS
            valid = min(valid, radii[first_bad - 1] if first_bad > 0 else 0.0)
        informative = np.sqrt(2.0 * DESIGN_SIGNAL * noise / lam)
        return float(min(max(valid, informative), DESIGN_RADIUS_MAX))

    def _minimiser_draws(self, rng: np.random.Generator, n_samples: int, n_points: int) -> np.ndarray:
        """Minimisers (n_samples, d), unit cube, of joint posterior draws of the cost on n_points
        points: a Gaussian cloud around the estimate, rescaled in a second pass to 3x the spread
        of the first pass's minimisers, plus uniform points of the box."""
        centre, d = self._to_unit(self.estimate_), self._low.size
        spread = np.full(d, 0.1)
        for _ in range(2):
            cloud = centre + spread * rng.standard_normal((n_points * 3 // 4, d))
            points = np.clip(np.vstack([centre, cloud, rng.uniform(0, 1, (n_points - len(cloud) - 1, d))]), 0, 1)
            minimisers = points[np.argmin(self.model_.sample(points, n_samples, rng), axis=1)]
            spread = np.maximum(3.0 * minimisers.std(axis=0), 1e-9)
        return minimisers

    def _ask(self) -> np.ndarray:
        k = len(self.U_)
        if k < len(self.design_):
            return self.design_[k]
        if self.safe_ is not None:
            with one_blas_thread():
                return self._safe_ask()
        with one_blas_thread():
            if self.acquisition == "thompson":
                return self._to_box(self._minimiser_draws(self.rng_, THOMPSON_DRAWS, THOMPSON_POINTS)[0])
            if self.acquisition == "auto" and self._noise_is_material():
                point = self._design_point()
                if point is not None:
                    return self._to_box(point)
            x = self._minimise(self.kappa)
            if self._repeats_face_point(x):
                return self._to_box(self._minimiser_draws(self.rng_, THOMPSON_DRAWS, THOMPSON_POINTS)[0])
            return x

    def _tell(self, action: np.ndarray, reward: float) -> None:
        self.U_.append(self._to_unit(action))
        self.y_.append(float(compress(-reward)))  # huge costs (e.g. -1e200) would overflow the fit
        if self.safe_ is not None:
            self._safety_record(action, -float(reward))
            self._safe_candidates_update()
        if len(self.U_) >= 2:
            with one_blas_thread():
                self._fit()
                self.noise_fits_.append(self.model_.hyper_.noise_variance)
                if self.safe_ is not None:
                    x = self._safe_minimise(-float(self.kappa_estimate))
                else:
                    x = self._minimise(-float(self.kappa_estimate))
                if not self._fit_has_failed():
                    self.estimate_ = self._credible(x)
        else:
            self.estimate_ = action.copy()

    # -- under safety ------------------------------------------------------------------------------
    def _safe_candidates_update(self) -> None:
        """The candidates of this trial (box units) and which are safe: the fixed set, plus for
        d >= 3 a cloud around the estimate."""
        C = self.safe_fixed_
        d = self._low.size
        if d not in SAFE_GRID:
            centres = [self._to_unit(self.estimate_), self.U_[-1] if self.U_ else self._to_unit(self.design_[0])]
            cloud = np.vstack([c + SAFE_CLOUD_STD * self.rng_.standard_normal((SAFE_CLOUD // 2, d)) for c in centres])
            C = np.vstack([C, self._to_box(np.clip(cloud, 0.0, 1.0))])
        self.safe_candidates_ = C
        self.safe_now_ = self._safe_mask(C)
        self.safe_sizes_.append(int(self.safe_now_[: len(self.safe_fixed_)].sum()))

    def _safe_minimise(self, kappa: float) -> np.ndarray:
        """The minimiser of mu - kappa sigma over the safe candidates, refined by L-BFGS-B from
        there and kept if the refined point is safe too (box units)."""
        C, safe = self.safe_candidates_, self.safe_now_
        idx = np.flatnonzero(safe)
        U = self._to_unit(C[idx])
        values = self.model_.mean(U) - (kappa * self.model_.std(U) if kappa != 0 else 0.0)
        u0 = U[int(np.argmin(values))]
        res = minimize(self.model_.bound_and_gradient, u0, args=(kappa,), jac=True, method="L-BFGS-B",
                       bounds=[(0.0, 1.0)] * self._low.size)
        x = self._to_box(u0)
        if res.fun < float(np.min(values)):
            refined = self._to_box(np.clip(res.x, 0.0, 1.0))
            if self._safe_mask(refined[None, :])[0]:
                x = refined
        return x

    def _safe_expander(self) -> np.ndarray | None:
        """A safe candidate that would make an unsafe one safe (``SafeSet.expanders``), testing
        at most ``SAFE_EXPANDER_CHECKS`` safe candidates, the widest signal posterior first."""
        C, safe = self.safe_candidates_, self.safe_now_
        idx, outside = np.flatnonzero(safe), np.flatnonzero(~safe)
        if len(outside) == 0:
            return None
        width = self.safe_.relative_std(C[idx])
        order = idx[np.argsort(-width, kind="stable")][:SAFE_EXPANDER_CHECKS]
        found = self.safe_.expanders(C[order], C[outside], first_only=True)
        return C[order[int(np.argmax(found))]] if found.any() else None

    def _safe_ask(self) -> np.ndarray:
        if self.model_ is None:  # one observation: no model of J yet, grow the safe set
            x = self._safe_expander()
            return self.design_[0] if x is None else x
        x = self._safe_minimise(float(self.kappa))
        sizes, unsafe = self.safe_sizes_, self.safe_candidates_[~self.safe_now_]
        stalled = len(sizes) > SAFE_STALL and sizes[-1] <= sizes[-1 - SAFE_STALL]
        width = self._high - self._low
        interior = len(unsafe) > 0 and np.min(np.max(np.abs(unsafe - x) / width, axis=1)) > SAFE_INTERIOR
        if stalled and interior:
            expander = self._safe_expander()
            if expander is not None:
                return expander
        return x

    def _estimate(self) -> np.ndarray:
        return self.estimate_

    def credible_region(self, level: float = 0.9, n_samples: int = 500, n_points: int = 600,
                        random_state: int | None = None) -> CredibleRegion:
        """How sure the estimate is: the posterior distribution of the cost's minimiser.

        Draws ``n_samples`` (2 to ``MAX_REGION_SAMPLES``) functions jointly from the posterior of
        the latent cost on ``n_points`` (2 to ``MAX_REGION_POINTS``) points (a Gaussian cloud
        around the estimate, scaled in a second pass to the spread of the first pass's
        minimisers, plus uniform points of the box) and takes each draw's minimiser. Before two
        observations there is no model: a ``RuntimeError``. ``random_state`` seeds the draws
        (default: from ``seed`` and the number of trials told), so calling this does not change
        what the learner asks next.
        """
        level = check_real("level", level, 0.0, 1.0, low_open=True, high_open=True)
        check_int("n_samples", n_samples, 2, MAX_REGION_SAMPLES)
        check_int("n_points", n_points, 2, MAX_REGION_POINTS)
        self._ensure_setup()
        if self.model_ is None:
            raise RuntimeError("credible_region needs a fitted model: tell at least two trials first")
        if random_state is None:
            random_state = [0 if self.seed is None else int(self.seed), self.n_told_]
        with one_blas_thread():
            minimisers = self._minimiser_draws(np.random.default_rng(random_state), int(n_samples), int(n_points))
        samples = self._to_box(minimisers)
        tail = (1 - level) / 2
        mean, cov = samples.mean(axis=0), np.atleast_2d(np.cov(samples.T))
        centred = samples - mean
        distances = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", centred, np.linalg.pinv(cov), centred), 0))
        return CredibleRegion(level=float(level), samples=samples, lower=np.quantile(samples, tail, axis=0),
                              upper=np.quantile(samples, 1 - tail, axis=0), centre=mean, scale=cov,
                              radius=float(np.quantile(distances, level)))
