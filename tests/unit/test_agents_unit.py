"""Learners on cheap synthetic objectives: behaviour, the ask/tell contract, determinism."""

import numpy as np
import pytest
from bandits import FunctionBandit, quadratic, two_basins
from gymnasium import spaces

import agents

SB3 = ["ppo", "a2c", "sac", "td3"]


def test_mes_descends_a_quadratic_in_1d():
    env = FunctionBandit(quadratic([0.5]), 1)
    mes = agents.MES(env.action_space, a=(0.05,), omega=(7.0,), gain=5.0)
    h = agents.run(mes, env, 200)
    assert abs(h.estimates[-1][0] - 0.5) < 0.05
    assert abs(h.estimates[-1][0] - 0.5) < 0.2 * abs(0.0 - 0.5)


def test_mes_descends_a_quadratic_in_3d():
    center = np.array([0.4, -0.3, 0.2])
    env = FunctionBandit(quadratic(center), 3)
    mes = agents.MES(env.action_space, a=(0.05, 0.05, 0.05), omega=(7.0, 5.0, 3.0), gain=5.0)
    h = agents.run(mes, env, 400)
    start = np.linalg.norm(center)
    assert np.linalg.norm(h.estimates[-1] - center) < 0.2 * start
    assert np.linalg.norm(h.estimates[-50:].mean(axis=0) - center) < 0.1


def test_mes_stays_in_the_shallow_basin_while_gpucb_finds_the_global_minimum():
    env = FunctionBandit(two_basins, 2)
    mes = agents.MES(env.action_space, a=(0.05, 0.05), x0=(-0.4, -0.4), gain=5.0, washout=0.2)
    h_mes = agents.run(mes, env, 300)
    assert np.linalg.norm(h_mes.estimates[-1] - [-0.5, -0.5]) < 0.1  # a local minimum, not left
    gp = agents.GPUCB(env.action_space)  # the paper's settings
    h_gp = agents.run(gp, env, 40)
    assert np.linalg.norm(h_gp.estimates[-1] - [0.6, 0.5]) < 0.1  # the global basin
    assert two_basins(h_gp.estimates[-1]) < two_basins(np.array([-0.5, -0.5])) - 0.3


def test_mes_integrator_is_projected_onto_the_box_and_recovers_from_a_divergence_penalty():
    """Anti-windup: a penalty of 1e6 once threw x to (1.7e5, -2e4); projected, it stops at the
    bounds and MES descends back to the minimum."""
    env = FunctionBandit(quadratic([0.2, -0.1]), 2)
    mes = agents.MES(env.action_space, a=(0.05, 0.05), gain=5.0)
    mes.tell(mes.ask(), -1e6)
    assert mes.estimate.tolist() == [1.0, 1.0]  # both demodulating sines are 1 at k = 0
    h = agents.run(mes, env, 200)
    assert np.all(np.abs(h.estimates) <= 1)
    assert np.all(np.abs(h.estimates[-50:].mean(axis=0) - [0.2, -0.1]) < 0.01)


def test_mes_stays_finite_for_costs_and_gains_near_the_float_range():
    # The washout's running mean of costs of +-1e308 overflowed to inf - inf = NaN; a gain whose
    # step overflows times the first washed-out signal (exactly 0) gave inf * 0 = NaN.
    box = spaces.Box(-1.0, 1.0, (2,), np.float64)
    for kwargs, costs in (({"washout": 0.5}, [1e308, -1e308] * 3), ({"washout": 0.5, "gain": 1e308,
                                                                     "sample_period": 1e5}, [1.0, 2.0, 0.5])):
        mes = agents.MES(box, **kwargs)
        for J in costs:
            mes.tell(mes.ask(), -J)
        assert np.all(np.isfinite(mes.ask())) and np.all(np.isfinite(mes.estimate)), kwargs


def test_mes_refuses_a_dither_phase_step_beyond_its_bound_naming_sample_period():
    with pytest.raises(ValueError, match="sample_period"):
        agents.MES(spaces.Box(-1.0, 1.0, (2,), np.float64), sample_period=1e6).ask()  # 7e6 rad per trial


@pytest.mark.parametrize("name", ["mes", "gpucb", "quadgp"])
def test_on_a_box_without_zero_the_first_query_is_the_box_centre(name):
    # MES started at zeros (the paper's start on its symmetric box) and refused any box without 0.
    box = spaces.Box(np.array([0.0, 5.0, -3.0]), np.array([1.0, 6.0, -2.0]), dtype=np.float64)
    learner = agents.make(name, box, seed=0)
    first = learner.ask()
    np.testing.assert_array_equal(first, [0.5, 5.5, -2.5])
    learner.tell(first, -1.0)
    assert box.contains(learner.ask())


