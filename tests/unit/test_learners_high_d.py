"""Learners on d > 2: MES's frequency choice and GP-UCB's candidate set."""

import gymnasium as gym
import numpy as np
import pytest
from bandits import FunctionBandit, quadratic

import agents
from agents.mes import check_frequencies, choose_frequencies


@pytest.mark.parametrize("d", [1, 2, 3, 4, 9, 10])
def test_mes_chooses_d_frequencies_meeting_the_paper_conditions(d):
    omega = choose_frequencies(d, 2.0)
    assert omega.shape == (d,) and len(set(omega.tolist())) == d
    check_frequencies(omega, 2.0, tol=0.05)  # distinct, no omega_i + omega_j = omega_k, sampled too
    folded = np.abs(np.angle(np.exp(2j * omega)))
    sums = np.abs(np.angle(np.exp(1j * (folded[:, None] + folded[None, :]))))
    assert np.min(np.abs(sums[..., None] - folded[None, None, :])) >= 0.05


def test_mes_keeps_the_paper_frequencies_for_two_parameters():
    mes = agents.MES(gym.spaces.Box(-1, 1, (2,), np.float32))
    mes.ask()
    np.testing.assert_array_equal(mes.omega_, [7.0, 5.0])
    np.testing.assert_array_equal(mes.a_, [0.1, 0.05])
    np.testing.assert_array_equal(choose_frequencies(2, 2.0), [7.0, 5.0])


def test_mes_says_when_no_frequencies_can_be_found():
    with pytest.raises(ValueError, match="found only 2 of 3 dither frequencies"):
        choose_frequencies(3, 2.0, candidates=[7.0, 5.0, 14.0])  # 7 + 7 = 14
    with pytest.raises(ValueError, match="omega_i \\+ omega_j != omega_k"):
        agents.MES(gym.spaces.Box(-1, 1, (3,), np.float32), omega=(1.0, 2.0, 3.0)).ask()


def test_mes_on_four_parameters_descends_a_quadratic():
    env = FunctionBandit(quadratic([0.3, -0.2, 0.1, 0.4]), 4)
    h = agents.run(agents.MES(env.action_space, gain=5.0), env, 400)
    assert np.linalg.norm(h.estimates[-1] - [0.3, -0.2, 0.1, 0.4]) < 0.5 * np.linalg.norm([0.3, -0.2, 0.1, 0.4])


def test_gpucb_uses_a_random_candidate_set_when_the_grid_is_too_large():
    two = agents.GPUCB(gym.spaces.Box(-1, 1, (2,), np.float32))
    two.ask()
    assert two.candidate_set_ == "grid" and len(two.candidates_) == 101 ** 2
    four = agents.GPUCB(gym.spaces.Box(-1, 1, (4,), np.float32), seed=0)
    four.ask()
    assert four.candidate_set_ == "random" and four.candidates_.shape == (10_000, 4)
    assert np.all(np.abs(four.candidates_) <= 1)
    env = FunctionBandit(quadratic([0.3, -0.2, 0.1, 0.4]), 4)
    agent = agents.GPUCB(env.action_space, seed=0)
    h = agents.run(agent, env, 10, seed=0)
    members = {tuple(np.float32(c)) for c in agent.candidates_}
    assert all(tuple(a.astype(np.float32)) in members for a in h.actions[1:])  # queries come from D'
    assert len({tuple(a) for a in h.actions}) == 10
