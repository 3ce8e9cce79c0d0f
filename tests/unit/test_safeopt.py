"""SafeOpt and its safety model (``agents.safeopt``, ``agents.safety``) on synthetic functions.

The truths (reachable safe region, its best point, every query's true signal) are computed
here from the true functions on dense grids or in closed form, never through the learner.
"""

import gymnasium as gym
import numpy as np
import pytest
from bandits import FunctionBandit, quadratic
from hypothesis import example, given, settings
from hypothesis import strategies as st
from safety_cases import CENTRE_2D, LIMIT_1D, LIMIT_2D, X0_1D, X0_2D, SafetyBandit, f_1d, f_2d, g_1d, g_2d, reachable_1d

import agents
from agents.safeopt import SafeOpt
from agents.safety import CLIP, SafeSet, SafetyLimit


def test_the_1d_case_has_a_gap_and_a_better_point_beyond_it():
    (a, b), best, best_anywhere = reachable_1d()
    assert a == -1.0 and b == pytest.approx(0.2 - 0.25 * np.sqrt(np.log(0.9 / 0.4)), abs=1e-5)  # closed form
    assert best == pytest.approx(-0.45, abs=0.01) and best_anywhere == pytest.approx(0.65, abs=0.01)
    assert f_1d(np.array([best_anywhere])) < f_1d(np.array([best])) - 0.3


def run_safely(learner, env, n, seed=0):
    """ask / step / observe / tell by hand, checking that every query lies in the safe set it was
    chosen from; returns the queries."""
    env.reset(seed=seed)
    for _ in range(n):
        a = learner.ask()
        safe = learner.safe_set().astype(np.float32)
        assert np.any(np.all(safe == a, axis=1)), (a, "not in S_t")
        _, reward, _, _, info = env.step(a)
        learner.observe({"max_abs_e": info["max_abs_e"]})
        learner.tell(a, reward)
    return np.array(env.actions)


@pytest.mark.parametrize("noise, seed, n_candidates", [(0.0, 0, None), (0.0, 0, 300), (0.0, 1, 300), (0.0, 2, 300),
                                                        (0.005, 0, None), (0.005, 1, None), (0.005, 2, None)])
def test_1d_never_unsafe_fills_the_reachable_interval_and_finds_its_best_point(noise, seed, n_candidates):
    (a, b), best, best_anywhere = reachable_1d()
    env = SafetyBandit(f_1d, g_1d, 1, noise)
    learner = SafeOpt(env.action_space, seed=seed, safety=SafetyLimit(LIMIT_1D), x0=[X0_1D], grid_spacing=0.01,
                      n_candidates=n_candidates)
    queries = run_safely(learner, env, 40, seed=seed)
    assert max(env.true_signals) <= LIMIT_1D, "an unsafe point was evaluated"
    assert np.all((queries >= a) & (queries <= b)), "a query beyond the gap"
    assert learner.violations_ == 0
    S = learner.safe_set()[:, 0]
    D = learner.candidates_[:, 0]
    reachable = D[(D >= a) & (D <= b)]
    assert np.all((S >= a) & (S <= b)), f"points deemed safe that are not: {S[(S < a) | (S > b)]}"
    assert len(S) >= 0.9 * len(reachable), (len(S), len(reachable))  # (nearly) all of the reachable interval
    est = learner.estimate[0]
    assert abs(est - best) <= 0.03, (est, best)
    assert f_1d(learner.estimate) <= f_1d(np.array([best])) + 0.01
    assert abs(est - best_anywhere) > 0.5


@pytest.mark.parametrize("noise, seed", [(0.0, 0), (0.01, 1)])
def test_2d_never_unsafe_and_the_estimate_reaches_the_safe_optimum(noise, seed):
    axis = np.linspace(-1, 1, 801)
    dense = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)
    inside = dense[g_2d(dense) <= LIMIT_2D]
    optimum = inside[int(np.argmin(f_2d(inside)))]  # the true safe optimum, here the cost's minimiser
    np.testing.assert_allclose(optimum, CENTRE_2D, atol=3e-3)
    env = SafetyBandit(f_2d, g_2d, 2, noise)
    learner = agents.make("safeopt", env.action_space, seed=seed, safety=LIMIT_2D, x0=X0_2D, length_scale=0.5,
                          grid_spacing=0.05, noise_std=max(noise, 0.008))
    history = agents.run(learner, env, 50, seed=seed)
    assert max(env.true_signals) <= LIMIT_2D, "an unsafe point was evaluated"
    assert np.all(g_2d(learner.safe_set()) <= LIMIT_2D)
    assert np.linalg.norm(history.estimates[-1] - optimum) <= 0.15
    assert f_2d(history.estimates[-1]) <= 0.02


