"""Every registered id: both API checkers, vector env = single env, every learner, the benchmarks."""

import importlib
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import agents
import iac_gym

IDS = list(iac_gym.ENV_IDS)
BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


def test_every_id_is_registered_once_with_a_vector_entry_point():
    before = {env_id: gym.spec(env_id) for env_id in IDS}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        importlib.reload(iac_gym)  # importing again registers nothing and warns nothing
    for env_id in IDS:
        assert gym.spec(env_id) is before[env_id]
        assert gym.spec(env_id).vector_entry_point.startswith("iac_gym.envs.")
    assert {"TwoLinkISS-v0", "TwoLinkISSFull-v0"} <= set(IDS)


@pytest.mark.parametrize("env_id", IDS)
def test_both_checkers_pass_without_warnings(env_id):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(gym.make(env_id).unwrapped)
        sb3_checker.check_env(gym.make(env_id))


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("kwargs", [{}, {"noise_std": 0.01}], ids=["exact", "noisy"])
def test_vector_env_agrees_with_the_single_env_trial_for_trial(env_id, kwargs):
    N = 4
    vec = gym.make_vec(env_id, num_envs=N, **kwargs)
    ref = SyncVectorEnv([lambda: gym.make(env_id, **kwargs) for _ in range(N)], autoreset_mode=AutoresetMode.SAME_STEP)
    d = vec.single_action_space.shape[0]
    actions = np.random.default_rng(1).uniform(-1.2, 1.2, (2, N, d)).astype(np.float32)
    vec.reset(seed=5)
    ref.reset(seed=5)
    for batch in actions:
        _, rv, tv, uv, iv = vec.step(batch)
        _, rr, tr, ur, ir = ref.step(batch)
        np.testing.assert_array_equal(rv, rr)  # the same compiled trial: bitwise
        np.testing.assert_array_equal(tv, tr)
        np.testing.assert_array_equal(uv, ur)
        assert sorted(iv["final_info"]) == sorted(ir["final_info"])
        for key, value in ir["final_info"].items():
            np.testing.assert_array_equal(iv["final_info"][key], value)


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("name", agents.names())
def test_every_learner_completes_a_short_run(env_id, name, request):
    if name == "mes" and env_id == "PandaISSFull-v0":  # strict: passes (and so fails here) once MES finds them
        request.applymarker(pytest.mark.xfail(raises=ValueError, strict=True, reason=(
            "MES's default dither frequencies (agents.mes.choose_frequencies: 1 to 20 rad/s) hold only 10 of the "
            "49 that d = 49 needs; pass omega=...")))
    env = gym.make(env_id)
    d = env.action_space.shape[0]
    agent = agents.make(name, env.action_space, seed=0)
    try:
        history = agents.run(agent, env, 4, seed=0)
    finally:
        agent.close()
    assert history.actions.shape == history.estimates.shape == (4, d)
    assert np.all(np.isfinite(history.costs)) and np.all(np.isfinite(history.estimates))
    assert np.all(env.action_space.contains(a.astype(np.float32)) for a in history.actions)


@pytest.mark.parametrize("env_id", IDS)
def test_compare_agents_runs_on_every_id(env_id, tmp_path, monkeypatch, capsys):
    """``compare_agents.py --env ID --quick`` on a tiny budget, through its CLI, in this process
    (a subprocess per id would spend most of its time importing torch)."""
    monkeypatch.syspath_prepend(str(BENCH))
    import compare_agents
    from common import parse_args

    monkeypatch.setattr(sys, "argv", ["compare_agents.py", "--env", env_id, "--quick", "--budget", "3", "--seeds", "0",
                                      "--agents", "random", "best", "--n-jobs", "1", "--out", str(tmp_path)])
    compare_agents.main(parse_args(compare_agents.Args, "compare"))
    stdout = capsys.readouterr().out
    d = gym.make(env_id).action_space.shape[0]
    header = (tmp_path / "trials.csv").read_text().splitlines()[0].split(",")
    assert [c for c in header if c.startswith("action_")] == [f"action_{k + 1}" for k in range(d)]
    assert [c for c in header if c.startswith("estimate_") and c != "estimate_error"] == \
        [f"estimate_{k + 1}" for k in range(d)]
    assert len((tmp_path / "trials.csv").read_text().splitlines()) == 1 + 2 * 3  # explicit flags beat --quick
    assert f"{env_id} (defaults); 1 seeds x 3 trials" in stdout
    assert "| random |" in stdout and "| best |" in stdout


def test_compare_agents_refuses_an_unknown_id(tmp_path):
    out = subprocess.run([sys.executable, str(BENCH / "compare_agents.py"), "--env", "Nope-v0", "--out", str(tmp_path)],
                         capture_output=True, text=True, cwd=BENCH)
    assert out.returncode == 2 and "error: argument --env: invalid choice: 'Nope-v0'" in out.stderr
    assert all(env_id in out.stderr for env_id in iac_gym.ENV_IDS)  # the message lists the ids


@pytest.mark.parametrize("env_id, config", [("ThreeLinkISS-v0", ("three_link", "row")),
                                            ("ThreeLinkISSFull-v0", ("three_link", "full")),
                                            ("SoftLandingISS-v0", ("actuator", None))])
def test_presets_run_the_trial_of_their_system_configuration(env_id, config):
    """The env's J is the simulator's for the configuration the system tests check against Radau,
    with the box normalised to [-1, 1] (E unchanged)."""
    from iac_gym.control import ISSDesign
    from iac_gym.reference import preset_reference
    from iac_gym.simulate import TrialSimulator
    from iac_gym.systems.actuator import actuator_defaults
    from iac_gym.systems.three_link import three_link_defaults

    cfg = three_link_defaults(config[1]) if config[0] == "three_link" else actuator_defaults()
    system = cfg["system"]()
    sim = TrialSimulator(system, ISSDesign(system.relative_degrees, cfg["gains"]),
                         preset_reference(cfg), cfg["cost_weight"], cfg["t_final"])
    env = gym.make(env_id).unwrapped
    half = (cfg["high"] - cfg["low"]) / 2
    np.testing.assert_allclose(env.true_theta * half, cfg["true_theta"], rtol=1e-15)
    true_E = np.tensordot(cfg["true_theta"], cfg["basis"], 1)
    for theta in np.random.default_rng(2).uniform(-1, 1, (3, len(half))):
        J = sim.run(true_E, np.tensordot(theta * half, cfg["basis"], 1)).J
        assert env.simulate(theta)["J"] == pytest.approx(J, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("env_id", IDS)
def test_every_id_renders_all_its_outputs(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    blank = env.render()
    env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    frame = env.render()
    m = env.unwrapped.iss_spec.system.n_outputs
    assert frame.dtype == np.uint8 and frame.shape == blank.shape and frame.shape[1] == 320 * m
    assert frame.std() > 10 and not np.array_equal(frame, blank)
