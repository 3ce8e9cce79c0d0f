"""One vocabulary for every registered id, and each old spelling kept for one release.

The truth is ``true_theta`` (its matrix ``true_E``), the estimate ``theta_hat`` (``E_hat``), the box
``low``/``high``, the largest error ``max_abs_z``: every id takes the same arguments (the spec's
fields, its system's constants, ``y_final``) and its step info holds what the generic
``ISSBanditEnv`` of its spec puts there, with the same values; the two-link ids add the arm's
names. Each old spelling (``iac_gym.deprecations``) warns, naming the new one, and gives bitwise
what the new one gives.
"""

from functools import cache

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import iac_gym
from iac_gym.envs import ISSBanditEnv, spec_from_config
from iac_gym.envs.drift import RandomDraw
from iac_gym.systems.three_link import three_link_defaults

IDS = list(iac_gym.ENV_IDS) + list(iac_gym.EPISODIC_IDS)
TWO_LINK = ["TwoLinkISS-v0", "TwoLinkISSFull-v0", "TwoLinkISSAdapt-v0"]
PROPERTY = settings(max_examples=25, deadline=None)


def bandit(env) -> ISSBanditEnv:
    """The bandit env that runs the trials (the episodic env's ``trials``, else the env itself)."""
    env = env.unwrapped
    return getattr(env, "trials", env)


@cache
def n_parameters(env_id: str) -> int:
    return bandit(gym.make(env_id)).iss_spec.n_parameters


def truths(env_id: str):
    """Truths well inside the box and away from 0 (where J(0) would vanish too)."""
    d = n_parameters(env_id)
    entry = st.floats(-0.7, 0.7, allow_nan=False, allow_infinity=False)
    return st.lists(entry, min_size=d, max_size=d).map(np.array).filter(lambda t: np.linalg.norm(t) >= 0.2)


@pytest.fixture(scope="module", params=IDS)
def env_id(request):
    return request.param


@PROPERTY
@given(data=st.data())
def test_every_id_takes_true_theta_and_its_plant_runs_with_it(env_id, data):
    """J vanishes at theta_hat = true_theta (z = 0 is invariant there) and not at theta_hat = 0."""
    truth = data.draw(truths(env_id))
    trials = bandit(gym.make(env_id, true_theta=truth))
    np.testing.assert_array_equal(trials.true_theta, truth)
    np.testing.assert_array_equal(trials.iss_spec.true_theta, truth)
    at_truth, at_zero = trials.simulate(truth), trials.simulate(np.zeros_like(truth))
    assert at_truth["status"] == "ok" and at_zero["J"] > 0
    assert at_truth["J"] <= 1e-12 * at_zero["J"], (at_truth["J"], at_zero["J"])


def limit(env_id: str) -> dict:
    """An input limit far above any input of the trial: the same J, plus ``saturated_fraction``."""
    return {"input_limit": 1e9}


def check_generic_shapes(info: dict, spec, lead: tuple = ()) -> None:
    d, m, n = spec.n_parameters, spec.system.n_outputs, spec.system.n_states
    for key, shape in (("theta_hat", (d,)), ("max_abs_e", (m,)), ("final_e", (m,)), ("max_abs_z", (n,)),
                       ("final_z", (n,))):
        assert np.shape(info[key]) == lead + shape, key
        assert np.asarray(info[key]).dtype == np.float64, key
    for key in ("J", "clipped", "diverged", "status", "n_steps"):
        assert np.shape(info[key]) == lead, key
    if not lead:
        assert type(info["J"]) is float and type(info["clipped"]) is bool and type(info["diverged"]) is bool
        assert type(info["status"]) is str and type(info["n_steps"]) is int