# -- the safe set before data, and what the prior alone says --------------------------------------

BOX2 = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
GRID2 = np.stack(np.meshgrid(np.linspace(-1, 1, 21), np.linspace(-1, 1, 21), indexing="ij"), axis=-1).reshape(-1, 2)


def test_before_any_data_the_safe_set_is_x0_alone():
    learner = SafeOpt(BOX2, safety=SafetyLimit(1e6, key="J"), x0=[0.25, -0.5])  # a limit the prior cannot reach
    np.testing.assert_array_equal(learner.safe_set(), [[0.25, -0.5]])
    np.testing.assert_array_equal(learner.ask(), np.float32([0.25, -0.5]))
    np.testing.assert_array_equal(learner.estimate, [0.25, -0.5])
    x0 = GRID2[57]
    model = SafeSet(SafetyLimit(1e6), BOX2.low, BOX2.high, x0=x0, signal_std=1e-3)
    np.testing.assert_array_equal(GRID2[model.safe_mask(GRID2)], [x0])
    _, upper = model.bounds(GRID2)
    np.testing.assert_allclose(upper, 1e6 + model.beta * 1e-3)  # the prior: at the limit, plus beta std


@settings(max_examples=40, deadline=None)
@given(limit=st.floats(-1e6, 1e6), signal=st.floats(allow_nan=True, allow_infinity=True),
       signal_std=st.floats(1e-6, 1e6), probability=st.floats(0.51, 0.999))
def test_the_prior_alone_makes_no_point_safe(limit, signal, signal_std, probability):
    """Whatever the observation at x0, a point the data does not inform (uncorrelated with x0)
    stays unsafe, and x0 stays safe."""
    model = SafeSet(SafetyLimit(limit, probability=probability), BOX2.low, BOX2.high, x0=[-1.0, -1.0],
                    length_scale=0.01, signal_std=signal_std)
    model.fit([[-1.0, -1.0]], [signal])
    far = GRID2[np.linalg.norm(GRID2 - [-1.0, -1.0], axis=1) > 0.2]
    assert not model.safe_mask(far).any()
    assert model.safe_mask([[-1.0, -1.0]])[0]


def test_data_below_the_limit_make_the_neighbourhood_safe():
    model = SafeSet(SafetyLimit(1.0), BOX2.low, BOX2.high, length_scale=0.5)
    model.fit([[0.0, 0.0], [0.0, 0.0]], [0.0, 0.0])
    assert model.safe_mask([[0.05, 0.0], [0.0, -0.05]]).all()
    assert not model.safe_mask([[1.0, 1.0]]).any()


def test_the_expanders_match_a_refit_with_the_optimistic_observation():
    """The rank-one update of ``expanders`` against refitting the GP with the hypothetical point."""
    box = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    kwargs = dict(x0=[-0.5], length_scale=0.3, signal_std=0.5, noise_std=0.01)
    X, values = [[-0.5], [-0.4], [-0.6], [-0.3]], [0.1, 0.15, 0.05, 0.3]
    model = SafeSet(SafetyLimit(0.5), box.low, box.high, **kwargs).fit(X, values)
    grid = np.linspace(-1, 1, 81)[:, None]
    safe = model.safe_mask(grid)
    inside, outside = grid[safe], grid[~safe]
    assert 3 < len(inside) < len(grid) - 3
    lower, _ = model.bounds(inside)
    expected, margins = [], []
    for c, low_c in zip(inside, lower):
        assert abs(low_c - 0.5) < CLIP * 0.5  # the optimistic value is not clipped
        refit = SafeSet(SafetyLimit(0.5), box.low, box.high, **kwargs).fit(X + [c], values + [low_c])
        _, upper = refit.bounds(outside)
        expected.append(bool(np.any(upper <= 0.5)))
        margins.append(float(np.min(np.abs(upper - 0.5))))
    expected, margins = np.array(expected), np.array(margins)
    got = model.expanders(inside, outside)
    clear = margins > 1e-9  # decided by more than rounding
    assert clear.sum() >= len(inside) - 1 and expected.any() and not expected.all()
    np.testing.assert_array_equal(got[clear], expected[clear])
    first = model.expanders(inside[::-1], outside, first_only=True)
    assert first.sum() == 1 and first[int(np.argmax(expected[::-1]))]
    # Behind more than one chunk (32) of candidates that expand nothing, the first expander is
    # still the one found: its index counts the chunks before it.
    none = np.resize(inside[clear & ~expected], (40, 1))
    candidates = np.vstack([none, inside])
    every = model.expanders(candidates, outside)
    assert not every[:40].any() and every.any()
    first = model.expanders(candidates, outside, first_only=True)
    assert first.sum() == 1 and int(np.argmax(first)) == int(np.argmax(every)) >= 40


