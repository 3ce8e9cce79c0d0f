"""``agents.optuna.AgentSampler``: a study asks the points ``agents.run`` asks, resumes from its
storage, skips failed trials, hallucinates running ones, and refuses bad arguments naming them.

The objective is a synthetic bowl (``tests/bandits.py``), so no environment is compiled here;
tests/integration/test_optuna_env.py runs the same comparison on TwoLinkISS-v0.
"""

import numpy as np
import optuna
import pytest
from bandits import FunctionBandit, quadratic
from hypothesis import given, settings
from hypothesis import strategies as st
from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution
from optuna.trial import TrialState
from test_learner_arguments import NOT_A_NUMBER, OUT_OF_RANGE

import agents
from agents.optuna import SAFETY_ATTR, AgentSampler, search_box

optuna.logging.set_verbosity(optuna.logging.WARNING)
CENTRE = (0.3, -0.2)
BOWL = quadratic(CENTRE)
SPACE = {"x0": FloatDistribution(-1.0, 1.0), "x1": FloatDistribution(-1.0, 1.0)}
N = 12


def objective(trial):
    return BOWL(np.array([trial.suggest_float(name, -1.0, 1.0) for name in SPACE]))


def native(name, seed, n=N, **kwargs):
    """What the learner asks on its own: agents.run on the bowl, a float32 box like the envs'."""
    env = FunctionBandit(BOWL, 2)
    return agents.run(agents.make(name, env.action_space, seed=seed, **kwargs), env, n, seed=seed)


def points(study, names=tuple(SPACE), states=(TrialState.COMPLETE,)):
    return np.array([[t.params[n] for n in names] for t in study.get_trials(states=states)])


def sampler(name="best", seed=0, **kwargs):
    return AgentSampler(name, seed=seed, search_space=SPACE, dtype="float32", **kwargs)


@pytest.mark.parametrize("name, seed", [("best", 0), ("best", 1), ("gpucb", 0), ("mes", 0), ("random", 2)])
def test_a_study_asks_exactly_the_points_agents_run_asks(name, seed):
    history = native(name, seed)
    s = sampler(name, seed)
    study = optuna.create_study(sampler=s)
    study.optimize(objective, n_trials=N)
    np.testing.assert_array_equal(points(study), history.actions)
    np.testing.assert_array_equal([t.value for t in study.trials], history.costs)
    estimate = np.array(list(s.estimate(study).values()))
    np.testing.assert_array_equal(estimate, history.estimates[-1])  # the same accuracy, by construction
    assert s.told(study) == list(range(N))


def test_maximising_the_negated_cost_asks_the_same_points():
    study = optuna.create_study(sampler=sampler(), direction="maximize")
    study.optimize(lambda trial: -objective(trial), n_trials=8)
    np.testing.assert_array_equal(points(study), native("best", 0, 8).actions)


def test_a_fresh_sampler_on_the_same_storage_continues_as_if_uninterrupted():
    storage = optuna.storages.InMemoryStorage()
    optuna.create_study(sampler=sampler(), storage=storage, study_name="s").optimize(objective, n_trials=5)
    resumed = optuna.load_study(sampler=sampler(), storage=storage, study_name="s")  # an empty cache
    resumed.optimize(objective, n_trials=N - 5)
    np.testing.assert_array_equal(points(resumed), native("best", 0).actions)


@pytest.mark.parametrize("failure", [RuntimeError, optuna.TrialPruned])
def test_a_failed_or_pruned_trial_is_skipped_and_its_point_retried(failure):
    def flaky(trial):
        value = objective(trial)
        if trial.number in (3, 7):
            raise failure("the plant tripped")
        return value

    study = optuna.create_study(sampler=sampler())
    study.optimize(flaky, n_trials=N + 2, catch=(RuntimeError,))
    trials = study.get_trials()
    for k in (3, 7):
        assert trials[k].state != TrialState.COMPLETE
        assert trials[k].params == trials[k + 1].params  # the learner asks that point again
    np.testing.assert_array_equal(points(study), native("best", 0).actions)


def test_without_a_search_space_the_first_trial_is_random_and_the_learner_takes_over():
    def named(trial):  # suggested in the order b, a: the inferred box is sorted by name, (a, b)
        b, a = trial.suggest_float("b", -1.0, 1.0), trial.suggest_float("a", -1.0, 1.0)
        n = trial.suggest_int("n", 1, 3)  # not a float: from the fallback, beside the learner
        lr = trial.suggest_float("lr", 1e-3, 1.0, log=True)  # log-scaled: from the fallback too
        return BOWL(np.array([a, b])) + 0.0 * n * lr

    s = AgentSampler("best", seed=0, dtype="float32")
    study = optuna.create_study(sampler=s)
    study.optimize(named, n_trials=N)
    history = native("best", 0, N - 1)
    assert not np.array_equal(points(study, ("a", "b"))[0], history.actions[0])  # trial 0: the fallback's
    np.testing.assert_array_equal(points(study, ("a", "b"))[1:], history.actions)
    assert s.told(study) == list(range(1, N))
    assert len({t.params["lr"] for t in study.trials}) == N