def test_random_search_estimate_is_best_seen():
    env = FunctionBandit(quadratic([0.2, -0.1]), 2)
    h = agents.run(agents.RandomSearch(env.action_space, seed=3), env, 40)
    for k in range(40):
        best = int(np.argmin(h.costs[: k + 1]))
        np.testing.assert_array_equal(h.estimates[k], h.actions[best])
    assert np.all(np.abs(h.actions) <= 1)


@pytest.mark.parametrize("name", SB3)
def test_sb3_smoke_run_respects_the_trial_budget(name):
    env = FunctionBandit(quadratic([0.2, -0.1]), 2)
    with agents.make(name, env.action_space, seed=0) as agent:
        h = agents.run(agent, env, 77)
        assert env.n_steps == 77 and h.actions.shape == (77, 2) and h.costs.shape == (77,)
        assert np.all(np.abs(h.actions) <= 1) and np.all(np.isfinite(h.estimates))
    assert not agent.trainer_.thread.is_alive()


@pytest.mark.parametrize("omega, message", [
    ((5.0, 5.0), "must be distinct"),
    ((2.0, 3.0, 5.0), "omega_i \\+ omega_j != omega_k"),
    ((2.0, 4.0), "omega_i \\+ omega_j != omega_k"),
    ((7.0, 7.0 + np.pi), "must be distinct"),  # the same sampled frequency at t_f = 2 s
    ((-1.0, 5.0), "positive"),
])
def test_mes_rejects_bad_frequencies(omega, message):
    space = FunctionBandit(quadratic(np.zeros(len(omega))), len(omega)).action_space
    mes = agents.MES(space, a=np.full(len(omega), 0.1), omega=omega)
    with pytest.raises(ValueError, match=message):
        mes.ask()


def test_mes_rejects_wrong_sizes_and_options():
    space = FunctionBandit(quadratic(np.zeros(3)), 3).action_space
    with pytest.raises(ValueError, match="one entry per parameter"):
        agents.MES(space, a=(0.1, 0.05)).ask()  # the paper's amplitudes are for 2 parameters
    with pytest.raises(ValueError, match="one entry per parameter"):
        agents.MES(space, omega=(7.0, 5.0)).ask()
    with pytest.raises(ValueError, match="phase must be one of"):
        agents.MES(FunctionBandit(quadratic(np.zeros(2)), 2).action_space, phase="late").ask()


def test_constructors_only_store_parameters():
    space = FunctionBandit(quadratic(np.zeros(2)), 2).action_space
    mes = agents.MES(space, a=[0.1, 0.05])
    assert mes.a == [0.1, 0.05] and not hasattr(mes, "x_")
    assert not hasattr(agents.GPUCB(space), "gp_")


def test_make_registry():
    space = FunctionBandit(quadratic(np.zeros(2)), 2).action_space
    assert isinstance(agents.make("best", space), type(agents.make(agents.BEST, space)))
    assert isinstance(agents.make("MES", space), agents.MES)
    assert isinstance(agents.make("gpucb", space), agents.GPUCB)
    assert agents.make("td3", space).algo == "TD3"
    with pytest.raises(ValueError, match="unknown learner 'cmaes'; registered: a2c, best"):
        agents.make("cmaes", space)
    with pytest.raises(ValueError, match="gymnasium.spaces.Box"):
        agents.make("random", "not a space").ask()


def test_batch_least_squares_accumulates_every_trial_and_is_exact_after_each():
    # Noiseless synthetic regressions x = Omega theta (filtered_lhs = filtered_regressor @ theta), of a
    # different length, time grid and excitation each trial: after every trial the estimate is the
    # truth, and the Gram matrix is the sum of the trials' trapezoid integrals of Omega^T Omega.
    from gymnasium import spaces
    from scipy.integrate import trapezoid

    rng = np.random.default_rng(3)
    truth = np.array([0.3, -0.45, 0.7])
    learner = agents.BatchLeastSquares(spaces.Box(-1.0, 1.0, (3,), np.float64))
    gram = np.zeros((3, 3))
    for trial in range(4):
        t = np.sort(rng.uniform(0.0, 2.0, 40 + 10 * trial))
        reg = rng.standard_normal((t.size, 2, 3)) * rng.uniform(0.1, 3.0, 3)
        learner.observe({"trajectory": {"t": t, "filtered_lhs": reg @ truth, "filtered_regressor": reg}})
        gram += trapezoid(np.einsum("tik,til->tkl", reg, reg), t, axis=0)
        np.testing.assert_allclose(learner.gram_, gram, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(learner.estimate, truth, rtol=0, atol=1e-9)