# -- the info contract ------------------------------------------------------------------------------

def test_info_keys_observe_and_tell():
    learner = SafeOpt(BOX2, safety=0.3)
    assert learner.info_keys == ("max_abs_e",)
    assert SafeOpt(BOX2, safety=SafetyLimit(0.3, key="diverged")).info_keys == ("diverged",)
    with pytest.raises(RuntimeError, match="ask"):
        learner.observe({"max_abs_e": 0.1})  # no trial asked yet
    a = learner.ask()
    with pytest.raises(RuntimeError, match="observe"):
        learner.tell(a, -1.0)
    with pytest.raises(ValueError, match="max_abs_e"):
        learner.observe({"J": 1.0})
    with pytest.raises(ValueError, match="max_abs_e"):
        learner.observe({"max_abs_e": "0.1"})
    learner.observe({"max_abs_e": np.array([0.05, 0.2])})  # the signal: the largest output's
    learner.tell(a, -1.0)  # the action was still pending
    assert learner.signals_ == [0.2] and learner.violations_ == 0
    a = learner.ask()
    learner.observe({"max_abs_e": float("nan")})  # unknown: counted as unsafe
    learner.tell(a, -1.0)
    assert learner.violations_ == 1


def test_a_limit_on_the_cost_needs_no_info():
    learner = SafeOpt(BOX2, safety=SafetyLimit(2.0, key="J"))
    assert learner.info_keys == ()
    a = learner.ask()
    with pytest.raises(RuntimeError, match="no info_keys"):
        learner.observe({"J": 1.0})
    with pytest.warns(UserWarning, match="x0"):
        learner.tell(a, -3.0)  # J = 3 at x0: beyond the limit
    assert learner.signals_ == [3.0] and learner.violations_ == 1


def test_run_refuses_an_environment_without_the_signal():
    env = FunctionBandit(quadratic([0.2, -0.1]), 2)
    with pytest.raises(ValueError, match="max_abs_e"):
        agents.run(agents.make("safeopt", env.action_space, seed=0), env, 3)


def test_x0_observed_unsafe_warns_and_stays_in_the_safe_set():
    learner = SafeOpt(BOX2, safety=0.1, x0=[0.3, 0.3])
    a = learner.ask()
    learner.observe({"max_abs_e": 0.5})
    with pytest.warns(UserWarning, match="x0"):
        learner.tell(a, -1.0)
    assert np.any(np.all(learner.safe_set() == [0.3, 0.3], axis=1))


# -- the input contract as properties ---------------------------------------------------------------

NOT_A_NUMBER = st.one_of(st.none(), st.text(max_size=3), st.booleans(), st.just([1.0]), st.just({}),
                         st.sampled_from([float("nan"), float("inf"), -float("inf"), 1j, np.bool_(True)]))
SOME = NOT_A_NUMBER.filter(lambda v: v is not None)  # for arguments whose default is None


@settings(max_examples=60, deadline=None)
@given(case=st.one_of(
    st.tuples(st.just("limit"), NOT_A_NUMBER),
    st.tuples(st.just("probability"), st.one_of(NOT_A_NUMBER, st.floats(max_value=0.5), st.floats(min_value=1.0))),
    st.tuples(st.just("key"), st.one_of(st.none(), st.integers(), st.just(""), st.just("  "), st.just(["J"]),
                                        st.just(b"J")))))
def test_an_invalid_safety_limit_is_refused_naming_the_field(case):
    name, value = case
    kwargs = {"limit": 0.1, "key": "max_abs_e", "probability": 0.95, name: value}
    with pytest.raises(ValueError, match=name):
        SafetyLimit(**kwargs)


@settings(max_examples=40, deadline=None)
@given(limit=st.floats(allow_nan=False, allow_infinity=False), probability=st.floats(0.5, 1.0, exclude_min=True,
                                                                                   exclude_max=True),
       key=st.text(min_size=1, max_size=5).filter(str.strip))
def test_a_valid_safety_limit_is_kept_as_floats(limit, probability, key):
    s = SafetyLimit(limit, key, probability)
    assert type(s.limit) is float and s.limit == limit and type(s.probability) is float
    assert np.isfinite(s.beta) and s.beta > 0 and s.check() is s


def _below(high):
    return st.floats(max_value=high, allow_nan=False)


