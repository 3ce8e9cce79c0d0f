"""The step and vector-env contracts on every registered id and on a spec of a user's own system.

The properties (hypothesis) of ``test_env_contract.py`` for ``TwoLinkISS-v0``, for any d: an
action that is not d finite real numbers raises ``ValueError`` naming it; any d finite reals give
a finite reward <= 0 and ``theta_hat`` = the action clipped to the box, with ``clipped`` telling
whether it was; the same, batched, on the vector env; a bad seed raises ``ValueError``.
"""

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from toy_systems import toy_spec

import iac_gym
from iac_gym.envs import ISSBanditEnv, ISSBanditVectorEnv

CASES = [*iac_gym.ENV_IDS, "toy spec"]
PROPERTY = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
NOT_A_REAL = st.one_of(st.none(), st.text(max_size=3), st.booleans(), st.complex_numbers(min_magnitude=1e-3),
                       st.sampled_from([float("nan"), float("inf"), -float("inf"), 10**400, {}, object(), "0.5",
                                        b"1", np.datetime64("2020-01-01"), [0.1], np.bool_(True)]))


def single(case: str) -> gym.Env:
    return ISSBanditEnv(toy_spec()) if case == "toy spec" else gym.make(case).unwrapped


def vector(case: str, n: int) -> ISSBanditVectorEnv:
    return ISSBanditVectorEnv(n, spec=toy_spec()) if case == "toy spec" else gym.make_vec(case, num_envs=n)


@pytest.fixture(scope="module", params=CASES)
def env(request) -> gym.Env:
    e = single(request.param)
    e.reset(seed=0)
    return e


@pytest.fixture(scope="module", params=CASES)
def vec(request) -> ISSBanditVectorEnv:
    v = vector(request.param, 2)
    v.reset(seed=0)
    return v


def bad_actions(d: int):
    """Anything but d finite reals: a wrong length, a bad entry anywhere, a wrong shape."""
    wrong_length = st.integers(0, 2 * d + 1).filter(lambda n: n != d).map(lambda n: [0.1] * n)
    bad_entry = st.tuples(st.integers(0, d - 1), NOT_A_REAL).map(
        lambda c: [c[1] if i == c[0] else 0.1 for i in range(d)])
    return st.one_of(wrong_length, bad_entry, st.just(np.zeros((d, 1))), st.just(np.zeros((1, d))), NOT_A_REAL)


@PROPERTY
@given(data=st.data())
def test_step_refuses_anything_but_d_finite_reals(env, data):
    action = data.draw(bad_actions(env.action_space.shape[0]))
    with pytest.raises(ValueError, match="action"):
        env.step(action)


@PROPERTY
@given(data=st.data())
def test_step_accepts_any_d_finite_reals_and_clips_them(env, data):
    d = env.action_space.shape[0]
    action = data.draw(st.lists(st.floats(-1e300, 1e300), min_size=d, max_size=d))
    _, reward, terminated, truncated, info = env.step(action)
    a = np.asarray(action, dtype=np.float64)
    clipped = np.clip(a, env.action_space.low, env.action_space.high)
    assert np.isfinite(reward) and reward <= 0 and terminated and not truncated
    np.testing.assert_array_equal(info["theta_hat"], clipped)
    assert info["clipped"] == bool(np.any(clipped != a))


@PROPERTY
@given(data=st.data())
def test_vector_step_refuses_a_bad_entry_anywhere(vec, data):
    d = vec.single_action_space.shape[0]
    row, col = data.draw(st.integers(0, 1)), data.draw(st.integers(0, d - 1))
    actions = [[0.1] * d for _ in range(2)]
    actions[row][col] = data.draw(NOT_A_REAL)
    with pytest.raises(ValueError, match="action"):
        vec.step(actions)


@PROPERTY
@given(data=st.data())
def test_vector_step_accepts_finite_reals_and_clips_them(vec, data):
    d = vec.single_action_space.shape[0]
    actions = np.array(data.draw(st.lists(st.lists(st.floats(-1e300, 1e300), min_size=d, max_size=d),
                                          min_size=2, max_size=2)))
    _, rewards, terminated, _, infos = vec.step(actions)
    infos = infos["final_info"]  # each trial ends its one-step episode
    clipped = np.clip(actions, vec.single_action_space.low, vec.single_action_space.high)
    assert np.all(np.isfinite(rewards)) and np.all(rewards <= 0) and np.all(terminated)
    np.testing.assert_array_equal(infos["theta_hat"], clipped)
    np.testing.assert_array_equal(infos["clipped"], np.any(clipped != actions, axis=1))


@PROPERTY
@given(seed=st.one_of(st.floats(allow_nan=True), st.text(max_size=3), st.booleans(), st.integers(max_value=-1),
                      st.complex_numbers(), st.lists(st.integers(0, 9), min_size=3, max_size=3)))
def test_vector_reset_refuses_bad_seeds(vec, seed):
    with pytest.raises(ValueError, match="seed"):
        vec.reset(seed=seed)


@pytest.mark.parametrize("case", CASES)
def test_the_single_env_agrees_with_the_vector_env(case):
    """The same estimates give the same rewards in the single and the vector env of each case."""
    env, vec = single(case), vector(case, 3)
    env.reset(seed=1)
    vec.reset(seed=1)
    actions = np.random.default_rng(0).uniform(-1.2, 1.2, (3, env.action_space.shape[0]))
    rewards = vec.step(actions)[1]
    np.testing.assert_array_equal(rewards, [env.step(a)[1] for a in actions])
