"""The ``safety=`` option of GPUCB and QuadGP on the synthetic safety cases of ``safety_cases``.

Every query's true signal is recorded by the bandit and checked against the limit; the reachable
safe region and its best point come from the true functions (``safety_cases``), never through
the learner.
"""

import numpy as np
import pytest
from gymnasium import spaces
from safety_cases import CENTRE_2D, LIMIT_1D, LIMIT_2D, X0_1D, X0_2D, SafetyBandit, f_1d, f_2d, g_1d, g_2d, reachable_1d

import agents
from agents.safety import SafetyLimit

BOX = spaces.Box(-1.0, 1.0, (2,), np.float32)
LEARNERS = {"gpucb": dict(grid_spacing=0.01), "best": {}}


@pytest.mark.parametrize("name", ["gpucb", "best"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_1d_never_unsafe_and_the_estimate_reaches_the_best_reachable_point(name, seed):
    (a, b), best, best_anywhere = reachable_1d()
    env = SafetyBandit(f_1d, g_1d, 1)
    learner = agents.make(name, env.action_space, seed=seed, safety=SafetyLimit(LIMIT_1D), x0=[X0_1D],
                          **LEARNERS[name])
    assert learner.info_keys == ("max_abs_e",)
    history = agents.run(learner, env, 30, seed=seed)
    assert history.actions[0, 0] == np.float32(X0_1D), "the first query is x0"
    assert max(env.true_signals) <= LIMIT_1D, "an unsafe point was evaluated"
    assert learner.violations_ == 0
    assert np.all((history.actions >= a) & (history.actions <= b)), "a query beyond the gap"
    est = learner.estimate[0]
    assert abs(est - best) <= 0.03, (est, best)
    assert abs(est - best_anywhere) > 0.5


@pytest.mark.parametrize("name", ["gpucb", "best"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_2d_never_unsafe_and_the_estimate_reaches_the_safe_optimum(name, seed):
    env = SafetyBandit(f_2d, g_2d, 2)
    options = dict(grid_spacing=0.05) if name == "gpucb" else {}
    learner = agents.make(name, env.action_space, seed=seed, safety=LIMIT_2D, x0=X0_2D,
                          safety_model=dict(length_scale=0.5, noise_std=0.008), **options)
    history = agents.run(learner, env, 40, seed=seed)
    assert max(env.true_signals) <= LIMIT_2D, "an unsafe point was evaluated"
    assert np.linalg.norm(history.estimates[-1] - CENTRE_2D) <= 0.1, history.estimates[-1]


@pytest.mark.parametrize("name", ["gpucb", "best"])
def test_without_safety_no_info_is_asked_and_no_safety_model_exists(name):
    learner = agents.make(name, BOX, seed=0)
    assert learner.info_keys == ()
    learner.ask()
    assert learner.safe_ is None
    with pytest.raises(RuntimeError):
        learner.observe({"max_abs_e": 0.1})


@pytest.mark.parametrize("name", ["gpucb", "best"])
def test_a_limit_on_the_cost_needs_no_info(name):
    learner = agents.make(name, BOX, seed=0, safety=SafetyLimit(2.0, key="J"))
    assert learner.info_keys == ()
    x = learner.ask()
    np.testing.assert_array_equal(x, 0.0)
    learner.tell(x, -1.0)
    assert learner.signals_ == [1.0]


@pytest.mark.parametrize("name", ["gpucb", "best"])
def test_tell_without_observe_is_refused(name):
    learner = agents.make(name, BOX, seed=0, safety=0.1)
    x = learner.ask()
    with pytest.raises(RuntimeError, match="observe"):
        learner.tell(x, -1.0)
    learner.observe({"max_abs_e": [0.05, 0.01]})
    learner.tell(x, -1.0)
    assert learner.signals_ == [0.05]


@pytest.mark.parametrize("name", ["gpucb", "best"])
@pytest.mark.parametrize("kwargs, arg", [(dict(safety="x"), "safety"), (dict(safety=float("nan")), "safety"),
                                         (dict(safety=0.1, x0=[3.0, 0.0]), "x0"),
                                         (dict(safety=0.1, safety_model=dict(length_scale=0.0)), "length_scale"),
                                         (dict(safety=0.1, safety_model=dict(bogus=1)), "safety_model"),
                                         (dict(safety=0.1, safety_model=[1]), "safety_model")])
def test_invalid_safety_arguments_are_refused_naming_them(name, kwargs, arg):
    with pytest.raises(ValueError, match=arg):
        agents.make(name, BOX, seed=0, **kwargs).ask()


def test_gpucb_with_safety_refuses_a_batch():
    with pytest.raises(ValueError, match="one point at a time"):
        agents.make("gpucb", BOX, seed=0, safety=0.1).ask(2)


@pytest.mark.parametrize("name", ["gpucb", "best"])
def test_3d_the_random_candidates_stay_safe_and_approach_the_safe_optimum(name):
    x0, centre, limit = np.array([-0.3, -0.3, -0.3]), np.array([0.1, 0.0, 0.05]), 0.7
    env = SafetyBandit(lambda x: np.sum((np.asarray(x) - centre) ** 2, axis=-1),
                       lambda x: np.linalg.norm(np.asarray(x) - x0, axis=-1), 3)
    learner = agents.make(name, env.action_space, seed=0, safety=limit, x0=x0,
                          safety_model=dict(length_scale=0.5, noise_std=0.008))
    history = agents.run(learner, env, 40, seed=0)
    assert learner.candidate_set_ == "random" if name == "gpucb" else len(learner.safe_candidates_) == 6001
    assert max(env.true_signals) <= limit, "an unsafe point was evaluated"
    assert np.linalg.norm(history.estimates[-1] - centre) <= 0.15, history.estimates[-1]


def test_quadgp_x0_without_safety_is_its_first_query():
    learner = agents.make("best", BOX, seed=0, x0=[0.5, -0.25])
    np.testing.assert_array_equal(learner.ask(), np.float32([0.5, -0.25]))
    assert learner.info_keys == () and learner.safe_ is None