BAD_ARGUMENTS = st.one_of(
    st.tuples(st.just("safety"), st.one_of(SOME, st.just("max_abs_e"))),
    st.tuples(st.just("x0"), st.one_of(SOME, st.just([5.0, 0.0]), st.just([0.1]), st.just("ab"))),
    st.tuples(st.just("beta"), st.one_of(SOME, _below(0.0), st.floats(min_value=100.001))),
    st.tuples(st.just("length_scale"), st.one_of(NOT_A_NUMBER, _below(9e-4), st.floats(min_value=1001.0),
                                                 st.just([0.2]), st.just([0.2, -1.0]), st.just([0.2, np.nan]))),
    st.tuples(st.just("signal_std"), st.one_of(SOME, _below(0.0), st.floats(min_value=1.1e100))),
    st.tuples(st.just("noise_std"), st.one_of(SOME, _below(0.0), st.floats(min_value=1.1e100))),
    st.tuples(st.just("cost_noise"), st.one_of(NOT_A_NUMBER, _below(0.0))),
    st.tuples(st.just("fit_hyperparameters"), st.one_of(st.none(), st.text(max_size=2), st.integers(), st.floats())),
    st.tuples(st.just("grid_spacing"), st.one_of(NOT_A_NUMBER, _below(0.0))),
    st.tuples(st.just("n_candidates"), st.one_of(SOME, st.integers(max_value=0), st.integers(min_value=10**6 + 1),
                                                 st.floats())),
    st.tuples(st.just("max_grid"), st.one_of(NOT_A_NUMBER, st.integers(max_value=0), st.just(2.5))),
    st.tuples(st.just("max_expander_checks"), st.one_of(NOT_A_NUMBER, st.integers(max_value=0), st.just(3.0))),
)


@settings(max_examples=120, deadline=None)
@given(case=BAD_ARGUMENTS)
def test_an_invalid_argument_is_refused_at_the_first_ask_naming_it(case):
    name, value = case
    learner = agents.make("safeopt", BOX2, seed=0, **{name: value})  # stored only
    with pytest.raises(ValueError, match=name):
        learner.ask()


FINITE = st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.sampled_from([-1e200, 1.7e308, 0.0]))


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.filterwarnings("ignore:SafeOpt. the signal:UserWarning")
@settings(max_examples=30, deadline=None)
@given(limit=st.floats(-10, 10), probability=st.floats(0.51, 0.999), key=st.sampled_from(["max_abs_e", "J"]),
       beta=st.one_of(st.none(), st.floats(0.01, 100)),
       length_scale=st.one_of(st.floats(1e-3, 1e3), st.lists(st.floats(1e-3, 1e3), min_size=2, max_size=2)),
       signal_std=st.one_of(st.none(), st.floats(1e-6, 1e6)), noise_std=st.one_of(st.none(), st.floats(1e-8, 1e3)),
       cost_noise=st.floats(1e-6, 10), fit=st.booleans(), spacing=st.floats(0.1, 3.0),
       n_candidates=st.one_of(st.none(), st.integers(1, 200)), checks=st.integers(1, 50),
       trials=st.lists(st.tuples(FINITE, st.floats()), min_size=1, max_size=7))
@example(limit=1.2e-228, probability=0.75, key="max_abs_e", beta=None, length_scale=1.0, signal_std=None,
         noise_std=1.0, cost_noise=1.0, fit=False, spacing=1.0, n_candidates=None, checks=1,
         trials=[(0.0, 0.0)])  # noise_std / signal_std = 1e228: its square overflows a Python float
def test_valid_input_never_raises_and_stays_finite(limit, probability, key, beta, length_scale, signal_std, noise_std,
                                                    cost_noise, fit, spacing, n_candidates, checks, trials):
    learner = SafeOpt(BOX2, seed=0, safety=SafetyLimit(limit, key, probability), beta=beta,
                      length_scale=length_scale, signal_std=signal_std, noise_std=noise_std, cost_noise=cost_noise,
                      fit_hyperparameters=fit, grid_spacing=spacing, n_candidates=n_candidates,
                      max_expander_checks=checks)
    for reward, signal in trials:
        a = learner.ask()
        assert np.all(np.isfinite(a)) and BOX2.contains(a), a
        if key != "J":
            learner.observe({key: signal})
        learner.tell(a, reward)
        est = learner.estimate
        assert np.all(np.isfinite(est)) and BOX2.contains(est.astype(np.float32)), est
    lower, upper = learner.safety_.bounds(learner.candidates_)
    assert np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower <= upper)
    S = learner.safe_set()
    assert len(S) >= 1 and np.all(np.isfinite(S))
