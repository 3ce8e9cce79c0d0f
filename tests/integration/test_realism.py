"""Closer to a real robot: sampled-data control, torque limits, drifting truths, the episodic task.

References share no code with the kernel: the held-torque ODE is written here in plain numpy from
``iac_gym.paper_model``'s paper equations and solved with scipy's Radau.
"""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import scipy.integrate
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from hypothesis import given, settings
from hypothesis import strategies as st

import agents
import iac_gym  # noqa: F401
from iac_gym.envs import TwoLinkISSAdaptEnv
from iac_gym.envs.drift import TRUTH_STREAM, RandomDraw, RandomWalk, StepChange
from iac_gym.paper_model import PAPER, robot_matrices

ZERO = np.zeros(2)


def arm(**kwargs):
    return gym.make("TwoLinkISS-v0", **kwargs).unwrapped


# ---- sampled-data control ----------------------------------------------------------------------

def test_sampled_J_converges_to_the_continuous_one_at_first_order():
    """A zero-order hold is a first-order approximation of the continuous law: halving the hold
    interval halves J's error (measured order within 0.1 of 1), and at 16 kHz J is within 1e-3."""
    J_cont = arm(max_steps=10**6).simulate(ZERO)["J"]
    rates = (4000.0, 8000.0, 16000.0)
    err = np.array([abs(arm(control_rate=r, max_steps=10**6).simulate(ZERO)["J"] - J_cont) for r in rates])
    orders = np.log(err[:-1] / err[1:]) / np.log(2.0)
    assert np.all(np.abs(orders - 1.0) < 0.1), orders
    assert err[-1] < 1e-3 * J_cont


def test_a_slow_controller_loses_the_continuous_stability():
    """The robust term's fast mode (about 3e3 1/s) is beyond a 1 kHz hold: the loop diverges there."""
    assert arm(control_rate=1000.0).simulate(ZERO)["diverged"]
    assert not arm(control_rate=2000.0).simulate(ZERO)["diverged"]


def held_torque_reference(xi0, tau, t0, t1, E):
    """xi at t1 from xi0 at t0 under the constant torque tau: the arm q'' = H^-1 (tau - C q' - G) - E G."""
    def f(t, x):
        q, qd = x[[0, 2]], x[[1, 3]]
        H, C, G = robot_matrices(q, qd, PAPER)
        qdd = np.linalg.solve(H, tau - C @ qd - G) - E @ G
        return [qd[0], qdd[0], qd[1], qdd[1]]

    sol = scipy.integrate.solve_ivp(f, (t0, t1), xi0, method="Radau", rtol=1e-12, atol=1e-13)
    assert sol.success
    return sol.y[:, -1]


@pytest.mark.parametrize("rate, noise_in_loop", [(2000.0, False), (5000.0, True)])
def test_each_hold_interval_agrees_with_radau_of_the_held_torque_ode(rate, noise_in_loop):
    env = arm(control_rate=rate, noise_in_loop=noise_in_loop, noise_std=1e-3 if noise_in_loop else 0.0,
              rtol=1e-10, atol=1e-12)
    env.reset(seed=0)
    tr = env.simulate(np.array([-0.2, 0.1]), record=True)["trajectory"]
    t, xi = tr["t"], np.column_stack([tr["q"][:, 0], tr["q_dot"][:, 0], tr["q"][:, 1], tr["q_dot"][:, 1]])
    dt = 1.0 / rate
    for k in (0, 1, 500, int(1.5 * rate)):
        i0 = np.flatnonzero(np.abs(t - k * dt) < 1e-12)[-1]  # the record after the sample: the new torque
        i1 = np.flatnonzero(np.abs(t - (k + 1) * dt) < 1e-12)[0]  # the interval's end, before the next sample
        assert np.all(tr["tau"][i0:i1] == tr["tau"][i0])  # held
        ref = held_torque_reference(xi[i0], tr["tau"][i0], t[i0], t[i1], env.iss_spec.E(env.true_theta))
        np.testing.assert_allclose(xi[i1], ref, rtol=1e-8, atol=1e-10)


