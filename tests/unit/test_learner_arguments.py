"""The learners' arguments: a value of the wrong type or range raises ValueError naming it, at
the first ``ask`` (constructors only store their arguments), and ``agents.make`` / ``agents.run``
refuse what they cannot use before any trial."""

import inspect

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

import agents
from agents.registry import UnknownArgumentError

BOX = spaces.Box(-1.0, 1.0, (2,), np.float32)
NOT_A_NUMBER = st.one_of(st.none(), st.text(max_size=3), st.booleans(), st.just([1.0]), st.just({}),
                         st.sampled_from([float("nan"), float("inf"), 1j, np.bool_(True)]))

# (learner, argument, a value of the wrong range): every scalar argument of the three learners
OUT_OF_RANGE = [("quadgp", "n_init", 1), ("quadgp", "n_init", 2.5), ("quadgp", "kappa", -1.0),
                ("quadgp", "n_starts", 0), ("quadgp", "gp_restarts", -1), ("quadgp", "kappa_estimate", -0.5),
                ("gpucb", "length_scale", 0.0), ("gpucb", "noise_std", -1.0), ("gpucb", "delta", 1.0),
                ("gpucb", "grid_spacing", 0.0), ("gpucb", "n_candidates", 0), ("gpucb", "max_grid", 0),
                ("mes", "sample_period", 0.0), ("mes", "gain", -1.0), ("mes", "washout", 1.5),
                ("mes", "dither_decay", 0.0),
                # the upper ends: work and memory per call are bounded up front
                ("quadgp", "n_init", 10_001), ("quadgp", "n_starts", 101), ("quadgp", "gp_restarts", 101),
                ("gpucb", "noise_std", 1.1e100), ("gpucb", "n_candidates", 10**6 + 1), ("gpucb", "max_grid", 10**6 + 1)]
SCALARS = sorted({(name, arg) for name, arg, _ in OUT_OF_RANGE})


@pytest.mark.parametrize("name, arg, value", OUT_OF_RANGE)
def test_an_argument_out_of_its_range_is_refused_naming_it(name, arg, value):
    learner = agents.make(name, BOX, seed=0, **{arg: value})  # stored only
    with pytest.raises(ValueError, match=arg):
        learner.ask()


@settings(max_examples=40, deadline=None)
@given(case=st.sampled_from(SCALARS), value=NOT_A_NUMBER)
def test_an_argument_of_the_wrong_type_is_refused_naming_it(case, value):
    name, arg = case
    if value is None and arg in ("n_init", "n_candidates", "washout"):
        return  # None: the documented default
    with pytest.raises(ValueError, match=arg):
        agents.make(name, BOX, seed=0, **{arg: value}).ask()


@settings(max_examples=30, deadline=None)
@given(name=st.sampled_from(agents.names()), seed=st.one_of(st.floats(), st.text(max_size=2), st.booleans(),
                                                            st.integers(max_value=-1)))
def test_a_seed_other_than_none_or_a_natural_number_is_refused(name, seed):
    with pytest.raises(ValueError, match="seed"):
        agents.make(name, BOX, seed=seed).ask()


@pytest.mark.parametrize("name", ["gpucb", "mes"])
@pytest.mark.parametrize("x0", [[5.0, 5.0], [float("nan"), 0.0], "ab", [0.1, 0.2, 0.3]])
def test_an_initial_point_outside_the_box_or_malformed_is_refused_naming_x0(name, x0):
    with pytest.raises(ValueError, match="x0"):
        agents.make(name, BOX, seed=0, x0=x0).ask()


@pytest.mark.parametrize("space", [spaces.Discrete(3), spaces.MultiBinary(2), "box"])
def test_a_space_other_than_a_box_is_refused_with_a_value_error(space):
    with pytest.raises(ValueError, match="action_space"):
        agents.make("random", space, seed=0).ask()


@pytest.mark.parametrize("name", [None, 3, ["best"]])
def test_make_refuses_a_name_that_is_not_a_string(name):
    with pytest.raises(ValueError, match="name"):
        agents.make(name, BOX)


