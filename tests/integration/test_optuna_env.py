"""On TwoLinkISS-v0, a study with ``AgentSampler("best", seed=s)`` asks exactly the points of
``agents.run(agents.make("best", space, seed=s), env, 12, seed=s)``, and so ends at the same
estimate, as accurate: the objective is one ``env.step`` with the trial's parameters as the
action, its value ``-reward`` (J)."""

import gymnasium as gym
import numpy as np
import optuna
import pytest
from optuna.distributions import FloatDistribution

import agents
import iac_gym  # noqa: F401
from agents.optuna import AgentSampler

TRUTH = np.array([0.3, 0.6])  # the id's true (D1, D2), never shown to the learner
N = 12


@pytest.mark.parametrize("seed", [0, 1])
def test_a_study_on_the_arm_asks_the_points_agents_run_asks_and_is_as_accurate(seed):
    env = gym.make("TwoLinkISS-v0")
    history = agents.run(agents.make("best", env.action_space, seed=seed), env, N, seed=seed)

    env = gym.make("TwoLinkISS-v0")
    env.reset(seed=seed)
    box = env.action_space
    space = {f"D{i + 1}": FloatDistribution(float(lo), float(hi)) for i, (lo, hi) in enumerate(zip(box.low, box.high))}

    def objective(trial):
        action = np.array([trial.suggest_float(name, d.low, d.high) for name, d in space.items()], dtype=box.dtype)
        _, reward, *_ = env.step(action)
        return -float(reward)

    sampler = AgentSampler("best", seed=seed, search_space=space, dtype=box.dtype.name)
    study = optuna.create_study(sampler=sampler)
    study.optimize(objective, n_trials=N)

    asked = np.array([[t.params[name] for name in space] for t in study.trials])
    np.testing.assert_array_equal(asked, history.actions)
    np.testing.assert_array_equal([t.value for t in study.trials], history.costs)
    estimate = np.array(list(sampler.estimate(study).values()))
    np.testing.assert_array_equal(estimate, history.estimates[-1])
    # the accuracy both reach (measured 4.5e-4 and 7.9e-4 for seeds 0 and 1), with a margin of 12x
    assert np.max(np.abs(estimate - TRUTH)) < 0.01, estimate
