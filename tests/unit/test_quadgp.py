"""QuadGP (the recommended learner) on synthetic problems whose minimiser is known.

Each test can fail: an interpolating GP (no noise model) misses the noise bound, an estimate that
jumps away from a pinned-down minimiser fails the stability case, a model that needs a full
quadratic's worth of points before learning misses the d = 9 budget, and intervals that ignore
the posterior's spread miss the coverage rate.
"""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

import agents


def run(f, d: int, n: int, seed: int, **kwargs) -> tuple[agents.QuadGP, np.ndarray]:
    """Drive QuadGP for n evaluations of the cost f(x, rng); its estimates after each (n, d)."""
    learner = agents.QuadGP(spaces.Box(-1.0, 1.0, (d,), np.float64), seed=seed, **kwargs)
    rng = np.random.default_rng(10_000 + seed)
    estimates = []
    for _ in range(n):
        x = learner.ask()
        learner.tell(x, -f(x, rng))
        estimates.append(learner.estimate)
    return learner, np.array(estimates)


X_STAR = np.array([0.3, -0.5])
HESSIAN = np.diag([2.0, 0.5])


def noisy_bowl(sigma: float):
    return lambda x, rng: 0.5 * (x - X_STAR) @ HESSIAN @ (x - X_STAR) + 0.1 + sigma * rng.standard_normal()


@pytest.mark.slow
def test_noisy_quadratic_estimate_error_is_within_the_noise_bound():
    # The minimiser of a quadratic fitted to N noisy costs with design spread s (standard
    # deviation of the points per coordinate) is off by about sigma / (lambda_min s sqrt(N)) per
    # coordinate (the gradient's error, mapped through the inverse Hessian). The bound allows 4x
    # that with s = 1/4 of the box's half-width; an interpolating fit (which models the noise as
    # structure) lands several times beyond it.
    sigma, n = 0.01, 40
    bound = 4 * sigma / (HESSIAN.diagonal().min() * 0.25 * np.sqrt(n))
    errors = [np.linalg.norm(run(noisy_bowl(sigma), 2, n, seed)[1][-1] - X_STAR) for seed in range(3)]
    assert max(errors) < bound, (errors, bound)


@pytest.mark.slow
def test_the_estimate_stays_once_the_minimiser_is_pinned_down():
    # A noiseless, non-quadratic bowl: once the estimate is within 1e-4 of the minimiser, it must
    # stay within 1e-3 of it on every later trial.
    def bowl(x, rng):
        r = x - X_STAR
        return float(np.log1p(r @ HESSIAN @ r) + 0.3 * np.sum(r**4))

    checked = 0
    for seed in range(2):
        _, estimates = run(bowl, 2, 40, seed)
        errors = np.linalg.norm(estimates - X_STAR, axis=1)
        pinned = np.flatnonzero(errors <= 1e-4)
        assert pinned.size, f"seed {seed}: never within 1e-4 of the minimiser in 40 trials (best {errors.min():.1e})"
        assert errors[pinned[0]:].max() <= 1e-3, (seed, pinned[0], errors[pinned[0]:].max())
        checked += errors.size - pinned[0]
    assert checked > 10


@pytest.mark.slow
def test_a_nine_parameter_bowl_is_solved_within_eighty_trials():
    # 55 coefficients in a full quadratic at d = 9: the model must learn from fewer (design: 19).
    rng = np.random.default_rng(0)
    A = rng.normal(size=(9, 9)) / 3
    H, x_star = A @ A.T + 0.3 * np.eye(9), rng.uniform(-0.6, 0.6, 9)

    def bowl(x, _):
        r = x - x_star
        return 0.5 * r @ H @ r + 0.05 * np.sum(r**4)

    # Measured: 1.2e-2 after 60 trials and 7.0e-4 after 80; without the centre points
    # (Rules.centre: the estimate queried while the model is unsure of the cost there) 3.2e-2 and
    # 2.2e-3.
    _, estimates = run(bowl, 9, 80, seed=0)
    errors = np.linalg.norm(estimates - x_star, axis=1)
    assert errors[59] < 2e-2 and errors[79] < 1.5e-3, (errors[59], errors[79])