def gap(times, sorted_times):
    """The distance of each of times to the nearest of sorted_times."""
    i = np.clip(np.searchsorted(sorted_times, times), 1, len(sorted_times) - 1)
    return np.minimum(np.abs(times - sorted_times[i - 1]), np.abs(times - sorted_times[i]))


@pytest.mark.parametrize("rate", [3333.4, 2500.6])
def test_a_rate_that_does_not_divide_t_final_holds_for_t_final_over_the_rounded_count(rate):
    # t_final * rate is not whole: the trial holds round(t_final * rate) intervals of t_final / that
    # count each, the last ending at t_final; the torque changes at those sample times and nowhere else.
    env = arm(control_rate=rate)
    env.reset(seed=0)
    tr = env.simulate(np.array([-0.2, 0.1]), record=True)["trajectory"]
    t, tau = tr["t"], tr["tau"]
    t_final = env.iss_spec.t_final
    assert abs(t_final * rate - round(t_final * rate)) > 0.1  # the case at hand
    grid = np.arange(round(t_final * rate) + 1) * (t_final / round(t_final * rate))
    assert gap(grid, t).max() < 1e-12, gap(grid, t).max()  # every sample time is recorded
    changed = np.flatnonzero(np.any(tau[1:] != tau[:-1], axis=1)) + 1  # the first record of a new torque
    assert len(changed) > 0.9 * len(grid)
    assert gap(t[changed], grid).max() < 1e-12, gap(t[changed], grid).max()
    assert t[-1] == pytest.approx(t_final, abs=1e-12)


def test_noise_in_the_loop_changes_the_trial_and_is_seeded():
    base = dict(control_rate=5000.0, noise_std=1e-2)
    J_exact = arm(**base).simulate(ZERO)["J_noiseless"]
    env = arm(noise_in_loop=True, **base)
    runs = []
    for seed in (0, 0, 1):
        env.reset(seed=seed)
        runs.append(env.simulate(ZERO)["J_noiseless"])
    assert runs[0] == runs[1] != runs[2]
    assert abs(runs[0] - J_exact) > 1e-6 * J_exact


# ---- torque limits -----------------------------------------------------------------------------

@pytest.mark.parametrize("control_rate", [None, 5000.0])
def test_torques_never_exceed_tau_max(control_rate):
    limit = np.array([1000.0, 300.0])
    env = arm(input_limit=limit, control_rate=control_rate)
    info = env.simulate(ZERO, record=True)
    tau = info["trajectory"]["tau"]
    assert np.all(np.abs(tau) <= limit)
    assert np.any(np.abs(tau) == limit)
    assert 0.05 < info["saturated_fraction"] < 0.5
    assert info["J"] > 10 * arm().simulate(ZERO)["J"]  # the ISS bound is lost while saturated


@pytest.mark.parametrize("theta", [ZERO, np.array([0.9, -0.7]), np.array([0.3, 0.6])])
def test_a_limit_above_every_torque_is_bitwise_the_unlimited_trial(theta):
    free = arm().simulate(theta, record=True)
    peak = np.abs(free["trajectory"]["tau"]).max(axis=0)
    limited = arm(input_limit=1.01 * peak).simulate(theta, record=True)
    noisy = [arm(noise_std=0.01, **kw) for kw in ({}, {"input_limit": 1.01 * peak})]
    for env in noisy:
        env.reset(seed=3)
    assert noisy[0].simulate(theta)["J"] == noisy[1].simulate(theta)["J"]  # the measured cost too
    assert limited["saturated_fraction"] == 0.0
    for key in ("J", "n_steps", "final_e", "max_abs_e_dot"):
        assert np.array_equal(limited[key], free[key]), key
    for key in ("t", "q", "tau", "cost"):
        assert np.array_equal(limited["trajectory"][key], free["trajectory"][key]), key