def test_the_fallback_holds_no_state_outside_the_storage():
    study = optuna.create_study()
    trial = study.ask()
    frozen = study.get_trials()[0]
    draws = [AgentSampler(seed=5).sample_independent(study, frozen, name, IntDistribution(0, 10**9))
             for name in ("a", "a", "b")]
    assert draws[0] == draws[1] != draws[2]
    assert AgentSampler(seed=6).sample_independent(study, frozen, "a", IntDistribution(0, 10**9)) != draws[0]
    study.tell(trial, 0.0)


def test_running_trials_are_hallucinated_so_concurrent_trials_get_distinct_points():
    s = sampler()
    study = optuna.create_study(sampler=s)
    trials = [study.ask(fixed_distributions=SPACE) for _ in range(3)]  # three running at once
    asked = np.array([[t.params[n] for n in SPACE] for t in trials])
    # the design points do not depend on the values: the three are the learner's first three
    np.testing.assert_array_equal(asked, native("best", 0, 3).actions)
    for t in trials:
        study.tell(t, BOWL(np.array(list(t.params.values()))))
    assert s.told(study) == [0, 1, 2]
    more = []
    for _ in range(4):  # past the design: two at a time, never the same point twice
        pair = [study.ask(fixed_distributions=SPACE) for _ in range(2)]
        more += [tuple(t.params.values()) for t in pair]
        for t in pair:
            study.tell(t, BOWL(np.array(list(t.params.values()))))
    assert len(set(more)) == len(more)
    assert len(study.get_trials(states=(TrialState.COMPLETE,))) == 11


def test_a_trial_sampled_beside_a_running_one_gets_the_point_after_the_worst_value_so_far():
    # The constant liar: past the initial design (5 points at d = 2) the second of two running
    # trials gets the point the learner asks once the first's point is told the worst reward told.
    study = optuna.create_study(sampler=sampler())
    study.optimize(objective, n_trials=7)
    first, second = study.ask(fixed_distributions=SPACE), study.ask(fixed_distributions=SPACE)
    learner = agents.make("best", search_box(SPACE, "float32"), seed=0)
    for trial in study.get_trials(states=(TrialState.COMPLETE,)):
        x = learner.ask()
        np.testing.assert_array_equal(x, list(trial.params.values()))
        learner.tell(x, -trial.value)
    rewards = [-t.value for t in study.get_trials(states=(TrialState.COMPLETE,))]
    x1 = learner.ask()
    np.testing.assert_array_equal(x1, list(first.params.values()))
    told = {}
    for liar in (min(rewards), max(rewards)):
        copy = agents.make("best", search_box(SPACE, "float32"), seed=0)
        for trial in study.get_trials(states=(TrialState.COMPLETE,)):
            copy.tell(copy.ask(), -trial.value)
        copy.ask()
        copy.tell(x1, liar)
        told[liar] = copy.ask()
    assert not np.array_equal(told[min(rewards)], told[max(rewards)])  # the liar's value matters here
    np.testing.assert_array_equal(list(second.params.values()), told[min(rewards)])


def test_running_trials_completing_in_reverse_order_are_both_told_in_number_order():
    # Trials 3 and 4 run together (both design points, whatever the values) and 4 completes first:
    # fed in completion order, trial 4 would not be the point the learner waits for (3's), never
    # be told, and the next trial would repeat its point.
    s = sampler()
    study = optuna.create_study(sampler=s)
    study.optimize(objective, n_trials=3)
    third, fourth = study.ask(fixed_distributions=SPACE), study.ask(fixed_distributions=SPACE)
    for trial in (fourth, third):
        study.tell(trial, BOWL(np.array(list(trial.params.values()))))
    assert s.told(study) == sampler().told(study) == [0, 1, 2, 3, 4]
    study.optimize(objective, n_trials=1)
    np.testing.assert_array_equal(points(study), native("best", 0, 6).actions)


def test_a_safety_signal_is_a_user_attribute_beside_the_value():
    def measured(trial):
        value = objective(trial)
        trial.set_user_attr(SAFETY_ATTR, {"max_abs_e": 2.0 * value})
        return value

    study = optuna.create_study(sampler=sampler())
    study.optimize(measured, n_trials=3)
    assert [t.user_attrs[SAFETY_ATTR]["max_abs_e"] for t in study.trials] == [2.0 * t.value for t in study.trials]


