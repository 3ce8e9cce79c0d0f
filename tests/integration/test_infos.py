"""trial_costs reads the trials' J from any vector env's step infos: native, sync and async, wrapped or not."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from hypothesis import given, settings
from hypothesis import strategies as st

import iac_gym  # noqa: F401
from iac_gym.envs import trial_costs

N = 3
ACTIONS = np.array([[0.0, 0.0], [0.3, 0.6], [-0.5, 1.0]], dtype=np.float32)
KW = dict(noise_std=0.01)  # noisy costs: the seeding must agree across modes too


def single_env_costs(seed: int) -> np.ndarray:
    """J of ACTIONS[i] on a single env seeded seed + i, as every vector env seeds its sub-envs."""
    costs = []
    for i, a in enumerate(ACTIONS):
        env = gym.make("TwoLinkISS-v0", **KW)
        env.reset(seed=seed + i)
        costs.append(env.step(a)[4]["J"])
    return np.array(costs)


def vector_env(mode: str, same_step: bool, wrapped: bool):
    kwargs = dict(num_envs=N, **KW)
    if mode != "native":
        kwargs["vectorization_mode"] = mode
        if same_step:
            kwargs["vector_kwargs"] = {"autoreset_mode": AutoresetMode.SAME_STEP}
        if wrapped:
            kwargs["wrappers"] = [gym.wrappers.RecordEpisodeStatistics]
    return gym.make_vec("TwoLinkISS-v0", **kwargs)


def test_native_vector_env_final_info_layout():
    vec = vector_env("native", True, False)
    vec.reset(seed=4)
    _, rewards, *_, infos = vec.step(ACTIONS)
    assert "J" not in infos and "J" in infos["final_info"]
    costs = trial_costs(infos)
    np.testing.assert_array_equal(costs, -rewards)
    np.testing.assert_allclose(costs, single_env_costs(4), rtol=1e-12)
    assert trial_costs(infos, key="max_abs_e").shape == (N, 2)


def test_wrappers_need_a_vectorization_mode():
    with pytest.raises(gym.error.Error, match="wrappers"):
        gym.make_vec("TwoLinkISS-v0", num_envs=2, wrappers=[gym.wrappers.RecordEpisodeStatistics])


@pytest.mark.parametrize("mode", ["sync", "async"])
@pytest.mark.parametrize("wrapped", [False, True])
def test_default_next_step_mode_flat_layout_and_reset_steps(mode, wrapped):
    vec = vector_env(mode, False, wrapped)
    try:
        vec.reset(seed=4)
        _, rewards, *_, infos = vec.step(ACTIONS)
        assert "J" in infos and "final_info" not in infos  # NEXT_STEP: flat
        np.testing.assert_allclose(trial_costs(infos, N), single_env_costs(4), rtol=1e-12)
        np.testing.assert_array_equal(trial_costs(infos), -rewards)
        # The next step only resets the finished envs: no trial, reward 0, empty infos.
        _, rewards, *_, infos = vec.step(ACTIONS)
        assert np.all(rewards == 0)
        assert np.all(np.isnan(trial_costs(infos, N)))
        with pytest.raises(ValueError, match="pass num_envs"):
            trial_costs(infos)
    finally:
        vec.close()


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_same_step_mode_with_wrappers_matches_the_native_env(mode):
    vec = vector_env(mode, True, True)
    try:
        vec.reset(seed=4)
        for _ in range(2):  # every step runs the trials
            _, rewards, *_, infos = vec.step(ACTIONS)
            assert "J" in infos["final_info"]
            costs = trial_costs(infos, N)
            np.testing.assert_array_equal(costs, -rewards)
        native = vector_env("native", True, False)
        native.reset(seed=4)
        native.step(ACTIONS)
        np.testing.assert_allclose(costs, trial_costs(native.step(ACTIONS)[4]), rtol=1e-12)
    finally:
        vec.close()


def test_masked_entries_are_nan():
    infos = {"final_info": {"J": np.array([1.0, 0.0, 2.0]), "_J": np.array([True, False, True])},
             "_final_info": np.array([True, False, True])}
    np.testing.assert_array_equal(trial_costs(infos), [1.0, np.nan, 2.0])
    flat = {"J": np.array([0.0, 3.0]), "_J": np.array([False, True])}
    np.testing.assert_array_equal(trial_costs(flat, 2), [np.nan, 3.0])


@pytest.mark.parametrize("bad", [None, [], "J", 3, {"J": 1.0}, {"J": np.ones(3), "_J": np.ones(2, bool)},
                                 {"J": ["a", "b"]}, {"final_info": {"J": None}}])
def test_bad_infos_raise_value_error(bad):
    with pytest.raises(ValueError):
        trial_costs(bad)


@pytest.mark.parametrize("n", [0, -1, 1.5, "3", True, None])
def test_bad_num_envs_raise_value_error(n):
    infos = {"J": np.ones(3), "_J": np.ones(3, bool)}
    if n is None:
        assert trial_costs(infos, n).shape == (3,)
    else:
        with pytest.raises(ValueError, match="num_envs"):
            trial_costs(infos, n)
    with pytest.raises(ValueError, match="num_envs is 2"):
        trial_costs(infos, 2)


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.none(), st.integers(), st.floats(), st.text(), st.lists(st.integers()),
                 st.dictionaries(st.text(max_size=3), st.one_of(st.none(), st.integers(), st.text()))))
def test_any_invalid_infos_raise_value_error_only(bad):
    try:
        out = trial_costs(bad, 2)
    except ValueError:
        return
    assert isinstance(bad, dict) and out.shape[0] == 2  # a dict without "J": a step with no trial


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 1e6), st.booleans()), min_size=1, max_size=8), st.booleans())
def test_valid_infos_give_the_present_costs_and_nan_elsewhere(rows, same_step):
    values = np.array([v for v, _ in rows])
    mask = np.array([m for _, m in rows])
    layer = {"J": values, "_J": mask}
    infos = {"final_info": layer, "_final_info": mask} if same_step else layer
    out = trial_costs(infos, len(rows))
    np.testing.assert_array_equal(out[mask], values[mask])
    assert np.all(np.isnan(out[~mask]))