def test_the_vector_env_reports_the_saturated_fraction_of_each_trial():
    thetas = np.array([[0.0, 0.0], [0.3, 0.6], [-0.5, 0.5]])
    vec = gym.make_vec("TwoLinkISS-v0", num_envs=3, input_limit=(1000.0, 300.0), control_rate=4000.0)
    vec.reset(seed=0)
    info = vec.step(thetas.astype(np.float32))[4]["final_info"]
    env = arm(input_limit=(1000.0, 300.0), control_rate=4000.0)
    for i, theta in enumerate(thetas.astype(np.float32)):
        single = env.simulate(theta)
        assert info["saturated_fraction"][i] == single["saturated_fraction"] and info["J"][i] == single["J"]


# ---- drifting truths ---------------------------------------------------------------------------

def truths_seen(env, n, seed, options=None):
    env.reset(seed=seed, options=options)
    out = []
    for _ in range(n):
        env.step(np.zeros(2, dtype=np.float32))
        out.append(env.true_theta)
        env.reset()
    return np.array(out)


def test_step_change_gives_the_stated_truths_and_costs():
    env = arm(truth_schedule=StepChange(3, (-0.4, 0.2)))
    seen = truths_seen(env, 6, seed=5)
    np.testing.assert_array_equal(seen, [[0.3, 0.6]] * 3 + [[-0.4, 0.2]] * 3)
    env.reset(seed=1)  # a seeded reset restarts the schedule
    rewards = [env.step(np.zeros(2, dtype=np.float32))[1] for _ in range(4)]
    assert rewards[:3] == [-arm().simulate(ZERO)["J"]] * 3
    assert rewards[3] == -arm(true_theta=(-0.4, 0.2)).simulate(ZERO)["J"]


def test_random_walk_and_draws_follow_their_generator_per_seed():
    low, high = -np.ones(2), np.ones(2)
    for seed in (0, 7):
        rng = np.random.default_rng((seed, TRUTH_STREAM))
        expected = [np.array([0.3, 0.6])]
        for _ in range(4):
            expected.append(np.clip(expected[-1] + 0.2 * rng.standard_normal(2), low, high))
        np.testing.assert_array_equal(truths_seen(arm(truth_schedule=RandomWalk(0.2)), 5, seed), expected)
        rng = np.random.default_rng((seed, TRUTH_STREAM))
        draws = [rng.uniform([-0.5, 0.0], [0.5, 1.0]) for _ in range(4)]
        env = arm(truth_schedule=RandomDraw([-0.5, 0.0], [0.5, 1.0]))
        np.testing.assert_array_equal(truths_seen(env, 4, seed), draws)
    a, b = (truths_seen(arm(truth_schedule=RandomWalk(0.2)), 3, s) for s in (0, 1))
    assert not np.array_equal(a, b)


def test_reset_options_set_the_truth():
    env = arm()
    env.reset(seed=0, options={"true_theta": (-0.2, 0.4)})
    r = env.step(np.zeros(2, dtype=np.float32))[1]
    assert r == -arm(true_theta=(-0.2, 0.4)).simulate(ZERO)["J"]
    env.reset()
    assert np.array_equal(env.true_theta, [-0.2, 0.4])  # kept until changed
    walk = arm(truth_schedule=RandomWalk(0.1))
    assert truths_seen(walk, 1, seed=3, options={"true_theta": (0.0, -0.5)})[0].tolist() == [0.0, -0.5]
    with pytest.raises(ValueError, match="true_theta"):
        env.reset(options={"true_theta": (1.0, "x")})


def test_a_drifting_vector_env_is_refused():
    with pytest.raises(ValueError, match="truth_schedule"):
        gym.make_vec("TwoLinkISS-v0", num_envs=2, truth_schedule=RandomWalk(0.1))