def test_a_multi_objective_study_is_refused():
    study = optuna.create_study(sampler=sampler(), directions=["minimize", "minimize"])
    with pytest.raises(ValueError, match="multi-objective"):
        study.optimize(lambda trial: (objective(trial), 0.0), n_trials=1, catch=())


def test_a_float32_box_lies_inside_the_distributions():
    box = search_box({"x": FloatDistribution(0.1, 0.7), "y": FloatDistribution(-1.0, 1.0)}, "float32")
    assert box.dtype == np.float32 and box.low[0] >= 0.1 and box.high[0] <= 0.7
    np.testing.assert_array_equal(box.low[1:], [-1.0])  # exact bounds stay
    with pytest.raises(ValueError, match="float32"):
        search_box({"x": FloatDistribution(1.0, 1.0 + 1e-12)}, "float32")


# -- the arguments ------------------------------------------------------------------------------
BAD_DISTRIBUTIONS = [IntDistribution(0, 3), CategoricalDistribution(["a", "b"]), FloatDistribution(1e-3, 1.0, log=True),
                     FloatDistribution(0.0, 1.0, step=0.1), FloatDistribution(0.5, 0.5), "uniform(0, 1)", None]


@settings(max_examples=30, deadline=None)
@given(seed=st.one_of(st.none(), st.floats(), st.text(max_size=2), st.booleans(), st.integers(max_value=-1)))
def test_a_seed_other_than_a_natural_number_is_refused(seed):
    with pytest.raises(ValueError, match="seed"):
        AgentSampler("best", seed=seed)


@settings(max_examples=30, deadline=None)
@given(dtype=st.one_of(NOT_A_NUMBER, st.sampled_from(["int32", "float16", np.int64, "float", "f8x"])))
def test_a_dtype_other_than_float32_or_float64_is_refused(dtype):
    with pytest.raises(ValueError, match="dtype"):
        AgentSampler("best", dtype=dtype)


@settings(max_examples=40, deadline=None)
@given(name=st.text(max_size=8), space=st.one_of(
    st.sampled_from(BAD_DISTRIBUTIONS).map(lambda d: {"x": d, "y": FloatDistribution(-1.0, 1.0)}),
    st.sampled_from([{}, [("x", FloatDistribution(0.0, 1.0))], "x", 3, {3: FloatDistribution(0.0, 1.0)}])))
def test_a_search_space_the_learners_cannot_take_is_refused_naming_it(name, space):
    with pytest.raises(ValueError, match="search_space"):
        AgentSampler("best", search_space=space)


def registered(value) -> bool:
    return isinstance(value, str) and value.lower() in agents.names()


@settings(max_examples=30, deadline=None)
@given(learner=st.one_of(st.text(max_size=6), NOT_A_NUMBER).filter(lambda v: not registered(v)))
def test_a_learner_that_is_neither_registered_nor_a_factory_is_refused(learner):
    # NOT_A_NUMBER draws strings too ("SAC" once, which is registered): the filter covers both.
    with pytest.raises(ValueError, match="learner"):
        AgentSampler(learner)


@pytest.mark.parametrize("name, arg, value", OUT_OF_RANGE)
def test_a_learner_argument_out_of_its_range_is_refused_when_the_sampler_is_made(name, arg, value):
    with pytest.raises(ValueError, match=arg):
        AgentSampler(name, search_space=SPACE, **{arg: value})


def test_a_learner_that_reads_more_than_rewards_is_refused():
    with pytest.raises(ValueError, match="info"):
        AgentSampler(agents.BatchLeastSquares, search_space=SPACE)


def test_two_trials_sampled_at_once_do_not_both_step_aside():
    study = optuna.create_study(sampler=sampler())
    first, second = study.ask(), study.ask()  # both RUNNING, neither has its parameters yet
    frozen = {t.number: t for t in study.get_trials()}
    s = sampler()  # each sees the other running without parameters, as two workers do
    a = s.sample_relative(study, frozen[first.number], SPACE)
    b = s.sample_relative(study, frozen[second.number], SPACE)
    np.testing.assert_array_equal([list(a.values()), list(b.values())], native("best", 0, 2).actions)


def test_trials_completed_out_of_order_give_the_cached_learner_a_fresh_one_would_have():
    s = sampler()
    study = optuna.create_study(sampler=s)
    trials = [study.ask(fixed_distributions=SPACE) for _ in range(6)]
    for k in (0, 1, 2, 3, 5, 4):  # trial 5 before trial 4: the cache is no longer a prefix
        study.tell(trials[k], BOWL(np.array(list(trials[k].params.values()))))
        fresh = sampler()
        assert s.told(study) == fresh.told(study) and s.estimate(study) == fresh.estimate(study)
    study.ask()
    frozen = study.get_trials()[-1]
    assert s.sample_relative(study, frozen, SPACE) == sampler().sample_relative(study, frozen, SPACE)
