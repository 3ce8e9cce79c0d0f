"""The paper's learners, and the recommended one, on TwoLinkISS-v0 with its defaults."""

import gymnasium as gym
import numpy as np
import pytest

import agents
import iac_gym  # noqa: F401

TRUTH = np.array([0.3, 0.6])


@pytest.fixture(scope="module")
def env():
    return gym.make("TwoLinkISS-v0")


def test_mes_with_the_paper_settings_converges(env):
    h = agents.run(agents.MES(env.action_space), env, 300)
    mean = h.estimates[250:300].mean(axis=0)
    assert np.all(np.abs(mean - TRUTH) < 0.02), mean
    # The paper's qualitative findings: theta_hat_1 converges first, and the dither never stops.
    first_close = [int(np.argmax(np.abs(h.estimates[:, i] - TRUTH[i]) < 0.05)) for i in range(2)]
    assert first_close[0] < first_close[1]
    assert np.ptp(h.actions[250:300, 0]) > 0.1  # +-a1 = 0.1 dither around the estimate
    assert h.costs[-50:].mean() < 0.02 * h.costs[0]


def test_mes_literal_late_phase_does_not_converge(env):
    h = agents.run(agents.MES(env.action_space, phase="literal"), env, 300)
    assert abs(h.estimates[250:300, 1].mean() - TRUTH[1]) > 0.2


def test_gpucb_with_the_paper_settings(env):
    h = agents.run(agents.GPUCB(env.action_space), env, 30)
    assert np.all(np.abs(h.estimates[-1] - TRUTH) <= 0.05), h.estimates[-1]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_best_learner_is_within_0_01_after_15_trials(env, seed):
    h = agents.run(agents.make("best", env.action_space, seed=seed), env, 15, seed=seed)
    assert np.all(np.abs(h.estimates[-1] - TRUTH) <= 0.01), h.estimates[-1]
