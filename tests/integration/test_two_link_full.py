"""TwoLinkISSFull-v0 (all four entries of E unknown) against an independent Radau solution."""

import gymnasium as gym
import numpy as np
import pytest

import iac_gym  # noqa: F401
from iac_gym.paper_model import closed_loop, error_derivative, quintic, radau_cost

TRUTH = (0.3, 0.6, 0.2, -0.4)


@pytest.fixture(scope="module")
def env():
    return gym.make("TwoLinkISSFull-v0").unwrapped


def test_spaces_and_truth(env):
    assert env.action_space == gym.spaces.Box(-1, 1, (4,), np.float32)
    np.testing.assert_array_equal(env.true_theta, TRUTH)
    np.testing.assert_array_equal(env.iss_spec.E(env.true_theta), np.reshape(TRUTH, (2, 2)))


@pytest.mark.parametrize("action", [(0.0, 0.0, 0.0, 0.0), (1.0, -1.0, 1.0, -1.0), (0.3, 0.6, 0.0, 0.0),
                                    (-0.7, 0.9, 0.5, 0.2), (0.31, 0.59, 0.19, -0.41)])
def test_cost_matches_radau(env, action):
    info = env.simulate(np.array(action))
    J_ref = radau_cost(action, true_theta=TRUTH)
    assert info["status"] == "ok" and J_ref > 1e-6
    assert info["J"] == pytest.approx(J_ref, rel=1e-6)


def test_cost_matches_radau_with_other_settings():
    kw = dict(true_theta=(-0.2, 0.45, 0.5, 0.1), gains=[(15.0, 6.0), (8.0, 4.0)], t_final=3.0, y_final=1.0)
    env = gym.make("TwoLinkISSFull-v0", **kw).unwrapped
    action = (0.1, 0.2, -0.3, 0.4)
    J_ref = radau_cost(action, true_theta=kw["true_theta"], Kp=(15.0, 8.0), Kd=(6.0, 4.0), tf=3.0, qf=1.0)
    assert env.simulate(np.array(action))["J"] == pytest.approx(J_ref, rel=1e-6)


def test_second_row_matters_unlike_the_paper_example(env):
    """With the first row right and the second wrong, joint 2 no longer tracks."""
    info = env.simulate(np.array([0.3, 0.6, 0.0, 0.0]))
    assert info["max_abs_e"][0] < 1e-12 and info["max_abs_e"][1] > 1e-2
    assert env.simulate(np.array(TRUTH))["J"] < 1e-20


def test_vector_field_matches_the_numpy_closed_loop(env):
    rng = np.random.default_rng(0)
    for _ in range(20):
        d_hat = rng.uniform(-1, 1, 4)
        t, z = rng.uniform(0, 2.0), rng.normal(0, 0.2, 4)
        dz, _, _ = env.core.simulator.error_derivative(t, z, env.iss_spec.E(env.true_theta), d_hat.reshape(2, 2))
        qr, qrd, _ = quintic(t, 1.5, 2.0)
        q, qd = np.array([qr + z[0], qr + z[2]]), np.array([qrd + z[1], qrd + z[3]])
        expected = error_derivative(closed_loop(d_hat, true_theta=TRUTH), t, q, qd)
        np.testing.assert_allclose(dz, expected, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("action", [(0.0, 0.0, 0.0, 0.0), (1.0, -1.0, -1.0, 1.0), (0.35, 0.5, 0.1, -0.2)])
def test_iss_inequality_along_a_trajectory(env, action):
    """dV/dt <= -|z|^2 + ||E - E_hat||^2 / 2 with V = z^T P z (the paper's Theorem), checked on the
    recorded trajectory with the independent numpy vector field."""
    tr = env.simulate(np.array(action), record=True)["trajectory"]
    E_hat = np.reshape(action, (2, 2))
    e_sq = float(np.sum((env.iss_spec.E(env.true_theta) - E_hat) ** 2))
    f = closed_loop(action, true_theta=TRUTH)
    worst = -np.inf
    for t, q, qd, qr, qdr in zip(tr["t"], tr["q"], tr["q_dot"], tr["q_ref"], tr["q_dot_ref"]):
        z = np.array([q[0] - qr[0], qd[0] - qdr[0], q[1] - qr[1], qd[1] - qdr[1]])
        dz = error_derivative(f, t, q, qd)
        slack = (-z @ z + 0.5 * e_sq) - 2.0 * z @ f.P @ dz
        assert slack >= -1e-9 * max(1.0, e_sq)
        worst = max(worst, -slack)
    assert tr["t"].size > 50
    assert worst > -0.5 * e_sq  # exercised: somewhere tighter than at z = 0