# ---- forgetting --------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["gpucb", "best"])
def test_a_window_fits_on_the_last_observations_only(name):
    space = gym.spaces.Box(-1, 1, (2,), np.float32)
    rng = np.random.default_rng(0)
    learner = agents.make(name, space, seed=0, window=7)
    for _ in range(10):
        x = learner.ask()
        learner.tell(x, -float(rng.uniform()))
    learner.estimate  # noqa: B018  (fits the GP-UCB posterior)
    if name == "gpucb":
        fitted, recent = learner.box_.to_box(learner.gp_.X_), np.array(learner.X_[-7:])
    else:  # QuadGP's surrogate holds its points on the unit cube
        fitted, recent = learner.model_.X_, np.array(learner.U_[-7:])
    assert fitted.shape == (7, 2)
    np.testing.assert_allclose(fitted, recent, rtol=0, atol=1e-15)


@pytest.mark.parametrize("name", ["gpucb", "best"])
@given(window=st.one_of(st.integers(max_value=0), st.floats(), st.text(max_size=3), st.booleans()))
@settings(max_examples=20, deadline=None)
def test_an_invalid_window_raises(name, window):
    learner = agents.make(name, gym.spaces.Box(-1, 1, (2,), np.float32), window=window)
    with pytest.raises(ValueError, match="window"):
        learner.ask()


# ---- the options' contracts --------------------------------------------------------------------

BAD = st.one_of(st.none(), st.text(max_size=3), st.complex_numbers(), st.just(float("nan")),
                st.just(-1.0), st.just(0.0), st.just(float("inf")), st.lists(st.floats(), max_size=3))


@given(value=BAD)
@settings(max_examples=40, deadline=None)
def test_invalid_control_rate_raises(value):
    if value is None:
        return  # None is the default (continuous)
    with pytest.raises(ValueError, match="control_rate"):
        arm(control_rate=value)


@given(value=st.one_of(BAD, st.just([1.0, -2.0]), st.just([1.0, 2.0, 3.0])))
@settings(max_examples=40, deadline=None)
def test_invalid_input_limit_raises(value):
    limits = np.asarray(value, dtype=object)
    if value is None or (limits.size in (1, 2) and all(isinstance(v, float) and v > 0 for v in limits.ravel())):
        return  # None: no limit; one or two positive numbers (inf: no limit) are valid
    with pytest.raises(ValueError, match="input_limit"):
        arm(input_limit=value)


@pytest.mark.parametrize("kwargs, match", [
    (dict(noise_in_loop=True), "noise_in_loop"), (dict(noise_in_loop="yes", control_rate=1e3), "noise_in_loop"),
    (dict(truth_schedule="walk"), "truth_schedule"),
    (dict(truth_schedule=StepChange(2, (0.1, 0.2, 0.3))), "StepChange"),
    (dict(truth_schedule=RandomDraw([0.0], [1.0])), "RandomDraw")])
def test_invalid_realism_options_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        arm(**kwargs)


@given(std=st.one_of(st.floats(max_value=0.0), st.just(float("nan")), st.text(max_size=2)),
       trial=st.one_of(st.integers(max_value=-1), st.floats(allow_nan=True).filter(lambda x: x != int(x) if
                                                                                 np.isfinite(x) else True)))
@settings(max_examples=30, deadline=None)
def test_invalid_schedules_raise(std, trial):
    with pytest.raises(ValueError, match="std"):
        RandomWalk(std)
    with pytest.raises(ValueError, match="trial"):
        StepChange(trial, (0.0, 0.0))


@given(estimate=st.tuples(st.floats(-1, 1), st.floats(-1, 1)), rate=st.sampled_from([2000.0, 3000.0]),
       limit=st.floats(50.0, 5000.0))
@settings(max_examples=8, deadline=None)
def test_valid_options_give_finite_costs(estimate, rate, limit):
    info = arm(control_rate=rate, input_limit=limit).simulate(np.array(estimate))
    assert np.isfinite(info["J"]) and 0.0 <= info["saturated_fraction"] <= 1.0


# ---- the episodic adaptation task --------------------------------------------------------------

def test_the_episodic_env_passes_both_checkers():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(gym.make("TwoLinkISSAdapt-v0", n_trials=3).unwrapped)
        sb3_checker.check_env(gym.make("TwoLinkISSAdapt-v0", n_trials=3))