@pytest.mark.parametrize("n_trials", [1.5, None, float("nan"), 10**30, 0, "3", True])
def test_run_refuses_a_bad_trial_count_before_any_trial(n_trials):
    env = gym.make("TwoLinkISS-v0")
    with pytest.raises(ValueError, match="n_trials"):
        agents.run(agents.make("random", env.action_space, seed=0), env, n_trials)


@pytest.mark.parametrize("seed", ["x", -1, 1.5])
def test_run_refuses_a_bad_seed(seed):
    env = gym.make("TwoLinkISS-v0")
    with pytest.raises(ValueError, match="seed"):
        agents.run(agents.make("random", env.action_space, seed=0), env, 2, seed=seed)


def test_credible_region_takes_a_numpy_level():
    box = spaces.Box(-1.0, 1.0, (1,), np.float32)
    learner = agents.QuadGP(box, seed=0)
    for _ in range(6):
        a = learner.ask()
        learner.tell(a, -float((a[0] - 0.2) ** 2))
    region = learner.credible_region(np.float32(0.9), n_samples=50, n_points=50)
    assert region is not None


def test_a_gpucb_batch_larger_than_its_candidate_set_is_refused_and_a_full_one_is_distinct():
    learner = agents.GPUCB(spaces.Box(-1.0, 1.0, (1,), np.float32), seed=0, grid_spacing=0.5)  # 5 candidates
    with pytest.raises(ValueError, match="at most the 5 points"):
        learner.ask(7)
    batch = learner.ask(5)
    assert len(np.unique(batch, axis=0)) == 5


@settings(max_examples=60, deadline=None)
@given(case=st.sampled_from(SCALARS), value=st.one_of(st.integers(-10**12, 10**12),
                                                      st.floats(allow_nan=False, allow_infinity=False),
                                                      st.sampled_from([1e-300, 1e300, -1e300])))
@example(case=("mes", "sample_period"), value=1.2841e307)  # drawn once: the dither's phase overflowed to a NaN
def test_any_number_is_either_refused_naming_it_or_runs_finite(case, value):
    # Every scalar argument at any finite value, the extremes included (an integer argument given a
    # float is refused naming it): refused with a ValueError naming it, or three trials on a bowl
    # whose queries and estimate are finite points of the box.
    name, arg = case
    learner = agents.make(name, BOX, seed=0, **{arg: value})
    try:
        for _ in range(3):
            x = learner.ask()
            learner.tell(x, -float(np.sum((np.asarray(x, dtype=np.float64) - 0.3) ** 2)))
    except ValueError as error:
        assert arg in str(error), error
        return
    for point in (x, learner.estimate):
        assert np.all(np.isfinite(point)) and BOX.contains(np.asarray(point, dtype=np.float32)), point


@pytest.mark.parametrize("name, misspelt, meant", [("best", "kapa", "kappa"), ("gpucb", "noise", "noise_std"),
                                                    ("mes", "omga", "omega"), ("ppo", "hyperparameter",
                                                                                "hyperparameters")])
def test_a_misspelt_argument_is_refused_naming_the_closest_valid_ones(name, misspelt, meant):
    # Was the learner's plain TypeError, "__init__() got an unexpected keyword argument 'kapa'".
    with pytest.raises(UnknownArgumentError) as refused:
        agents.make(name, BOX, seed=0, **{misspelt: 1.0})
    assert isinstance(refused.value, TypeError) and isinstance(refused.value, ValueError)
    assert f"unknown argument of learner {name!r}: {misspelt!r} (did you mean {meant!r}?)" in str(refused.value)


@settings(max_examples=40, deadline=None)
@given(name=st.sampled_from(agents.names()), argument=st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,14}", fullmatch=True))
def test_any_argument_a_learner_does_not_take_is_refused_naming_it(name, argument):
    key = agents.BEST if name == "best" else name
    taken = set(inspect.signature(agents.registry._REGISTRY[key]).parameters)
    assume(argument not in taken)
    with pytest.raises(UnknownArgumentError, match=f"unknown argument of learner {name!r}: {argument!r}"):
        agents.make(name, BOX, seed=0, **{argument: 1.0})