def test_same_seed_same_run_other_seed_other_run():
    first, e1 = run(noisy_bowl(0.01), 2, 10, seed=3)
    again, e2 = run(noisy_bowl(0.01), 2, 10, seed=3)
    other, e3 = run(noisy_bowl(0.01), 2, 10, seed=4)
    np.testing.assert_array_equal(e1, e2)
    np.testing.assert_array_equal(first.credible_region().samples, again.credible_region().samples)
    assert not np.array_equal(e1, e3)


def test_credible_region_does_not_change_what_the_learner_asks_next():
    with_region, _ = run(noisy_bowl(0.01), 2, 8, seed=1)
    without, _ = run(noisy_bowl(0.01), 2, 8, seed=1)
    with_region.credible_region()
    np.testing.assert_array_equal(with_region.ask(), without.ask())


@pytest.mark.slow
def test_credible_regions_cover_the_truth_at_their_nominal_rate():
    # Repeated noisy runs (truth known): the 90 % regions must hold it in about 90 % of runs.
    # 16 runs: a calibrated region misses the lower limit 0.65 with probability < 1 %.
    joint, coords, widths = [], [], []
    for seed in range(16):
        learner, _ = run(noisy_bowl(0.02), 2, 20, seed)
        region = learner.credible_region(level=0.9)
        joint.append(region.contains(X_STAR))
        coords.append(region.covers(X_STAR))
        widths.append(region.upper - region.lower)
    assert np.mean(joint) >= 0.65, np.mean(joint)
    assert np.mean(coords) >= 0.65, np.mean(coords, axis=0)
    assert np.median(widths) < 0.5  # and not by covering the whole box (width 2)


@pytest.mark.parametrize("bad", [0, 1, 1.5, -0.1, "0.9", None, float("nan")])
def test_credible_region_refuses_a_level_outside_zero_one(bad):
    learner, _ = run(noisy_bowl(0.0), 2, 3, seed=0)
    with pytest.raises(ValueError, match="level"):
        learner.credible_region(level=bad)


@pytest.mark.parametrize("name, bad", [("n_samples", 1), ("n_samples", 10_001), ("n_samples", 2.5),
                                       ("n_points", 1), ("n_points", 4_001), ("n_points", None)])
def test_credible_region_refuses_draws_beyond_its_bounds_naming_them(name, bad):
    learner, _ = run(noisy_bowl(0.0), 2, 3, seed=0)
    with pytest.raises(ValueError, match=name):
        learner.credible_region(**{name: bad})


def test_credible_region_before_a_model_says_so():
    learner = agents.QuadGP(spaces.Box(-1.0, 1.0, (2,), np.float64), seed=0)
    with pytest.raises(RuntimeError, match="at least two trials"):
        learner.credible_region()


def test_marginal_likelihood_matches_scikit_learn_and_its_gradient_matches_finite_differences():
    from scipy.optimize import approx_fprime
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, DotProduct, Exponentiation, WhiteKernel

    from agents.surrogate import QuadraticGP

    rng = np.random.default_rng(5)
    C, y = rng.uniform(-0.5, 0.5, (12, 3)), rng.normal(size=12)
    a2, ell, b2, s0, noise = 0.7, np.array([0.3, 0.8, 2.0]), 3.0, 0.4, 1e-3
    theta = np.log(np.r_[a2, ell, b2, s0, noise])
    kernel = (ConstantKernel(a2) * RBF(ell) + ConstantKernel(b2) * Exponentiation(DotProduct(s0), 2)
              + WhiteKernel(noise))
    reference = GaussianProcessRegressor(kernel, alpha=0.0, optimizer=None).fit(C, y).log_marginal_likelihood_value_
    model = QuadraticGP(prior=False)
    model._start(3, None)
    value, grad = model.negative_log_likelihood(theta, C + 0.5, y)  # the model's points: the unit cube
    assert value == pytest.approx(-reference, rel=1e-10)
    numeric = approx_fprime(theta, lambda t: model.negative_log_likelihood(t, C + 0.5, y)[0], 1e-7)
    np.testing.assert_allclose(grad, numeric, rtol=1e-4, atol=1e-6)