def test_an_episode_is_K_trials_of_the_bandit_at_the_drawn_truth():
    env = TwoLinkISSAdaptEnv(n_trials=3)
    obs, info = env.reset(seed=4)
    truth = env.true_theta
    assert np.all(obs == 0) and info == {} and np.all(np.abs(truth) <= 1)
    bandit = arm(true_theta=truth)
    for k, a in enumerate(([0.0, 0.0], [0.5, -0.5], truth)):
        obs, reward, terminated, truncated, info = env.step(np.array(a, dtype=np.float32))
        assert reward == -bandit.simulate(np.array(a, dtype=np.float32))["J"]
        assert terminated == (k == 2) and not truncated and info["trial"] == k
        assert obs[-1] == pytest.approx((k + 1) / 3) and env.observation_space.contains(obs)
        assert not any(np.array_equal(np.atleast_1d(v), truth) for v in info.values() if np.ndim(v) == 1)
    env.reset(seed=4)
    assert np.array_equal(env.true_theta, truth)
    env.reset(seed=5)
    assert not np.array_equal(env.true_theta, truth)
    env.reset(options={"true_theta": (0.1, 0.2)})
    assert env.true_theta.tolist() == [0.1, 0.2]


def test_the_episodic_vector_env_agrees_with_single_envs():
    N, K = 3, 2
    vec = gym.make_vec("TwoLinkISSAdapt-v0", num_envs=N, n_trials=K)
    ref = SyncVectorEnv([lambda: TwoLinkISSAdaptEnv(n_trials=K) for _ in range(N)],
                        autoreset_mode=AutoresetMode.SAME_STEP)
    singles = [TwoLinkISSAdaptEnv(n_trials=K) for _ in range(N)]
    obs_v, _ = vec.reset(seed=10)
    obs_r, _ = ref.reset(seed=10)
    for i, env in enumerate(singles):
        env.reset(seed=10 + i)
    np.testing.assert_array_equal(obs_v, obs_r)
    rng = np.random.default_rng(0)
    for step in range(2 * K):
        actions = rng.uniform(-1, 1, (N, 2)).astype(np.float32)
        out_v, out_r = vec.step(actions), ref.step(actions)
        singles_out = [env.step(a) for env, a in zip(singles, actions)]
        for a, b in zip(out_v[:4], out_r[:4]):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(out_v[1], [s[1] for s in singles_out])
        if (step + 1) % K == 0:
            np.testing.assert_array_equal(out_v[4]["final_info"]["J"], [s[4]["J"] for s in singles_out])
            for env in singles:
                env.reset()
        else:
            np.testing.assert_array_equal(out_v[0], [s[0] for s in singles_out])


@pytest.mark.e2e
def test_the_realism_benchmark_runs_and_writes_its_report(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    import matplotlib.image

    bench = Path(__file__).resolve().parents[2] / "benchmarks"
    out = subprocess.run([sys.executable, str(bench / "realism.py"), "--out", str(tmp_path), "--rates", "1000",
                          "3000", "--n-estimates", "2", "--seeds", "0", "--change-at", "3", "--trials", "6",
                          "--timesteps", "512", "--curve-points", "1", "--eval-truths", "1", "--episode-trials", "3"],
                         capture_output=True, text=True, cwd=bench)
    assert out.returncode == 0, out.stderr[-3000:]
    report = (tmp_path / "report.txt").read_text()
    assert out.stdout.startswith(report)
    page = (tmp_path / "index.md").read_text()
    assert report.strip() in page
    sys.path.insert(0, str(bench))
    from common import page_run_id, read_run_id

    assert {read_run_id(tmp_path / name) for name in ("realism_rate.png", "realism_adapt.png")} == {
        page_run_id(page)}  # the page's run id, in both figures
    assert "| 1000 | diverged |" in report and "| 3000 | 1.25" in report
    for row in ("| quadgp, window |", "| gpucb, window |", "| mes |", "| 3 | "):
        assert row in report
    for name in ("realism_rate.png", "realism_adapt.png"):
        img = matplotlib.image.imread(tmp_path / name)
        assert img.ndim == 3 and img.std() > 0.01
