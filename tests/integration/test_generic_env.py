"""ISSBanditEnv built from a spec of a system with relative degrees (1, 2) and a full 2x2 E."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from toy_systems import E_TRUE, REF, make_sim, toy_spec

from iac_gym.envs import ISSBanditEnv, ISSBanditVectorEnv, entry_basis
from iac_gym.reference import PolynomialReference

make_spec = toy_spec
BASIS = entry_basis((2, 2), [(0, 0), (0, 1), (1, 0), (1, 1)])


def test_the_env_runs_the_simulators_trial_with_E_of_theta():
    env = ISSBanditEnv(make_spec())
    assert env.action_space == gym.spaces.Box(-1, 1, (4,), np.float32)
    theta = np.array([0.1, -0.5, 0.7, 0.0])
    info = env.simulate(theta)
    ref = make_sim().run(E_TRUE, theta.reshape(2, 2))
    assert info["J"] == ref.J and info["n_steps"] == ref.n_steps
    np.testing.assert_array_equal(info["theta_hat"], theta)
    np.testing.assert_array_equal(info["max_abs_z"], ref.max_abs_z)
    np.testing.assert_array_equal(info["max_abs_e"], ref.max_abs_z[[0, 1]])  # outputs y1 (z0) and y2 (z1)
    np.testing.assert_array_equal(env.iss_spec.E(env.true_theta), E_TRUE)
    assert env.simulate(E_TRUE.ravel())["J"] < 1e-20


def test_basis_scales_and_combines_entries():
    """E(theta) = sum theta_k B_k with any basis, e.g. two parameters each moving two entries."""
    basis = np.array([[[1.0, 0.0], [0.0, 0.5]], [[0.0, -2.0], [1.0, 0.0]]])
    spec = make_spec(basis=basis, low=-np.ones(2), high=np.ones(2), true_theta=[0.3, -0.1])
    np.testing.assert_array_equal(spec.E([0.3, -0.1]), [[0.3, 0.2], [-0.1, 0.15]])
    env = ISSBanditEnv(spec)
    assert env.simulate([0.3, -0.1])["J"] < 1e-20 and env.simulate([0.0, 0.0])["J"] > 1e-4


def test_vector_env_and_sb3_vec_env_over_a_custom_spec():
    spec = make_spec()
    vec = ISSBanditVectorEnv(5, spec=spec)
    ref = SyncVectorEnv([lambda: ISSBanditEnv(spec) for _ in range(5)], autoreset_mode=AutoresetMode.SAME_STEP)
    vec.reset(seed=3)
    ref.reset(seed=3)
    actions = np.random.default_rng(0).uniform(-1.3, 1.3, (5, 4)).astype(np.float32)
    _, rv, *_, iv = vec.step(actions)
    _, rr, *_, ir = ref.step(actions)
    np.testing.assert_array_equal(rv, rr)
    for key in ir["final_info"]:
        np.testing.assert_array_equal(iv["final_info"][key], ir["final_info"][key])
    pytest.importorskip("stable_baselines3")
    from iac_gym.envs.sb3_vec import ISSBanditSB3VecEnv

    venv = ISSBanditSB3VecEnv(5, spec=spec, seed=3)
    venv.reset()
    venv.step_async(actions)
    _, rewards, dones, infos = venv.step_wait()
    np.testing.assert_allclose(rewards, rr.astype(np.float32))
    assert dones.all() and infos[0]["theta_hat"].shape == (4,)


def test_render_draws_every_output():
    env = ISSBanditEnv(make_spec(), render_mode="rgb_array")
    env.reset(seed=0)
    blank = env.render()
    env.step(np.zeros(4, dtype=np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == blank.shape and frame.shape[2] == 3
    assert frame.std() > 10 and not np.array_equal(frame, blank)
    tr = env.step(np.zeros(4, dtype=np.float32))[4]["trajectory"]
    assert tr["y"].shape == (tr["t"].size, 2) and tr["xi"].shape == (tr["t"].size, 3) and tr["u"].shape[1] == 2


@pytest.mark.parametrize("changes, message", [
    (dict(system="toy"), "system must be a ControlAffineSystem"),
    (dict(basis=np.zeros((2, 2))), r"basis must have shape \(d, 2, 2\)"),
    (dict(basis=np.stack([BASIS[0], 2 * BASIS[0]]), low=-np.ones(2), high=np.ones(2), true_theta=[0, 0]),
     "linearly independent"),
    (dict(low=np.ones(4)), "low must be below high"),
    (dict(high=[1, 1, 1]), "high must have 4 entries"),
    (dict(true_theta=[0, 0, 0, np.nan]), "true_theta must be finite"),
    (dict(true_theta=[0, 0, 0, "0"]), "true_theta must hold real numbers"),
    (dict(gains=[(3.0, 1.0), (4.0, 4.0)]), r"gains\[0\] must have 1 entries"),
    (dict(gains=[(-3.0,), (4.0, 4.0)]), "non-Hurwitz"),
    (dict(gains=None), "gains must be 2 sequences"),
    (dict(cost_weight=np.eye(2)), "cost_weight must be a 3x3 matrix"),
    (dict(cost_weight=-np.eye(3)), "cost_weight must be symmetric positive semi-definite"),
    (dict(reference=PolynomialReference(REF[:1])), "reference must have 2 polynomials"),
    (dict(t_final=None), "t_final must be a positive finite number of s, got None"),
    (dict(max_steps=1.5), "max_steps must be an integer"),
    (dict(max_steps=2**63), "max_steps must be an integer"),
    (dict(measurement_rate=0.1), "t_final \\* measurement_rate must be between 1"),
    (dict(measurement_rate=1e20), "t_final \\* measurement_rate must be between 1"),
    (dict(parameter_names=("a", "b")), "parameter_names must be 4 strings"),
    (dict(divergence_penalty=1j), "divergence_penalty must be a positive finite number, got 1j"),
])
def test_spec_validation_names_the_field(changes, message):
    with pytest.raises(ValueError, match=message):
        make_spec(**changes)


def test_spec_is_frozen_and_replace_validates():
    spec = make_spec()
    with pytest.raises(Exception):
        spec.t_final = 3.0
    with pytest.raises(ValueError):
        spec.basis[0, 0, 0] = 2.0
    assert spec.replace(t_final=3.0).t_final == 3.0
    with pytest.raises(ValueError, match="t_final must be a positive"):
        spec.replace(t_final=-1.0)
