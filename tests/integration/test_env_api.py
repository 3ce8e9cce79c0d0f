"""Gymnasium / Stable-Baselines3 API compliance of TwoLinkISS-v0."""

import importlib
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import iac_gym


def test_gymnasium_checker_passes_without_warnings():
    env = gym.make("TwoLinkISS-v0")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped)


def test_sb3_checker_passes_without_warnings():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make("TwoLinkISS-v0")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env)


@pytest.mark.slow
def test_make_with_module_prefix_in_fresh_interpreter():
    code = ("import gymnasium as gym, numpy as np; env = gym.make('iac_gym:TwoLinkISS-v0'); env.reset(seed=0); "
            "print(env.step(np.zeros(2, dtype=np.float32))[1])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert float(out.stdout.strip()) < 0


def test_step_contract(env):
    obs, info = env.reset(seed=1)
    assert obs.dtype == np.float32 and obs.shape == (1,) and env.observation_space.contains(obs)
    obs2, reward, terminated, truncated, info = env.step(np.array([0.1, 0.2], dtype=np.float32))
    assert obs2 is not obs and env.observation_space.contains(obs2)
    assert type(reward) is float and reward == -info["J"] and reward < 0
    assert terminated is True and truncated is False
    for key in ("J", "theta_hat", "clipped", "diverged", "status", "max_abs_e", "final_e", "max_abs_e_dot",
                "final_e_dot", "n_steps"):
        assert key in info
    assert "trajectory" not in info  # time series only on request
    np.testing.assert_allclose(info["theta_hat"], np.float32([0.1, 0.2]))
    assert info["diverged"] is False and info["status"] == "ok" and info["clipped"] is False
    # The uncertainty acts on q1 only: q2 tracks (almost) perfectly, q1 does not.
    assert info["max_abs_e"][0] > 1e-3 and info["max_abs_e"][1] < 1e-8


def test_paper_note_figures_at_zero_estimate():
    """PAPER-NOTES: with Q1 = Q2 = I and E_hat = 0, final q1 error ~0.055 rad, peak q1' error ~0.25 rad/s."""
    env = gym.make("TwoLinkISS-v0", cost_weight=np.eye(4)).unwrapped
    info = env.simulate(np.zeros(2))
    assert info["final_e"][0] == pytest.approx(0.055, abs=0.002)
    assert info["max_abs_e_dot"][0] == pytest.approx(0.25, abs=0.01)
    assert 1e-3 < info["J"] < 1e-1  # "about 1e-2"


def test_trajectory_on_request():
    env = gym.make("TwoLinkISS-v0", record_trajectory=True)
    env.reset(seed=0)
    info = env.step(np.zeros(2, dtype=np.float32))[4]
    tr = info["trajectory"]
    T = tr["t"].shape[0]
    assert tr["t"][0] == 0.0 and tr["t"][-1] == pytest.approx(2.0)
    assert np.all(np.diff(tr["t"]) > 0)
    for key in ("q", "q_dot", "q_ref", "q_dot_ref", "tau"):
        assert tr[key].shape == (T, 2) and np.all(np.isfinite(tr[key]))
    np.testing.assert_allclose(tr["q_ref"][-1], [1.5, 1.5], atol=1e-12)
    assert tr["cost"][-1] == pytest.approx(info["J"], rel=1e-12)
    # Time series and summaries describe the same trial.
    e1 = tr["q"][:, 0] - tr["q_ref"][:, 0]
    assert np.max(np.abs(e1)) == pytest.approx(info["max_abs_e"][0], rel=1e-12)


def test_render_rgb_array():
    env = gym.make("TwoLinkISS-v0", render_mode="rgb_array")
    env.reset(seed=0)
    blank = env.render()
    env.step(np.zeros(2, dtype=np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape == blank.shape and not np.array_equal(frame, blank)
    assert frame.std() > 10  # a picture, not a flat image


def test_render_mode_none_returns_none(env):
    assert env.render() is None


def test_same_seed_same_result():
    """With noise on (so the seed matters): the same seed repeats every step, another changes every step."""
    actions = np.random.default_rng(0).uniform(-1, 1, (3, 2)).astype(np.float32)
    runs = {}
    for seed in (123, 123, 124):
        env = gym.make("TwoLinkISS-v0", noise_std=0.01)
        env.reset(seed=seed)
        runs.setdefault(seed, []).append([env.step(a)[4] for a in actions])
    J = {seed: [[info["J"] for info in run] for run in rs] for seed, rs in runs.items()}
    assert J[123][0] == J[123][1]
    assert all(a != b for a, b in zip(J[123][0], J[124][0]))
    exact = [[info["J_noiseless"] for info in rs[0]] for rs in runs.values()]
    assert exact[0] == exact[1] and len(set(exact[0])) == 3  # the seed moves the noise only


def test_registered_once_and_importable():
    ours = [name for name in gym.registry if str(gym.registry[name].entry_point).startswith("iac_gym.")]
    assert sorted(ours) == sorted(iac_gym.ENV_IDS + iac_gym.EPISODIC_IDS) and len(set(ours)) == len(ours)
    spec = gym.spec("TwoLinkISS-v0")
    assert spec.entry_point == "iac_gym.envs.checker:TwoLinkISSEnv"  # the env in the package's checker
    assert spec.vector_entry_point == "iac_gym.envs.two_link_iss:TwoLinkISSVectorEnv"
    assert all(gym.spec(i).vector_entry_point for i in iac_gym.ENV_IDS)
    assert iac_gym.__version__
    specs = {i: gym.spec(i) for i in iac_gym.ENV_IDS}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium warns when an id is registered again
        importlib.reload(iac_gym)
    assert all(gym.spec(i) is specs[i] for i in iac_gym.ENV_IDS)


ALL_IDS = [*iac_gym.ENV_IDS, *iac_gym.EPISODIC_IDS]


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_a_refused_reset_or_step_leaves_the_made_env_working_and_checked(env_id):
    # Gymnasium's checker marks its first reset checked before calling it: after a refused first
    # reset its first step raised TypeError (cannot unpack non-iterable NoneType) from the checker.
    env = gym.make(env_id)
    checker = env.env
    assert isinstance(checker, gym.wrappers.PassiveEnvChecker) and checker.env is env.unwrapped
    d = env.action_space.shape[0]
    for options in ("not a dict", {"true_theta": [float("nan")] + [0.0] * (d - 1)}):
        with pytest.raises(ValueError):
            env.reset(options=options)
        assert not checker.checked_reset  # the check waits for a reset that returns
    env.reset(seed=0)
    assert checker.checked_reset
    with pytest.raises(ValueError, match="action"):
        env.step(np.full(d, np.nan, dtype=np.float32))
    assert not checker.checked_step
    _, reward, *_ = env.step(np.zeros(d, dtype=np.float32))
    assert np.isfinite(reward) and checker.checked_step
    env.reset(seed=0)
    _, again, *_ = env.step(np.zeros(d, dtype=np.float32))
    assert again == reward


def test_a_diverged_noisy_trial_reports_no_noiseless_cost():
    # J_noiseless is the exact J of a completed noisy trial; a diverged one has none (its J is the
    # penalty), in the single env (no key) and in the vector env (its mask is False there).
    kwargs = dict(noise_std=0.01, divergence_threshold=1e-3)
    actions = np.array([[0.3, 0.6], [-1.0, -1.0]], dtype=np.float32)  # at the truth: ok; far off: diverged
    env = gym.make("TwoLinkISS-v0", **kwargs)
    infos = []
    for a in actions:
        env.reset(seed=0)
        infos.append(env.step(a)[4])
    assert not infos[0]["diverged"] and "J_noiseless" in infos[0]
    assert infos[1]["diverged"] and "J_noiseless" not in infos[1] and infos[1]["J"] == 1e6
    vec = gym.make_vec("TwoLinkISS-v0", num_envs=2, **kwargs)
    vec.reset(seed=0)
    final = vec.step(actions)[4]["final_info"]
    assert final["_J_noiseless"].tolist() == [True, False] and final["diverged"].tolist() == [False, True]
    assert final["J_noiseless"][0] == infos[0]["J_noiseless"]  # the exact J: whatever the noise seed


def test_measurement_noise_is_seeded():
    env = gym.make("TwoLinkISS-v0", noise_std=0.01)
    a = np.zeros(2, dtype=np.float32)
    J = {}
    for seed in (0, 0, 1, 2):
        env.reset(seed=seed)
        info = env.step(a)[4]
        J.setdefault(seed, []).append(info["J"])
        assert info["J_noiseless"] == pytest.approx(1.252035, rel=1e-5) and "trajectory" not in info
    assert J[0][0] == J[0][1]  # same seed, same noise
    assert len({J[0][0], J[1][0], J[2][0]}) == 3  # other seeds, other noise
    # Noise adds t_f * std^2 * tr(W) = 2 * 1e-4 * 400 = 0.08 to J on average (the trapezoid
    # weights sum to t_f; test_noise_statistics derives mean and variance in full). Over 200
    # seeds the sample mean is within 5 of its standard errors (estimated from the sample).
    excess = []
    for seed in range(200):
        env.reset(seed=seed)
        info = env.step(a)[4]
        excess.append(info["J"] - info["J_noiseless"])
    se = np.std(excess, ddof=1) / np.sqrt(len(excess))
    assert abs(np.mean(excess) - 2.0 * 0.01**2 * 400.0) < 5 * se
    assert se < 0.002  # the band is at most 0.01 wide: 0.94x to 1.06x the noise std
    # Successive steps after one reset draw fresh noise.
    env.reset(seed=0)
    assert env.step(a)[4]["J"] != env.step(a)[4]["J"]


def test_sampled_cost_matches_the_integral_without_noise():
    info = gym.make("TwoLinkISS-v0", noise_std=1e-12).unwrapped.simulate(np.zeros(2))
    assert info["J"] == pytest.approx(info["J_noiseless"], rel=1e-5)
    assert "J_noiseless" not in gym.make("TwoLinkISS-v0").unwrapped.simulate(np.zeros(2))
