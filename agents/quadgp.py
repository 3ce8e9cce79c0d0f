"""The project's recommended sample-efficient learner: Bayesian optimisation with a quadratic prior.

For small estimation errors the ISS error dynamics are linear in ``E - E_hat``, so the cost is
close to a quadratic bowl around the true parameters (on the two-link arm and the actuator, over
the whole box, within 0.6 to 1.4 times its quadratic model at the truth). So the surrogate
(``agents.surrogate.QuadraticGP``) is a Gaussian process whose prior holds every quadratic plus a
squared-exponential term for the rest, with a fitted noise level. ``QuadGP`` runs four stages,
each with its thresholds in ``Rules``:

1. design: the box centre plus a scrambled Latin hypercube, 2d + 1 points;
2. fit: the hyperparameters by the marginal likelihood times a weak prior (``QUADRATIC_PRIOR``);
3. query: mirrored pairs of the points whose costs would say most about where the minimiser is
   (``locate_scores``), within the region where the model's quadratic holds to the noise level,
   and the estimate itself while the model is unsure of the cost there;
4. estimate: the posterior mean's minimiser within a trust region around the best observation.

It only ever sees actions and costs. ``credible_region`` reports how sure the estimate is.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
from scipy.optimize import minimize

from .base import Agent, check_int, check_point, check_real
from .forgetting import check_window, recent
from .rewards import compress
from .safety import SafetyOption
from .surrogate import LENGTH_SCALE_BOUNDS, NOISE_BOUNDS, QuadraticGP, UnitBox, one_blas_thread

THOMPSON_DRAWS, THOMPSON_POINTS = 64, 300
"""Posterior draws and points behind one Thompson-sampling query."""
MAX_INIT = 10_000
"""The largest initial design (``n_init``): it is drawn, and held, up front."""
MAX_STARTS = 100
"""The most ``n_starts`` and ``gp_restarts``: each is a local optimisation in every trial."""
MAX_REGION_SAMPLES = 10_000
"""The most posterior draws of ``credible_region`` (``n_samples``)."""
MAX_REGION_POINTS = 4_000
"""The most points of ``credible_region``'s draws (``n_points``): each draw needs their (n, n)
covariance's Cholesky factor."""
MAX_CANDIDATES = 100_000
"""The most candidates of one query (``Rules.locate_candidates``)."""
ACQUISITIONS = ("auto", "lcb", "thompson")
RADIUS_STEPS = 24
"""Radii tried, up to ``Rules.region_max``, for where the model's quadratic holds."""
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
class Rules:
    """QuadGP's stages and their thresholds, in one place (lengths in box widths).

    Each rule is backed by an ablation on the learner suite (``benchmarks/learner_suite.py``,
    learners ``best-no-<rule>``, ``Rules.without``): its page gives what switching it off costs.

    Attributes:
        init_per_parameter: design: the initial design has ``init_per_parameter * d + 1`` points
            (the box centre and a scrambled Latin hypercube; ``n_init`` overrides it).
        hyperprior: fit: maximise the marginal likelihood times ``QUADRATIC_PRIOR`` (False: the
            likelihood alone, whose optima with few observations call every cost noise or
            interpolate each point as a bump).
        restart_growth: fit: random restarts of the hyperparameters each time the data has grown
            by this factor (``gp_restarts`` of them); in between the fit starts from the last one.
        fit_every_trial_until: fit: up to this many observations the hyperparameters are fitted
            after every trial (each fit O(n^3)); beyond, only on the ``restart_growth`` schedule,
            the trials in between appended to the posterior with the hyperparameters kept
            (``GaussianProcess.append``, O(n^2)); should the kernel matrix then not factorise, the
            hyperparameters are fitted after all. Not with a ``window``. A fit that starts from the
            previous optimum and ends where the kernel matrix does not factorise (seen with a
            window, once the data has moved) is done again from the prior's defaults, with restarts.
        locate: query (``acquisition="auto"``): the candidate whose cost would most lower the
            posterior variance of the minimiser (``locate_scores``); False: the minimiser of the
            lower confidence bound mu - kappa sigma over the box.
        locate_candidates: query: candidates scored per trial, half uniform in the query region,
            half a Gaussian cloud around the estimate (a quarter of the region's width).
        region_max: query: the query region is the cube around the estimate within which the
            posterior mean stays within the fitted noise level of its own quadratic model there
            (``QuadGP._region_radius``), at most this far (per coordinate). None: the whole box.
        region_signal: query: ... and at least where that quadratic rises by this many noise
            standard deviations along its flattest axis (closer points say little under noise).
        mirror: query: every other query is the mirror image, through the estimate, of the one
            before (when inside the box): pairs of opposite points cancel the cost's odd terms
            (beyond the quadratic) in the estimate's bias.
        centre: query: before a new pair, the estimate itself is queried while the posterior
            standard deviation of the cost there exceeds the fitted noise level: the design's
            centre point, which tests the model where it matters (a minimiser that an observation
            would contradict does not stay the estimate for long).
        trust_radius: estimate: the posterior mean is minimised over the box within this
            distance (per coordinate) of the observation with the lowest posterior mean: a
            minimiser extrapolated far from every trial is no estimate to hand to a plant. None:
            the whole box.
    """

    init_per_parameter: int = 2
    hyperprior: bool = True
    restart_growth: float = 1.25
    fit_every_trial_until: int = 100
    locate: bool = True
    locate_candidates: int = 1000
    region_max: float | None = 0.25
    region_signal: float = 4.0
    mirror: bool = True
    centre: bool = True
    trust_radius: float | None = 0.25

    def check(self) -> "Rules":
        """Validate the fields (``ValueError`` naming the one that is wrong); returns ``self``."""
        check_int("rules.init_per_parameter", self.init_per_parameter, 0, MAX_INIT)
        check_real("rules.restart_growth", self.restart_growth, 1.0, 1e6, low_open=True)
        check_int("rules.fit_every_trial_until", self.fit_every_trial_until, 2)
        check_int("rules.locate_candidates", self.locate_candidates, 2, MAX_CANDIDATES)
        check_real("rules.region_signal", self.region_signal, 0.0, 1e6)
        for name in ("hyperprior", "locate", "mirror", "centre"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"rules.{name} must be True or False, got {getattr(self, name)!r:.100}")
        for name in ("region_max", "trust_radius"):
            if getattr(self, name) is not None:
                check_real(f"rules.{name}", getattr(self, name), 0.0, 1.0, low_open=True)
        return self

    def without(self, name: str) -> "Rules":
        """These rules with the rule ``name`` (one of ``ABLATIONS``) switched off."""
        if name not in ABLATIONS:
            raise ValueError(f"rule must be one of {', '.join(ABLATIONS)}, got {name!r}")
        return replace(self, **{name: ABLATIONS[name]})