def sklearn_reference(model, U: np.ndarray, y: np.ndarray):
    """scikit-learn's GP with ``model``'s fitted hyperparameters (its kernel written out: an RBF plus
    a squared linear term, on inputs centred at 0.5, costs normalised), fitted to (U, y)."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, DotProduct, Exponentiation

    h = model.hyper_
    kernel = (ConstantKernel(h.rbf_variance) * RBF(h.length_scale)
              + ConstantKernel(h.poly_variance) * Exponentiation(DotProduct(h.poly_offset), 2))
    return GaussianProcessRegressor(kernel, alpha=h.noise_variance, optimizer=None, normalize_y=True).fit(U - 0.5, y)


def test_posterior_mean_and_gradient_match_scikit_learn_and_finite_differences():
    from scipy.optimize import approx_fprime

    from agents.surrogate import QuadraticGP

    rng = np.random.default_rng(6)
    U, y = rng.uniform(0, 1, (15, 2)), rng.normal(size=15) * 3 + 1
    model = QuadraticGP().fit(U, y, random_state=0, restarts=1)
    reference = sklearn_reference(model, U, y)
    V = rng.uniform(0, 1, (7, 2))
    mu, sd = reference.predict(V - 0.5, return_std=True)
    np.testing.assert_allclose(model.mean(V), mu, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(model.std(V), sd, rtol=1e-6, atol=1e-9)
    for kappa in (0.0, 0.7):
        u = V[0]
        value, grad = model.bound_and_gradient(u, kappa)
        assert value == pytest.approx(mu[0] - kappa * sd[0], rel=1e-6)
        numeric = approx_fprime(u, lambda x: model.bound_and_gradient(x, kappa)[0], 1e-7)
        np.testing.assert_allclose(grad, numeric, rtol=1e-4, atol=1e-6)


def test_under_noise_the_estimate_is_the_posterior_mean_minimiser_not_the_best_observed_point():
    learner, estimates = run(noisy_bowl(0.02), 2, 25, seed=2)
    axis = np.linspace(0.0, 1.0, 201)
    grid = np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, 2)
    estimate = learner._to_unit(estimates[-1])
    assert learner.model_.mean(estimate[None])[0] <= learner.model_.mean(grid).min() + 1e-9
    best_observed = learner.U_[int(np.argmin(learner.y_))]
    assert np.linalg.norm(estimate - best_observed) > 1e-6  # not the observed point itself


@pytest.mark.parametrize("level", [0.9, 0.5])
def test_credible_intervals_are_the_equal_tailed_order_statistics_of_the_draws(level):
    # Each coordinate's interval cuts (1 - level) / 2 of the posterior's minimiser draws off either
    # end: lower and upper lie between the two order statistics around those ranks.
    learner, _ = run(noisy_bowl(0.05), 2, 12, seed=0)
    region = learner.credible_region(level=level)
    n = len(region.samples)
    assert n == 500
    tail = (1.0 - level) / 2.0
    for j in range(2):
        s = np.sort(region.samples[:, j])
        for value, rank in ((region.lower[j], tail * (n - 1)), (region.upper[j], (1.0 - tail) * (n - 1))):
            assert s[int(np.floor(rank))] <= value <= s[int(np.ceil(rank))], (j, value, rank)
        x = region.samples[:, j]
        closed = np.mean((x >= region.lower[j]) & (x <= region.upper[j]))
        open_ = np.mean((x > region.lower[j]) & (x < region.upper[j]))
        assert open_ <= level + 2.0 / n and closed >= level - 2.0 / n  # draws tied at an end count either way


def test_posterior_draws_have_the_posterior_spread_on_a_cost_scale_far_from_one():
    # The draws' sample mean and standard deviation against scikit-learn's posterior: costs of
    # spread about 100, so a draw scaled by the cost scale instead of its square is 10x too narrow.
    from agents.surrogate import QuadraticGP

    rng = np.random.default_rng(7)
    U = rng.uniform(0, 1, (10, 2))
    y = 100.0 * (np.sum((U - 0.4) ** 2, axis=1) + 0.05 * rng.standard_normal(10)) + 50.0
    model = QuadraticGP().fit(U, y, random_state=0)
    reference = sklearn_reference(model, U, y)
    V = rng.uniform(0, 1, (6, 2))
    mu, sd = reference.predict(V - 0.5, return_std=True)
    assert np.all(sd > 1e-3 * np.std(y))  # points away from the data: a spread to compare
    n = 4000
    draws = model.sample(V, n, np.random.default_rng(0))
    assert draws.shape == (n, len(V))
    # Sample std of n Gaussian draws: relative standard error 1/sqrt(2n), about 1.1 %.
    np.testing.assert_allclose(draws.std(axis=0), sd, rtol=0.06)
    np.testing.assert_allclose(draws.mean(axis=0), mu, atol=float(5 * sd.max() / np.sqrt(n)))


def test_with_a_window_the_inner_minimisation_starts_from_the_windows_best_point(monkeypatch):
    # The best cost of all lies outside the window: the window's best point is a start, that one is not.
    import agents.quadgp as quadgp_module

    learner = agents.QuadGP(spaces.Box(-1.0, 1.0, (2,), np.float64), seed=0, window=4, n_starts=2,
                            acquisition="lcb")
    told = []
    for k in range(8):
        x = learner.ask()
        cost = 0.01 if k == 0 else 1.0 + float(np.sum((x - 0.2) ** 2))  # the first: the best of all
        learner.tell(x, -cost)
        told.append((x, cost))
    window_best = min(told[-4:], key=lambda xc: xc[1])[0]
    starts = []
    minimize = quadgp_module.minimize
    monkeypatch.setattr(quadgp_module, "minimize",
                        lambda f, x0, **kw: (starts.append(np.array(x0, dtype=float)), minimize(f, x0, **kw))[1])
    learner.ask()
    assert len(starts) == 2
    unit = lambda x: (np.asarray(x) + 1.0) / 2.0  # noqa: E731  the learner's unit cube
    assert np.allclose(starts[0], unit(window_best)), (starts, window_best)
    assert not any(np.allclose(s, unit(told[0][0])) for s in starts), starts


@pytest.mark.slow
def test_under_noise_the_error_keeps_falling_with_trials():
    # Repeated costs at the estimate say nothing about where the minimiser is; the local design
    # around it keeps the error falling: the median error at 4n trials at most 0.7x that at n
    # (1/sqrt(n) would give 0.5x).
    errors = np.array([[np.linalg.norm(e - X_STAR) for e in run(noisy_bowl(0.01), 2, 60, seed)[1][[14, 59]]]
                       for seed in range(4)])
    at_15, at_60 = np.median(errors, axis=0)
    assert at_60 <= 0.7 * at_15, errors


@pytest.mark.slow
def test_under_noise_the_query_region_keeps_the_worst_seed_close_at_a_hundred_trials():
    # Rules.region_max: the queries within the region where the model's quadratic holds to the
    # noise level, not over the whole box. Measured on this noisy quadratic, 4 seeds, the worst
    # error after 100 trials: 4.6e-3 with the region, 1.6e-2 with candidates over the whole box
    # (medians 3.5e-3 and 3.3e-3: the region buys the worst seed).
    errors = [np.linalg.norm(run(noisy_bowl(0.01), 2, 100, seed)[1][-1] - X_STAR) for seed in range(4)]
    assert max(errors) <= 1e-2, errors


def test_the_estimate_stays_within_the_trust_radius_of_the_best_observation():
    # Two bowls with an interior minimiser that a quadratic model extrapolates badly early on: the
    # estimate is the posterior mean's minimiser within Rules.trust_radius (per coordinate, unit
    # cube) of the observation with the lowest posterior mean, never an extrapolation beyond.
    from agents.quadgp import Rules

    def log_bowl(x, rng):
        r = x - X_STAR
        return float(np.log1p(r @ HESSIAN @ r) + 0.3 * np.sum(r**4))

    def cone(x, rng):
        r = x - X_STAR
        return float(np.sqrt(0.01 + r @ HESSIAN @ r))

    radius, outside = Rules().trust_radius, []
    for f in (log_bowl, cone):
        for seed in range(4):
            learner = agents.QuadGP(spaces.Box(-1.0, 1.0, (2,), np.float64), seed=seed)
            for trial in range(1, 16):
                x = learner.ask()
                learner.tell(x, -f(x, None))
                U = np.asarray(learner.U_)
                centre = U[int(np.argmin(learner.model_.mean(U)))] if learner.model_ is not None else U[-1]
                distance = np.max(np.abs(learner._to_unit(learner.estimate) - centre))
                if distance > radius + 1e-12:
                    outside.append((f.__name__, seed, trial, distance))
    assert not outside, outside


def test_a_trial_whose_append_does_not_factorise_is_fitted_instead(monkeypatch):
    # Past Rules.fit_every_trial_until the trials are appended with the hyperparameters kept; where
    # the kernel matrix then does not factorise (seen on ThreeLinkISSFull-v0 past 100 trials), the
    # trial is fitted with its hyperparameters instead of the run stopping with a LinAlgError.
    from agents.quadgp import Rules
    from agents.surrogate import QuadraticGP

    calls = []

    def not_positive_definite(self, x, y):
        calls.append(len(self.z_))
        raise np.linalg.LinAlgError("Matrix is not positive definite")

    monkeypatch.setattr(QuadraticGP, "append", not_positive_definite)
    learner, estimates = run(noisy_bowl(0.01), 2, 30, seed=0, rules=Rules(fit_every_trial_until=2))
    assert calls, "no trial was appended: the test tests nothing"
    assert learner.model_.n == 30 and np.all(np.isfinite(estimates))
    assert np.linalg.norm(estimates[-1] - X_STAR) < 0.05


def test_a_fit_stuck_where_the_kernel_matrix_does_not_factorise_starts_afresh(monkeypatch):
    # With a window the data moves on; a fit warm-started from the previous optimum can end where
    # the kernel matrix does not factorise (seen in the realism benchmark's tracking runs). The fit
    # is then done again from the prior's defaults instead of the run stopping with a LinAlgError.
    from agents.surrogate import QuadraticGP

    fit, warm = QuadraticGP.fit, []

    def stuck_when_warm(self, U, y, seed, previous=None, restarts=0):
        if previous is not None and len(y) in (12, 20):
            warm.append(len(y))
            raise np.linalg.LinAlgError("Matrix is not positive definite")
        return fit(self, U, y, seed, previous=previous, restarts=restarts)

    monkeypatch.setattr(QuadraticGP, "fit", stuck_when_warm)
    learner, estimates = run(noisy_bowl(0.0), 2, 30, seed=0)
    assert warm == [12, 20], "the stuck fit never happened: the test tests nothing"
    assert learner.model_.n == 30 and np.all(np.isfinite(estimates))
    assert np.linalg.norm(estimates[-1] - X_STAR) < 0.01


@pytest.mark.parametrize("noise", [0.3, 0.0])
def test_a_trial_appended_gives_the_posterior_of_a_fit_with_the_hyperparameters_kept(noise):
    """``QuadraticGP.append`` (one Cholesky row) against scikit-learn's GP refitted on all the data
    with the first fit's hyperparameters and cost normalisation; with exact costs one appended
    point repeats an observed one (the factor is computed anew)."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, DotProduct, Exponentiation

    from agents.surrogate import QuadraticGP

    rng = np.random.default_rng(11)
    U = rng.uniform(0, 1, (16, 2))
    if noise == 0.0:
        U[-1] = U[3]
    y = 2.0 + np.sum((U - 0.4) ** 2, axis=1) * 5 + noise * rng.standard_normal(16)
    model = QuadraticGP().fit(U[:12], y[:12], random_state=0, restarts=1)
    for u, v in zip(U[12:], y[12:]):
        model.append(u, v)
    h = model.hyper_
    kernel = (ConstantKernel(h.rbf_variance) * RBF(h.length_scale)
              + ConstantKernel(h.poly_variance) * Exponentiation(DotProduct(h.poly_offset), 2))
    reference = GaussianProcessRegressor(kernel, alpha=h.noise_variance, optimizer=None, normalize_y=False)
    reference.fit(U - 0.5, (y - model.y_mean_) / model.y_scale_)
    V = rng.uniform(0, 1, (9, 2))
    mu, sd = reference.predict(V - 0.5, return_std=True)
    np.testing.assert_allclose(model.mean(V), model.y_mean_ + model.y_scale_ * mu, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(model.std(V), model.y_scale_ * sd, rtol=1e-5, atol=1e-7)


def test_past_a_hundred_trials_the_hyperparameters_are_refitted_on_a_geometric_schedule(monkeypatch):
    """Beyond ``Rules.fit_every_trial_until`` observations a marginal-likelihood fit only when the
    data has grown by ``Rules.restart_growth`` (the work per trial then grows as n^2, not n^3)."""
    from agents import quadgp
    from agents.surrogate import QuadraticGP

    fits, restarts = [], []  # sizes of the data at every fit, and at the fits with random restarts
    original = QuadraticGP.fit

    def counted(self, U, *args, **kwargs):
        fits.append(len(U))
        if kwargs.get("restarts"):
            restarts.append(len(U))
        return original(self, U, *args, **kwargs)

    monkeypatch.setattr(QuadraticGP, "fit", counted)
    run(noisy_bowl(0.02), 2, 160, seed=0)
    rules = quadgp.Rules()
    late = [n for n in fits if n > rules.fit_every_trial_until]
    assert [n for n in fits if n <= rules.fit_every_trial_until] == list(range(2, rules.fit_every_trial_until + 1))
    assert 1 <= len(late) <= 3 and set(late) <= set(restarts)
    assert all(b >= rules.restart_growth * a for a, b in zip(restarts, restarts[1:]))


@pytest.mark.slow
def test_the_worst_of_twenty_bowls_with_minimisers_near_edges_and_corners_is_close_after_fifteen_trials():
    # EdgeBowl (tests/bandits.py): 20 exact costs shaped like the arms' (within 0.6 to 1.4 of their
    # quadratic at the minimiser), condition numbers up to 300, minimisers within 0.15 of a face
    # or two. Measured after 15 trials, the worst of the 20 errors: 2.1e-3; with the likelihood
    # alone (Rules.hyperprior off) 3.7e-2, the lower confidence bound instead of the locating
    # queries 4.0e-2, no mirrored pairs 1.3e-2; a lower-confidence-bound learner without the prior
    # and the trust region, estimating on unsupported faces from the best observation, 0.11.
    from bandits import EdgeBowl

    errors = []
    for seed in range(20):
        bowl = EdgeBowl(2, seed)
        learner = agents.QuadGP(spaces.Box(-1.0, 1.0, (2,), np.float64), seed=seed)
        for _ in range(15):
            x = learner.ask()
            learner.tell(x, -bowl.measure(x))
        errors.append(float(np.linalg.norm(learner.estimate - bowl.minimiser)))
    assert max(errors) <= 1e-2, sorted(errors)[-3:]