@pytest.mark.parametrize("case", ["exact", "noisy", "limited"])
def test_every_id_info_has_the_generic_keys_and_values(env_id, case):
    kwargs = {"exact": {}, "noisy": {"noise_std": 0.01}, "limited": limit(env_id)}[case]
    env = gym.make(env_id, **kwargs)
    spec = bandit(env).iss_spec
    action = np.linspace(-0.5, 0.5, spec.n_parameters).astype(np.float32)
    env.reset(seed=3)
    info = env.step(action)[4]
    generic_env = ISSBanditEnv(spec)
    if env_id in iac_gym.EPISODIC_IDS:  # its truth is drawn at reset: the same trial on a generic env
        generic_env.reset(seed=3, options={"true_theta": env.unwrapped.true_theta})
    else:
        generic_env.reset(seed=3)
    generic = generic_env.step(action)[4]
    expected = {"exact": set(), "noisy": {"J_noiseless"}, "limited": {"saturated_fraction"}}[case]
    assert expected <= set(generic) <= set(info), sorted(set(generic) - set(info))
    check_generic_shapes(info, spec)
    if env_id in iac_gym.EPISODIC_IDS and case == "noisy":  # another noise seed: the keys and shapes only
        return
    for key, value in generic.items():
        np.testing.assert_array_equal(info[key], value, err_msg=key)


@pytest.mark.parametrize("env_id", list(iac_gym.ENV_IDS))
def test_every_vector_env_info_has_the_generic_keys(env_id):
    N = 3
    vec = gym.make_vec(env_id, num_envs=N, noise_std=0.01)
    spec = vec.iss_spec
    vec.reset(seed=2)
    actions = np.random.default_rng(0).uniform(-1, 1, (N, spec.n_parameters)).astype(np.float32)
    final = vec.step(actions)[4]["final_info"]
    check_generic_shapes(final, spec, (N,))
    assert "J_noiseless" in final and np.all(final["_theta_hat"])


@pytest.mark.parametrize("env_id", list(iac_gym.ENV_IDS))
def test_every_recorded_trajectory_has_the_generic_series(env_id):
    env = gym.make(env_id, record_trajectory=True)
    spec = env.unwrapped.iss_spec
    env.reset(seed=0)
    tr = env.step(np.zeros(spec.n_parameters, dtype=np.float32))[4]["trajectory"]
    T, m, n = tr["t"].size, spec.system.n_outputs, spec.system.n_states
    for key, shape in (("t", (T,)), ("xi", (T, n)), ("xi_ref", (T, n)), ("y", (T, m)), ("y_ref", (T, m)),
                       ("u", (T, m)), ("cost", (T,))):
        assert tr[key].shape == shape, key


@pytest.mark.parametrize("env_id", ["TwoLinkISS-v0", "TwoLinkISSFull-v0"])
def test_the_two_link_info_adds_the_arm_names(env_id):
    env = gym.make(env_id, record_trajectory=True)
    env.reset(seed=0)
    d = env.unwrapped.iss_spec.n_parameters
    info = env.step(np.full(d, 0.1, dtype=np.float32))[4]
    z_max, z_fin = info["max_abs_z"], info["final_z"]  # z = [e1, e1', e2, e2']
    np.testing.assert_array_equal(info["max_abs_e"], z_max[0::2])
    np.testing.assert_array_equal(info["final_e"], z_fin[0::2])
    np.testing.assert_array_equal(info["max_abs_e_dot"], z_max[1::2])
    np.testing.assert_array_equal(info["final_e_dot"], z_fin[1::2])
    tr = info["trajectory"]
    np.testing.assert_array_equal(tr["q"], tr["y"])
    np.testing.assert_array_equal(tr["q_dot"], tr["xi"][:, 1::2])
    np.testing.assert_array_equal(tr["tau"], tr["u"])