ABLATIONS = {"hyperprior": False, "locate": False, "region_max": None, "mirror": False, "centre": False,
             "trust_radius": None}
"""Each rule that can be switched off, and its value when off (``Rules.without``)."""
RULE_NAMES = tuple(f.name for f in fields(Rules))


def locate_scores(model: QuadraticGP, u, candidates: np.ndarray) -> np.ndarray:
    """How much a cost observed at each candidate (m, d, unit cube) would say about the minimiser
    of the posterior mean at u (d,): ``|H^-1 c(x)|^2 / (var f(x) + sigma_n^2)`` (m,).

    Near u the minimiser moves by ``-H^-1 g`` when the gradient of f at u is g (H the posterior
    mean's Hessian there), so its posterior covariance is about ``H^-1 Cov(g) H^-1``; an
    observation y at x lowers Cov(g) by ``c c^T / (var f(x) + sigma_n^2)`` with ``c = Cov(g,
    f(x))``, hence the trace of the minimiser's covariance by the score (the one-step optimal
    design for the minimiser's position). H's eigenvalues are floored at 1e-6 of the largest
    (where u is no minimum of the mean, e.g. on a face of the box, the flat directions count
    most); with no positive eigenvalue H is the identity. Under noise the score balances the
    signal of distant points against the quadratic's validity (the squared-exponential term's
    variance grows with distance); without noise an observed point scores about zero.
    """
    H = model.mean_hessian(u) / model.y_scale_
    values, vectors = np.linalg.eigh(H)
    if values[-1] <= 0:
        values = np.ones_like(values)
    values = np.maximum(values, 1e-6 * values[-1])
    c, var = model.gradient_covariance(u, candidates, return_var=True)
    c = c @ (vectors / values) @ vectors.T  # (m, d): H^-1 c(x)
    return np.sum(c**2, axis=1) / (var + model.noise_variance)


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
        seed: seeds the initial design, the hyperparameter restarts, the candidates and the
            random starts of the inner minimisations.
        n_init: size of the initial design, 2 to ``MAX_INIT``; default 2d + 1 (5 at d = 2, 19 at
            d = 9; ``Rules.init_per_parameter``): the box centre plus a scrambled Latin hypercube.
            The quadratic prior lets the model start before a quadratic's (d + 1)(d + 2) / 2 points.
        kappa: weight of the posterior standard deviation in the lower confidence bound
            mu - kappa sigma of ``acquisition="lcb"`` and of the queries under ``safety``.
        n_starts: L-BFGS-B starts for each inner minimisation (best observed point, current
            estimate, the rest uniform in their region), 1 to ``MAX_STARTS``.
        gp_restarts: random restarts of the hyperparameter fit on its schedule
            (``Rules.restart_growth``), besides the start from the previous fit, 0 to ``MAX_STARTS``.
        length_scale_bounds: bounds of the fitted length scales, in units of the box width.
        noise_bounds: bounds of the fitted noise variance, relative to the costs' variance.
        kappa_estimate: the estimate minimises mu + kappa_estimate sigma; 0 (default): the
            posterior mean.
        acquisition: ``"auto"`` (default): the candidate that says most about the minimiser's
            position (``Rules.locate``, ``locate_scores``). ``"lcb"``: the minimiser of the lower
            confidence bound mu - kappa sigma over the box. ``"thompson"``: the minimiser of one
            posterior draw of the cost (Thompson sampling).
        window: forgetting for a drifting truth: None (default, keep every observation) or
            the number of most recent observations the model is fitted on (a sliding window;
            the best point seen is taken from the window too).
        x0: the first query, box units (default the box centre, the design's first point).
        rules: the stages' thresholds, a ``Rules`` (default ``Rules()``).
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
            safe candidates the same way. ``acquisition`` and the trust region are not used under
            safety. ``info_keys`` is ``(safety.key,)`` (empty for key ``"J"``): ``agents.run``
            hands ``observe`` the signal before each ``tell``.
        safety_model: None (the ``SafeSet`` defaults: length scale 0.2 in normalised
            coordinates, the box mapped to [-1, 1] per parameter; signal std ``|limit|``; noise
            std a hundredth of that) or a dict of ``SafeSet`` keyword arguments (``length_scale``,
            ``signal_std``, ``noise_std`` in the signal's units, ``fit_hyperparameters``,
            ``beta``). Only used with ``safety``.

    The ``estimate`` is the minimiser of the posterior mean over the box within
    ``Rules.trust_radius`` of the observation with the lowest posterior mean (before any data:
    the box centre). Costs beyond 1e6 in magnitude are modelled through
    ``agents.rewards.compress`` (logarithmic beyond 1e6, order-preserving), so that any finite
    cost keeps the fit finite.
    Learned state: ``model_`` (the fitted ``QuadraticGP``), ``U_``/``y_`` (observations, unit
    cube), ``design_``, ``estimate_``, ``noise_fits_`` (the fitted noise variance after each
    trial), ``rules_``; with ``safety`` also ``safe_`` (the ``SafeSet``), ``signals_``,
    ``violations_`` (trials told whose signal exceeded the limit) and ``safe_candidates_`` (box
    units). Invalid arguments raise ``ValueError`` naming them.
    """

    def __init__(self, action_space, seed: int | None = None, n_init: int | None = None, kappa: float = 1.5,
                 n_starts: int = 5, gp_restarts: int = 1, length_scale_bounds=LENGTH_SCALE_BOUNDS,
                 noise_bounds=NOISE_BOUNDS, kappa_estimate: float = 0.0, acquisition: str = "auto",
                 window: int | None = None, x0=None, rules: Rules | None = None, safety=None,
                 safety_model=None):
        super().__init__(action_space, seed)
        self.x0, self.safety, self.safety_model = x0, safety, safety_model
        self.window, self.rules = window, rules
        self.acquisition = acquisition
        self.kappa_estimate = kappa_estimate
        self.n_init, self.kappa, self.n_starts = n_init, kappa, n_starts
        self.gp_restarts, self.length_scale_bounds, self.noise_bounds = gp_restarts, length_scale_bounds, noise_bounds

    def _setup(self) -> None:
        from scipy.stats import qmc

        if self.rules is not None and not isinstance(self.rules, Rules):
            raise ValueError(f"rules must be None or an agents.quadgp.Rules, got {self.rules!r:.100}")
        self.rules_ = (Rules() if self.rules is None else self.rules).check()
        d = self._low.size
        n_init = (self.rules_.init_per_parameter * d + 1 if self.n_init is None
                  else check_int("n_init", self.n_init, 2, MAX_INIT))
        n_init = max(n_init, 2)  # a GP needs 2
        for name in ("kappa", "kappa_estimate"):
            check_real(name, getattr(self, name), 0.0)
        check_int("n_starts", self.n_starts, 1, MAX_STARTS)
        check_int("gp_restarts", self.gp_restarts, 0, MAX_STARTS)
        if self.acquisition not in ACQUISITIONS:
            raise ValueError(f"acquisition must be one of {', '.join(map(repr, ACQUISITIONS))}, "
                             f"got {self.acquisition!r}")
        check_window(self.window)
        self.box_ = UnitBox(self._low, self._high)
        design = [np.full(d, 0.5)]
        if n_init > 1:
            design.extend(qmc.LatinHypercube(d, seed=self.rng_).random(n_init - 1))
        self.design_ = [self._to_box(u) for u in design]
        self.U_, self.y_ = [], []
        self.model_ = self.mirror_ = None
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

    def _to_unit(self, x):
        return self.box_.to_unit(x)

    def _to_box(self, u):
        return self.box_.to_box(u)

    def _data(self) -> tuple[np.ndarray, np.ndarray]:
        """The observations the model is fitted on (the window's, with one): unit cube, costs."""
        return np.asarray(recent(self.U_, self.window)), np.asarray(recent(self.y_, self.window))

    # -- stage 2: fit -------------------------------------------------------------------------------
    def _fit(self) -> None:
        rules, n = self.rules_, len(self.U_)
        # Random restarts of the hyperparameter fit when the data has grown by restart_growth since
        # the last ones (a geometric schedule); in between the fit starts from the previous optimum only.
        restart = self.model_ is None or n >= rules.restart_growth * self.restarted_at_
        if not restart and n > rules.fit_every_trial_until and self.window is None:
            try:
                self.model_.append(self.U_[-1], self.y_[-1])
                return
            except np.linalg.LinAlgError:  # no factor with these hyperparameters: fit them (its noise fallback)
                pass
        if restart:
            self.restarted_at_ = n
        U, y, seed = *self._data(), int(self.rng_.integers(2**31))
        try:
            self.model_ = self._new_model().fit(U, y, seed, previous=self.model_,
                                                restarts=int(self.gp_restarts) if restart else 0)
        except np.linalg.LinAlgError:  # the previous optimum fits no longer (a window's data): start afresh
            self.model_ = self._new_model().fit(U, y, seed, previous=None, restarts=int(self.gp_restarts))

    def _new_model(self) -> QuadraticGP:
        return QuadraticGP(self.length_scale_bounds, self.noise_bounds, prior=self.rules_.hyperprior)

    # -- inner minimisations ------------------------------------------------------------------------
    def _minimise(self, kappa: float, low=None, high=None) -> np.ndarray:
        """argmin of mu - kappa sigma over [low, high] (unit cube, default the box), L-BFGS-B from
        the best observation, the estimate and uniform starts (box units)."""
        d = self._low.size
        low = np.zeros(d) if low is None else low
        high = np.ones(d) if high is None else high
        U, y = self._data()
        starts = [U[int(np.argmin(y))], self._to_unit(self.estimate_)]
        starts += list(self.rng_.uniform(low, high, (max(0, int(self.n_starts) - 2), d)))
        best_u, best_f = None, np.inf
        for u0 in starts:
            res = minimize(self.model_.bound_and_gradient, np.clip(u0, low, high), args=(kappa,), jac=True,
                           method="L-BFGS-B", bounds=list(zip(low, high)))
            if res.fun < best_f:
                best_u, best_f = res.x, res.fun
        return self._to_box(best_u)

    # -- stage 3: query -----------------------------------------------------------------------------
    def _locate(self) -> np.ndarray:
        """The candidate (unit cube) with the highest ``locate_scores`` for the estimate, within
        the query region (``Rules.region_max``)."""
        rules, d = self.rules_, self._low.size
        u = self._to_unit(self.estimate_)
        low, high, spread = np.zeros(d), np.ones(d), 0.25
        if rules.region_max is not None:
            r = self._region_radius(u)
            low, high, spread = np.clip(u - r, 0.0, 1.0), np.clip(u + r, 0.0, 1.0), r / 2
        half = rules.locate_candidates // 2
        cloud = u + spread * self.rng_.standard_normal((rules.locate_candidates - half, d))
        candidates = np.vstack([self.rng_.uniform(low, high, (half, d)), np.clip(cloud, low, high)])
        return candidates[int(np.argmax(locate_scores(self.model_, u, candidates)))]

    def _region_radius(self, c: np.ndarray) -> float:
        """The query region's radius around c (unit cube): how far along the Hessian's
        eigenvectors (both signs) the posterior mean stays within the fitted noise level of its
        quadratic model at c (``RADIUS_STEPS`` radii up to ``Rules.region_max``), at least where
        that quadratic rises by ``Rules.region_signal`` noise levels along its flattest axis."""
        rules, model = self.rules_, self.model_
        H = model.mean_hessian(c)
        values, vectors = np.linalg.eigh(H)
        noise = max(model.noise_std, 1e-12 * model.y_scale_)
        slope = model.bound_and_gradient(c, 0.0)[1]
        radii = np.linspace(rules.region_max / RADIUS_STEPS, rules.region_max, RADIUS_STEPS)
        centre = model.mean(c[None])[0]
        valid = rules.region_max
        for v in vectors.T:
            for sign in (1.0, -1.0):
                step = np.clip(c + sign * radii[:, None] * v, 0.0, 1.0) - c
                quadratic = centre + step @ slope + 0.5 * np.einsum("ij,jk,ik->i", step, H, step)
                ok = np.abs(model.mean(c + step) - quadratic) <= noise
                first_bad = int(np.argmin(ok)) if not ok.all() else RADIUS_STEPS
                valid = min(valid, radii[first_bad - 1] if first_bad > 0 else 0.0)
        flattest = max(values[0], 1e-3 * max(values[-1], 1e-300))
        informative = np.sqrt(2.0 * rules.region_signal * noise / flattest)
        return float(min(max(valid, informative, rules.region_max / RADIUS_STEPS), rules.region_max))

    # -- stage 4: estimate --------------------------------------------------------------------------
    def _trusted_minimiser(self) -> np.ndarray:
        """argmin of mu + kappa_estimate sigma within ``Rules.trust_radius`` (per coordinate) of
        the observation with the lowest posterior mean (box units)."""
        radius = self.rules_.trust_radius
        if radius is None:
            return self._minimise(-float(self.kappa_estimate))
        U, _ = self._data()
        centre = U[int(np.argmin(self.model_.mean(U)))]
        return self._minimise(-float(self.kappa_estimate), np.clip(centre - radius, 0.0, 1.0),
                              np.clip(centre + radius, 0.0, 1.0))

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
        if k < len(self.design_):  # stage 1: the initial design
            return self.design_[k]
        with one_blas_thread():
            if self.safe_ is not None:
                return self._safe_ask()
            if self.acquisition == "thompson":
                return self._to_box(self._minimiser_draws(self.rng_, THOMPSON_DRAWS, THOMPSON_POINTS)[0])
            if self.acquisition == "auto" and self.rules_.locate:
                if self.mirror_ is not None:  # the second of a pair
                    u, self.mirror_ = self.mirror_, None
                    return self._to_box(u)
                c = self._to_unit(self.estimate_)
                if self.rules_.centre and self.model_.std(c[None])[0] > self.model_.noise_std:
                    return self.estimate_
                u = self._locate()
                mirror = 2.0 * self._to_unit(self.estimate_) - u
                if self.rules_.mirror and np.all((mirror >= 0.0) & (mirror <= 1.0)):
                    self.mirror_ = mirror
                return self._to_box(u)
            return self._minimise(self.kappa)

    def _tell(self, action: np.ndarray, reward: float) -> None:
        self.U_.append(self._to_unit(action))
        self.y_.append(float(compress(-reward)))  # huge costs (e.g. -1e200) would overflow the fit
        if self.safe_ is not None:
            self._safety_record(action, -float(reward))
            self._safe_candidates_update()
        if len(self.U_) >= 2:
            with one_blas_thread():
                self._fit()
                self.noise_fits_.append(self.model_.noise_variance)
                if self.safe_ is not None:
                    self.estimate_ = self._safe_minimise(-float(self.kappa_estimate))
                else:
                    self.estimate_ = self._trusted_minimiser()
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
