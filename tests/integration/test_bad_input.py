"""Bad input: clear errors, clipping that is reported, and finite penalties instead of NaN."""

import gymnasium as gym
import numpy as np
import pytest

from iac_gym.envs import TwoLinkISSEnv


@pytest.mark.parametrize("action", [[np.nan, 0.1], [0.2, np.inf], [-np.inf, -np.inf]])
def test_non_finite_action_raises(env, action):
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.array(action))


@pytest.mark.parametrize("action", [np.zeros(3), np.zeros((1, 2)), np.float32(0.3), []])
def test_wrong_shape_action_raises(env, action):
    with pytest.raises(ValueError, match=r"action must have shape \(2,\)"):
        env.step(action)


def test_non_numeric_action_raises(env):
    with pytest.raises(ValueError, match="action must be an array of 2 numbers"):
        env.step(["a", "b"])


def test_out_of_box_action_is_clipped_and_reported(env):
    info = env.step(np.array([1.7, -3.0]))[4]
    assert info["clipped"] is True
    np.testing.assert_array_equal(info["theta_hat"], [1.0, -1.0])
    assert info["J"] == env.step(np.array([1.0, -1.0]))[4]["J"]
    assert env.step(np.array([0.5, -0.5]))[4]["clipped"] is False


@pytest.mark.parametrize("kwargs, message", [
    (dict(m1=0.0), "m1 must be a positive finite number"),
    (dict(m2=-5.5), "m2 must be a positive finite number"),
    (dict(l1=0.0), "l1 must be a positive finite number"),
    (dict(l2=-1.1), "l2 must be a positive finite number"),
    (dict(lc1=np.nan), "lc1 must be a positive finite number"),
    (dict(I2=0.0), "I2 must be a positive finite number"),
    (dict(g=-9.8), "g must be a positive finite number"),
    (dict(gains=[(0.0, 5.0), (10.0, 5.0)]), "non-Hurwitz"),
    (dict(gains=[(10.0, 5.0), (10.0, -1.0)]), "non-Hurwitz"),
    (dict(gains=[(10.0, 5.0)]), "gains must be 2 sequences"),
    (dict(gains=[(10.0,), (10.0, 5.0)]), r"gains\[0\] must have 2 entries"),
    (dict(cost_weight=np.triu(np.ones((4, 4)))), "cost_weight must be symmetric positive semi-definite; it is not"),
    (dict(cost_weight=np.diag([1.0, 1.0, 1.0, -1.0])), "cost_weight must be symmetric positive semi-definite; its"),
    (dict(cost_weight=np.eye(3)), "cost_weight must be a 4x4 matrix"),
    (dict(cost_weight=np.full((4, 4), np.nan)), "cost_weight must be finite"),
    (dict(t_final=0.0), "t_final must be a positive finite number"),
    (dict(t_final=-2.0), "t_final must be a positive finite number"),
    (dict(t_final=np.inf), "t_final must be a positive finite number"),
    (dict(true_theta=(0.3,)), "true_theta must have 2 entries"),
    (dict(true_theta=(0.3, 0.6, 0.0)), "true_theta must have 2 entries"),
    (dict(true_theta=(0.3, np.nan)), "true_theta must be finite"),
    (dict(y_final=np.nan), "y_final must be finite"),
    (dict(y_final=(1.0, 1.0, 1.0)), "y_start and y_final must have one value per output"),
    (dict(y_final=1.0, reference=None), "a reference argument replaces it"),
    (dict(q_finall=1.0), "unknown argument .*'q_finall' \\(did you mean 'y_final'"),
    (dict(gravity="moon"), "gravity must be one of"),
    (dict(render_mode="human"), "render_mode must be None or one of"),
    (dict(divergence_penalty=0.0), "divergence_penalty must be a positive finite number"),
    (dict(rtol=0.0), "rtol must be a positive finite number"),
    (dict(noise_std=-0.1), "noise_std must be a finite number >= 0"),
    (dict(measurement_rate=0.0), "measurement_rate must be a positive number of Hz"),
])
def test_invalid_configuration_raises(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TwoLinkISSEnv(**kwargs)
    if "render_mode" not in kwargs:  # gym.make wraps unknown render modes itself (HumanRendering)
        with pytest.raises(ValueError, match=message):
            gym.make("TwoLinkISS-v0", **kwargs)


def test_diverged_trial_returns_finite_penalty():
    env = TwoLinkISSEnv(divergence_threshold=1e-3, divergence_penalty=5e3)
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(np.zeros(2))
    assert info["diverged"] is True and info["status"] == "diverged"
    assert reward == -5e3 and info["J"] == 5e3 and np.isfinite(reward)
    assert terminated is True and truncated is False
    # The same estimate within the threshold is an ordinary trial.
    assert TwoLinkISSEnv().simulate(np.zeros(2))["diverged"] is False


def test_step_budget_exhausted_is_reported_as_diverged():
    env = TwoLinkISSEnv(max_steps=5)
    info = env.simulate(np.zeros(2))
    assert info["diverged"] is True and info["status"] == "max_steps"
    assert info["J"] == env.iss_spec.divergence_penalty


def test_blow_up_is_caught_not_nan():
    """A plant whose true uncertainty is far outside anything the controller assumes."""
    env = TwoLinkISSEnv(true_theta=(1e9, -1e9), divergence_threshold=10.0)
    info = env.simulate(np.zeros(2))
    assert info["diverged"] is True and np.isfinite(info["J"])
    assert np.all(np.isfinite(info["max_abs_e"]))
