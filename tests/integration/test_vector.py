"""The batched simulator, the native vector env, the SB3 VecEnv, batch learners."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import agents
import iac_gym  # noqa: F401
from iac_gym.envs import TwoLinkISSVectorEnv

N = 6
ACTIONS = np.random.default_rng(5).uniform(-1.2, 1.2, (3, N, 2)).astype(np.float32)  # some outside the box


def sync_reference(**kwargs):
    return SyncVectorEnv([lambda: gym.make("TwoLinkISS-v0", **kwargs) for _ in range(N)],
                         autoreset_mode=AutoresetMode.SAME_STEP)


@pytest.mark.parametrize("kwargs", [{}, {"noise_std": 0.01},
                                    {"gains": [(15.0, 5.0), (8.0, 5.0)], "true_theta": (-0.2, 0.45)}])
def test_vector_env_matches_sync_vector_env_trial_for_trial(kwargs):
    vec, ref = gym.make_vec("TwoLinkISS-v0", num_envs=N, **kwargs), sync_reference(**kwargs)
    assert isinstance(vec, TwoLinkISSVectorEnv)
    for seed in (11, 12):
        obs_v, _ = vec.reset(seed=seed)
        obs_r, _ = ref.reset(seed=seed)
        np.testing.assert_array_equal(obs_v, obs_r)
        for actions in ACTIONS:
            ov, rv, tv, uv, iv = vec.step(actions)
            orr, rr, tr, ur, ir = ref.step(actions)
            np.testing.assert_allclose(rv, rr, rtol=1e-12, atol=1e-12)
            np.testing.assert_array_equal(ov, orr)
            np.testing.assert_array_equal(tv, tr)
            np.testing.assert_array_equal(uv, ur)
            assert sorted(iv) == sorted(ir) == ["_final_info", "_final_obs", "final_info", "final_obs"]
            fv, fr = iv["final_info"], ir["final_info"]
            assert sorted(fv) == sorted(fr)
            for key in fv:
                if np.asarray(fv[key]).dtype.kind in "fc":
                    np.testing.assert_allclose(fv[key], fr[key], rtol=1e-12, atol=1e-12)
                else:
                    np.testing.assert_array_equal(fv[key], fr[key])


def test_vector_env_api():
    vec = gym.make_vec("TwoLinkISS-v0", num_envs=N)
    assert vec.num_envs == N and vec.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert vec.single_action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    assert vec.action_space.shape == (N, 2) and vec.observation_space.shape == (N, 1)
    obs, info = vec.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (N, 1) and vec.observation_space.contains(obs) and info == {}
    obs, rew, term, trunc, info = vec.step(vec.action_space.sample())
    assert rew.shape == (N,) and rew.dtype == np.float64 and np.all(rew < 0)
    assert term.dtype == bool and term.all() and not trunc.any()  # every step ends (and resets) every episode
    assert np.all(info["_final_info"]) and info["final_info"]["J"].shape == (N,)
    np.testing.assert_allclose(-rew, info["final_info"]["J"])
    with pytest.raises(ValueError, match=r"actions must have shape \(6, 2\)"):
        vec.step(np.zeros((N - 1, 2)))
    bad = np.zeros((N, 2))
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="env 3: action must be finite"):
        vec.step(bad)
    with pytest.raises(ValueError, match="does not render"):
        TwoLinkISSVectorEnv(2, render_mode="rgb_array")


def test_batched_simulator_equals_single_trials():
    env = gym.make("TwoLinkISS-v0").unwrapped
    sim = env.core.simulator
    E_hats = np.zeros((5, 2, 2))
    E_hats[:, 0, :] = np.random.default_rng(1).uniform(-1, 1, (5, 2))
    for noise in (0.0, 0.02):
        batch = sim.run_batch(env.iss_spec.E(env.true_theta), E_hats, noise_std=noise,
                              noise_seeds=np.arange(5) + 7)
        for k in range(5):
            one = sim.run(env.iss_spec.E(env.true_theta), E_hats[k], noise_std=noise, noise_seed=k + 7)
            assert batch.J[k] == one.J and batch.n_steps[k] == one.n_steps
            np.testing.assert_array_equal(batch.max_abs_z[k], one.max_abs_z)
            if noise:
                assert batch.J_measured[k] == one.J_measured
    with pytest.raises(ValueError, match=r"E_hats must be finite; trials \[2\]"):
        bad = E_hats.copy()
        bad[2, 0, 0] = np.inf
        sim.run_batch(env.iss_spec.E(env.true_theta), bad)


def test_sb3_vec_env_matches_the_single_env():
    """Trial for trial the single env's rewards and infos (noise on, so seeding shows), its spaces,
    and SB3's reset semantics: the constructor's (or ``seed()``'s) seed applies at the next
    ``reset()`` only, env i getting seed + i; later resets go on with the same noise streams."""
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import VecEnv

    from iac_gym.envs.sb3_vec import TwoLinkISSSB3VecEnv

    n, kwargs = 4, dict(noise_std=0.01, gains=[(12.0, 5.0), (9.0, 5.0)])
    venv = TwoLinkISSSB3VecEnv(num_envs=n, seed=0, **kwargs)
    singles = [gym.make("TwoLinkISS-v0", **kwargs) for _ in range(n)]
    assert isinstance(venv, VecEnv) and venv.num_envs == n
    assert venv.observation_space == singles[0].observation_space
    assert venv.action_space == singles[0].action_space

    def step_both(actions):
        venv.step_async(actions)
        obs, rewards, dones, infos = venv.step_wait()
        expected = [env.step(a) for env, a in zip(singles, actions)]
        assert obs.shape == (n, 1) and obs.dtype == np.float32 and not obs.any() and dones.all()
        assert rewards.dtype == np.float32
        np.testing.assert_array_equal(rewards, np.float32([e[1] for e in expected]))
        for info, (_, _, _, _, ref) in zip(infos, expected):
            assert info["J"] == ref["J"] and info["J_noiseless"] == ref["J_noiseless"]
            assert info["clipped"] == ref["clipped"] and info["n_steps"] == ref["n_steps"]
            np.testing.assert_array_equal(info["theta_hat"], ref["theta_hat"])
            np.testing.assert_array_equal(info["terminal_observation"], np.zeros(1, np.float32))
        return rewards

    for i, env in enumerate(singles):
        env.reset(seed=i)
    obs = venv.reset()
    assert obs.shape == (n, 1) and obs.dtype == np.float32
    first = step_both(ACTIONS[0, :n])
    step_both(ACTIONS[1, :n])
    venv.reset()  # no re-seeding: the noise goes on
    again = step_both(ACTIONS[0, :n])
    assert not np.any(again == first)
    assert venv.seed(7) == [7, 8, 9, 10]
    for i, env in enumerate(singles):
        env.reset(seed=7 + i)
    venv.reset()
    step_both(ACTIONS[2, :n])
    model = sb3.A2C("MlpPolicy", venv, n_steps=4, seed=0, device="cpu")
    model.learn(64)
    assert model.num_timesteps == 64


def test_sb3_agent_on_the_vector_env_respects_the_budget_and_seed():
    vec = gym.make_vec("TwoLinkISS-v0", num_envs=4)
    histories = []
    for _ in range(2):
        vec.reset(seed=0)
        with agents.SB3Agent(vec.single_action_space, seed=3, algo="PPO", n_envs=4,
                             hyperparameters=dict(n_steps=4, batch_size=16)) as agent:
            rows = []
            for _ in range(10):
                batch = agent.ask(4)
                rewards = vec.step(batch)[1]
                agent.tell(batch, rewards)
                rows.append(batch)
            with pytest.raises(ValueError, match=r"ask\(4\), not ask\(3\)"):
                agent.ask(3)
            histories.append((np.array(rows), agent.estimate))
    np.testing.assert_array_equal(histories[0][0], histories[1][0])
    np.testing.assert_array_equal(histories[0][1], histories[1][1])


@pytest.mark.parametrize("name", ["gpucb", "random"])
def test_ask_n_gives_distinct_points_in_the_box_deterministically(name):
    space = gym.spaces.Box(-2.0, 0.5, (2,), np.float32)
    batches = []
    for _ in range(2):
        agent = agents.make(name, space, seed=4)
        out = []
        for _ in range(3):
            batch = agent.ask(8)
            assert batch.shape == (8, 2) and batch.dtype == np.float32
            assert np.all((batch >= -2.0) & (batch <= 0.5))
            assert len({tuple(r) for r in batch}) == 8
            with pytest.raises(ValueError, match="not asked"):
                agent.tell(batch[:7], np.zeros(7))
            agent.tell(batch, -np.sum((batch - [0.2, -0.4]) ** 2, axis=1))
            out.append(batch)
        batches.append(np.array(out))
    np.testing.assert_array_equal(batches[0], batches[1])


@pytest.mark.parametrize("name, message", [("mes", "MES proposes one estimate at a time"),
                                           ("best", "QuadGP proposes one estimate at a time")])
def test_sequential_learners_refuse_batches(name, message):
    agent = agents.make(name, gym.spaces.Box(-1.0, 1.0, (2,), np.float32))
    with pytest.raises(NotImplementedError, match=message):
        agent.ask(4)


def test_batch_gpucb_finds_the_truth_in_six_batches_of_eight():
    vec = gym.make_vec("TwoLinkISS-v0", num_envs=8)
    vec.reset(seed=0)
    agent = agents.GPUCB(vec.single_action_space)
    errors = []
    for _ in range(6):
        batch = agent.ask(8)
        agent.tell(batch, vec.step(batch)[1])
        errors.append(np.abs(agent.estimate - [0.3, 0.6]).max())
    assert min(errors) <= 0.05 and errors[-1] <= 0.05, errors