@pytest.mark.parametrize("env_id", ["ThreeLinkISS-v0", "ThreeLinkISSFull-v0"])
def test_generic_output_errors_are_each_joints_angle_error_on_the_recorded_trajectory(env_id):
    # The three-link arm's state is xi = (q1, q1', q2, q2', q3, q3'): joint i's output error is
    # column 2i of xi - xi_ref; at t_final it is final_e[i], its peak over the record is at most
    # max_abs_e[i] (the kernel also sees the steps between records).
    env = gym.make(env_id, record_trajectory=True)
    env.reset(seed=0)
    info = env.step(np.full(env.action_space.shape, 0.3, dtype=np.float32))[4]
    tr = info["trajectory"]
    assert tr["t"][-1] == pytest.approx(bandit(env).iss_spec.t_final)
    z = tr["xi"] - tr["xi_ref"]
    angle_error = z[:, [0, 2, 4]]
    np.testing.assert_allclose(info["final_z"], z[-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(info["final_e"], angle_error[-1], rtol=0, atol=1e-12)
    assert np.all(np.abs(angle_error).max(axis=0) <= info["max_abs_e"] + 1e-12)
    assert np.abs(z[-1, 1]) > 1e-3  # joint 1's rate error: not an angle error


# -- the old spellings: each warns, naming the new one, and does what the new one does -------------


def warns(old: str, new: str):
    return pytest.warns(DeprecationWarning, match=f"'{old}' is deprecated .*use {new}")


def same_trials(a, b, d: int, noise: bool = False) -> None:
    """Bitwise the same rewards and n_steps for a few estimates, from the same seeded reset."""
    for env in (a, b):
        env.reset(seed=11)
    for action in np.linspace(-0.8, 0.8, 3 * d).reshape(3, d).astype(np.float32):
        ra, rb = a.step(action), b.step(action)
        assert (float(ra[1]).hex(), ra[4]["n_steps"]) == (float(rb[1]).hex(), rb[4]["n_steps"])


@pytest.mark.parametrize("env_id", IDS)
def test_true_delta_is_true_theta(env_id):
    truth = np.linspace(0.2, -0.3, n_parameters(env_id))
    with warns("true_delta", "true_theta"):
        old = gym.make(env_id, true_delta=truth)
    np.testing.assert_array_equal(bandit(old).iss_spec.true_theta, truth)
    same_trials(old, gym.make(env_id, true_theta=truth), truth.size)
    with pytest.raises(ValueError, match="true_delta and true_theta are the same argument"):
        gym.make(env_id, true_delta=truth, true_theta=truth)


OLD_ARGUMENTS = [  # (old keyword arguments, the same with the new names, the old names)
    (dict(Kp=(12.0, 9.0)), dict(gains=[(12.0, 5.0), (9.0, 5.0)]), "Kp/Kd", "gains"),
    (dict(Kd=(6.0, 4.0)), dict(gains=[(10.0, 6.0), (10.0, 4.0)]), "Kp/Kd", "gains"),
    (dict(Q1=[[50.0, 5.0], [5.0, 20.0]]), dict(cost_weight=[[50.0, 0, 5.0, 0], [0, 100.0, 0, 0], [5.0, 0, 20.0, 0],
                                                            [0, 0, 0, 100.0]]), "Q1/Q2", "cost_weight"),
    (dict(Q2=np.eye(2)), dict(cost_weight=np.diag([100.0, 1.0, 100.0, 1.0])), "Q1/Q2", "cost_weight"),
    (dict(q_final=1.2), dict(y_final=1.2), "q_final", "y_final"),
    (dict(tau_max=(1000.0, 300.0)), dict(input_limit=(1000.0, 300.0)), "tau_max", "input_limit"),
    (dict(system_kwargs={"m2": 6.0}), dict(m2=6.0), "system_kwargs", "the constants"),
]


@pytest.mark.parametrize("env_id", ["TwoLinkISS-v0", "TwoLinkISSFull-v0"])
@pytest.mark.parametrize("old, new, old_name, new_name", OLD_ARGUMENTS, ids=lambda v: str(v)[:24])
def test_each_old_argument_warns_and_gives_the_same_environment(env_id, old, new, old_name, new_name):
    with warns(old_name, new_name):
        by_old = gym.make(env_id, **old)
    by_new = gym.make(env_id, **new)
    same_trials(by_old, by_new, n_parameters(env_id))
    with warns(old_name, new_name):  # the vector env takes them too
        vec = gym.make_vec(env_id, num_envs=2, **old)
    np.testing.assert_array_equal(vec.iss_spec.cost_weight, by_new.unwrapped.iss_spec.cost_weight)
    assert vec.iss_spec.gains == by_new.unwrapped.iss_spec.gains


def test_the_old_system_kwargs_of_the_other_presets_warn_and_still_work():
    with warns("system_kwargs", "the constants"):
        old = gym.make("ThreeLinkISS-v0", system_kwargs={"m3": 3.0})
    same_trials(old, gym.make("ThreeLinkISS-v0", m3=3.0), 3)


def test_truth_low_and_high_are_a_truth_draw():
    with warns("truth_low/truth_high", "truth_draw"):
        old = gym.make("TwoLinkISSAdapt-v0", truth_low=(-0.5, 0.0), truth_high=(0.0, 0.5))
    new = gym.make("TwoLinkISSAdapt-v0", truth_draw=RandomDraw(low=(-0.5, 0.0), high=(0.0, 0.5)))
    for seed in range(3):
        old.reset(seed=seed)
        new.reset(seed=seed)
        np.testing.assert_array_equal(old.unwrapped.true_theta, new.unwrapped.true_theta)
        assert -0.5 <= old.unwrapped.true_theta[0] <= 0.0 <= old.unwrapped.true_theta[1] <= 0.5


@pytest.mark.parametrize("env_id", IDS)
def test_the_reset_option_true_delta_is_true_theta(env_id):
    truth = np.linspace(-0.3, 0.4, n_parameters(env_id))
    old, new = gym.make(env_id), gym.make(env_id)
    with warns("true_delta", "true_theta"):
        old.reset(seed=1, options={"true_delta": truth})
    new.reset(seed=1, options={"true_theta": truth})
    np.testing.assert_array_equal(old.unwrapped.true_theta, truth)
    action = np.full(truth.size, 0.1, dtype=np.float32)
    assert float(old.step(action)[1]).hex() == float(new.step(action)[1]).hex()


def test_the_info_key_delta_hat_is_theta_hat():
    env = gym.make("TwoLinkISS-v0")
    env.reset(seed=0)
    info = env.step(np.array([0.2, -0.1], dtype=np.float32))[4]
    assert "delta_hat" not in info and "delta_hat" not in list(info)  # stored once, under the new name
    with warns("delta_hat", "theta_hat"):
        np.testing.assert_array_equal(info["delta_hat"], info["theta_hat"])
    with warns("delta_hat", "theta_hat"):
        np.testing.assert_array_equal(info.get("delta_hat"), info["theta_hat"])
    assert info.get("no_such_key", 7) == 7
    with pytest.raises(KeyError):
        info["no_such_key"]
    vec = gym.make_vec("TwoLinkISS-v0", num_envs=2)
    vec.reset(seed=0)
    final = vec.step(np.zeros((2, 2), dtype=np.float32))[4]["final_info"]
    with warns("delta_hat", "theta_hat"):
        np.testing.assert_array_equal(final["delta_hat"], final["theta_hat"])


@pytest.mark.parametrize("make", [lambda: gym.make("TwoLinkISS-v0"), lambda: gym.make_vec("TwoLinkISS-v0", num_envs=2),
                                  lambda: gym.make("TwoLinkISSAdapt-v0")], ids=["single", "vector", "episodic"])
def test_true_parameters_is_true_theta(make):
    env = make()
    env.reset(seed=0)
    with warns("true_parameters", "true_theta"):
        old = env.unwrapped.true_parameters
    np.testing.assert_array_equal(old, env.unwrapped.true_theta)


def test_a_configuration_with_the_old_keys_gives_the_same_spec():
    config = three_link_defaults("row")
    old = dict(config)
    for old_key, new_key in (("theta_low", "low"), ("theta_high", "high"), ("theta_true", "true_theta")):
        old[old_key] = old.pop(new_key)
    with pytest.warns(DeprecationWarning) as caught:
        spec_old = spec_from_config(old)
    assert sorted(str(w.message).split("'")[1] for w in caught) == ["theta_high", "theta_low", "theta_true"]
    spec_new = spec_from_config(config)
    for name in ("low", "high", "true_theta", "basis"):
        np.testing.assert_array_equal(getattr(spec_old, name), getattr(spec_new, name))


def test_the_result_fields_and_the_simulator_keyword():
    sim = bandit(gym.make("TwoLinkISS-v0")).core.simulator
    spec = bandit(gym.make("TwoLinkISS-v0")).iss_spec
    true_E, E_hat = spec.E(spec.true_theta), spec.E(np.zeros(2))
    with warns("E_true", "true_E"):
        old = sim.run(E_true=true_E, E_hat=E_hat)
    new = sim.run(true_E=true_E, E_hat=E_hat)
    assert old.J.hex() == new.J.hex()
    with warns("max_abs_error", "max_abs_z"):
        np.testing.assert_array_equal(new.max_abs_error, new.max_abs_z)
    with warns("final_error", "final_z"):
        np.testing.assert_array_equal(new.final_error, new.final_z)
    with pytest.raises(ValueError, match="E_true and true_E are the same argument"):
        sim.run(E_hat, E_true=true_E, true_E=true_E)
