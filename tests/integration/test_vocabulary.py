"""One vocabulary for every registered id: the truth is ``true_theta``, the info has the generic keys.

The two-link ids (built by ``two_link_spec``) also take the paper's ``true_delta`` as an alias,
bitwise the same environment; the others refuse it with a message that says to use ``true_theta``.
Every id's step info holds what the generic ``ISSBanditEnv`` of its spec puts there, with the
same values; the two-link ids add the arm's names.
"""

from functools import cache

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import iac_gym
from iac_gym.envs import ISSBanditEnv

IDS = list(iac_gym.ENV_IDS) + list(iac_gym.EPISODIC_IDS)
TWO_LINK = ["TwoLinkISS-v0", "TwoLinkISSFull-v0", "TwoLinkISSAdapt-v0"]  # built by two_link_spec
OTHERS = [i for i in IDS if i not in TWO_LINK]
GENERIC_TRAJECTORY = ("t", "xi", "xi_ref", "y", "y_ref", "u", "cost")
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


def test_the_id_lists_cover_every_registration():
    assert set(TWO_LINK) <= set(IDS) and sorted(TWO_LINK + OTHERS) == sorted(IDS)
    for env_id in TWO_LINK:
        entry_point = gym.spec(env_id).entry_point
        assert entry_point.startswith("iac_gym.envs.checker:")  # the class of that name, in the checker
        module = getattr(iac_gym.envs, entry_point.split(":")[1]).__module__
        assert module in ("iac_gym.envs.two_link_iss", "iac_gym.envs.adapt")


@PROPERTY
@given(data=st.data())
def test_every_id_takes_true_theta_and_its_plant_runs_with_it(env_id, data):
    """J vanishes at theta_hat = true_theta (z = 0 is invariant there) and not at theta_hat = 0."""
    truth = data.draw(truths(env_id))
    trials = bandit(gym.make(env_id, true_theta=truth))
    np.testing.assert_array_equal(trials.true_parameters, truth)
    np.testing.assert_array_equal(trials.iss_spec.true_theta, truth)
    at_truth, at_zero = trials.simulate(truth), trials.simulate(np.zeros_like(truth))
    assert at_truth["status"] == "ok" and at_zero["J"] > 0
    assert at_truth["J"] <= 1e-12 * at_zero["J"], (at_truth["J"], at_zero["J"])


@PROPERTY
@given(data=st.data())
@pytest.mark.parametrize("env_id", TWO_LINK)
def test_true_delta_is_bitwise_an_alias_of_true_theta(env_id, data):
    truth = data.draw(truths(env_id))
    d = truth.size
    actions = data.draw(st.lists(st.lists(st.floats(-1.2, 1.2), min_size=d, max_size=d), min_size=1, max_size=3))
    kwargs = data.draw(st.sampled_from([{}, {"noise_std": 0.01}]))
    by_theta, by_delta = gym.make(env_id, true_theta=truth, **kwargs), gym.make(env_id, true_delta=truth, **kwargs)
    np.testing.assert_array_equal(bandit(by_delta).iss_spec.true_theta, bandit(by_theta).iss_spec.true_theta)
    a0 = np.array(actions[0], dtype=np.float32)
    trials = [bandit(by_theta), bandit(by_delta)]
    for t in trials:  # a trial at the constructor's truth (the episodic env's resets draw another)
        t.reset(seed=5)
    assert trials[0].simulate(a0)["J"].hex() == trials[1].simulate(a0)["J"].hex()
    by_theta.reset(seed=7)
    by_delta.reset(seed=7)
    for action in actions:
        a = np.array(action, dtype=np.float32)
        _, r_theta, *_, i_theta = by_theta.step(a)
        _, r_delta, *_, i_delta = by_delta.step(a)
        assert (float(r_theta).hex(), i_theta["n_steps"]) == (float(r_delta).hex(), i_delta["n_steps"])


@pytest.mark.parametrize("env_id", TWO_LINK)
@pytest.mark.parametrize("same", [True, False], ids=["same-values", "different-values"])
def test_true_theta_and_true_delta_together_is_a_value_error_naming_both(env_id, same):
    d = n_parameters(env_id)
    theta, delta = np.full(d, 0.1), np.full(d, 0.1 if same else 0.2)
    with pytest.raises(ValueError, match="true_theta and true_delta"):
        gym.make(env_id, true_theta=theta, true_delta=delta)


@pytest.mark.parametrize("env_id", TWO_LINK)
def test_a_bad_truth_is_named_as_it_was_passed(env_id):
    for name in ("true_theta", "true_delta"):
        with pytest.raises(ValueError, match=f"{name} must have {n_parameters(env_id)} entries"):
            gym.make(env_id, **{name: (0.1,)})
        with pytest.raises(ValueError, match=f"{name} must hold real numbers"):
            gym.make(env_id, **{name: [None] * n_parameters(env_id)})


@pytest.mark.parametrize("env_id", OTHERS)
def test_true_delta_elsewhere_is_a_value_error_that_says_to_use_true_theta(env_id):
    d = n_parameters(env_id)
    for make in (lambda **kw: gym.make(env_id, **kw), lambda **kw: gym.make_vec(env_id, num_envs=2, **kw)):
        with pytest.raises(ValueError, match="true_delta .*use true_theta"):
            make(true_delta=np.zeros(d))


def limit(env_id: str) -> dict:
    """An input limit far above any input of the trial: the same J, plus ``saturated_fraction``."""
    return {"tau_max": 1e9} if env_id in TWO_LINK else {"input_limit": 1e9}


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
        generic_env.reset(seed=3, options={"true_theta": env.unwrapped.true_parameters})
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
    np.testing.assert_array_equal(info["delta_hat"], info["theta_hat"])
    assert info["delta_hat"] is not info["theta_hat"]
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
