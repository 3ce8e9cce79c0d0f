"""The X-swapping identifier inside a trial, plant model error, and the model-based learners (issue 10).

References: scipy's Radau on a plain-numpy augmented closed loop (``reference_models.
xswapping_closed_loop``, sharing no code with the compiled trial; the arm's H, C, G from the
plain-numpy ``iac_gym.paper_model``), and the identifier's theory on a synthetic first-order plant.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import scipy.integrate
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_models import xswapping_closed_loop
from toy_systems import Excitation

import agents
import iac_gym  # noqa: F401
from iac_gym.adaptation import ModelError, XSwapping
from iac_gym.control import ISSDesign
from iac_gym.envs import entry_basis
from iac_gym.paper_model import PAPER, robot_matrices
from iac_gym.reference import PolynomialReference
from iac_gym.simulate import TrialSimulator

RTOL = 1e-6


def arm_model(params):
    """(b, A, Q) of the two-link arm in the class form, xi = [q1, q1', q2, q2'], plain numpy."""
    def model(xi, t):
        q, qd = xi[0::2], xi[1::2]
        H, C, G = robot_matrices(q, qd, params)
        Hinv = np.linalg.inv(H)
        return -Hinv @ (C @ qd + G), Hinv, -G
    return model


def radau_adaptive(env, theta0, xswap, model_error=None, rtol=1e-11, atol=1e-12):
    """(J, theta_final) of one adapting trial of a two-link env by Radau on the plain-numpy loop."""
    spec = env.unwrapped.iss_spec
    arm = spec.system
    me = ModelError() if model_error is None else model_error
    plant_params = dict(PAPER)
    if me.payload:
        heavy = arm.with_payload(me.payload)
        plant_params.update(m2=heavy.m2, lc2=heavy.lc2, I2=heavy.I2)
    viscous, coulomb = me.friction(2)
    d = spec.n_parameters
    law = "gradient" if xswap is None else xswap.law
    f = xswapping_closed_loop(arm_model(PAPER), arm_model(plant_params), (2, 2), [list(k) for k in spec.gains],
                              spec.reference.coeffs, spec.cost_weight,
                              env.unwrapped.iss_spec.E(env.unwrapped.true_theta), spec.basis, spec.low,
                              spec.high, law, xswap.gain if xswap else 0.0, xswap.filter_pole if xswap else 1.0,
                              xswap.normalisation if xswap else 0.0, viscous, coulomb, me.coulomb_speed)
    x0 = np.zeros(4 + 1 + d + 2 + 2 * d + (d * d if law == "least_squares" else 0))
    x0[5:5 + d] = theta0
    if law == "least_squares":
        x0[5 + 3 * d + 2:] = (xswap.gain * np.eye(d)).ravel()
    sol = scipy.integrate.solve_ivp(f, (0.0, spec.t_final), x0, method="Radau", rtol=rtol, atol=atol)
    assert sol.success, sol.message
    return sol.y[4, -1], sol.y[5:5 + d, -1]


@pytest.mark.slow
@pytest.mark.parametrize("env_id, xswap, model_error", [
    ("TwoLinkISS-v0", XSwapping(law="gradient", gain=20.0), None),
    ("TwoLinkISS-v0", XSwapping(law="least_squares"), None),
    ("TwoLinkISSFull-v0", XSwapping(law="least_squares", filter_pole=2.0, normalisation=0.5),
     ModelError(viscous=(2.0, 1.0), coulomb=0.5, coulomb_speed=0.05, payload=1.0)),
])
def test_xswapping_trial_matches_radau(env_id, xswap, model_error):
    env = gym.make(env_id, adaptation=xswap, model_error=model_error)
    env.reset(seed=0)
    d = env.action_space.shape[0]
    theta0 = np.zeros(d)
    info = env.unwrapped.simulate(theta0)
    assert info["status"] == "ok"
    J_ref, theta_ref = radau_adaptive(env, theta0, xswap, model_error)
    assert abs(info["J"] - J_ref) <= RTOL * J_ref
    np.testing.assert_allclose(info["theta_final"], theta_ref, rtol=RTOL, atol=0)
    assert np.max(np.abs(theta_ref - theta0)) > 0.05  # the estimate did move: the comparison means something


@pytest.mark.slow
def test_model_error_without_identifier_matches_radau():
    me = ModelError(viscous=3.0, coulomb=1.0, payload=2.0)
    env = gym.make("TwoLinkISS-v0", model_error=me)
    env.reset(seed=0)
    info = env.unwrapped.simulate([0.3, 0.6])
    J_ref, _ = radau_adaptive(env, np.array([0.3, 0.6]), None, me)
    assert abs(info["J"] - J_ref) <= RTOL * J_ref
    assert J_ref > 0.1  # at the true E the nominal plant gives J = 0: the model error is felt


def test_no_identifier_no_model_error_is_the_plain_trial():
    env = gym.make("TwoLinkISS-v0").unwrapped
    spec, sim = env.iss_spec, env.core.simulator
    for theta in ([0.0, 0.0], [1.0, -1.0], [0.25, 0.65]):
        plain = sim.run(env.iss_spec.E(env.true_theta), spec.E(np.array(theta)))
        held = sim.adaptation(spec.basis, spec.low, spec.high)
        adaptive = sim.run_adaptive(env.iss_spec.E(env.true_theta), held, np.array(theta), record=True)
        assert abs(adaptive.J - plain.J) <= 1e-6 * plain.J
        estimates = adaptive.estimates["theta_hat"]
        np.testing.assert_array_equal(estimates, np.broadcast_to(theta, estimates.shape))


def excitation_simulator(**system):
    return TrialSimulator(Excitation(**system), ISSDesign((1,), [(2.0,)]), PolynomialReference([[0.0]]),
                          np.eye(1), t_final=20.0)


def run_identifier(sim, truth, law, trials):
    basis = entry_basis((1, 2), [(0, 0), (0, 1)])
    low, high = -5 * np.ones(2), 5 * np.ones(2)
    theta, gamma = np.zeros(2), None
    true_E = np.tensordot(truth, basis, axes=1)
    # least squares' gain decays like 1/t (its error too): start it high
    identifier = sim.adaptation(basis, low, high, XSwapping(law=law, gain=1000.0 if law == "least_squares" else 10.0))
    for _ in range(trials):
        out = sim.run_adaptive(true_E, identifier, theta, gamma0=gamma)
        assert out.status == "ok"
        theta = out.theta_final
        gamma = out.gamma_final if law == "least_squares" else None
    return theta


@pytest.mark.parametrize("law", ["gradient", "least_squares"])
def test_identifier_converges_with_persistent_excitation_and_stalls_without(law):
    truth = np.array([0.7, -0.4])
    exciting = run_identifier(excitation_simulator(s=1.0), truth, law, trials=8)
    assert np.max(np.abs(exciting - truth)) < 1e-3
    # Q = (1, 1) at every instant: only theta_1 + theta_2 is seen; theta_1 - theta_2 never moves.
    flat = run_identifier(excitation_simulator(c=1.0, s=0.0), truth, law, trials=3)
    assert abs(flat.sum() - truth.sum()) < 1e-3
    assert abs(flat[0] - flat[1]) < 1e-9  # stalled at its initial value 0, the truth's is 1.1


def test_projection_keeps_the_estimate_in_the_box():
    # The truth lies outside the box and the gain is high: the estimate runs into the bound.
    env = gym.make("TwoLinkISS-v0", true_theta=(1.6, -0.2), adaptation=XSwapping(law="gradient", gain=100.0))
    env.reset(seed=0)
    info = env.unwrapped.simulate([0.0, 0.0], record=True)
    est = info["estimates"]["theta_hat"]
    assert info["status"] == "ok"
    assert np.all(est >= -1.0) and np.all(est <= 1.0)
    assert est[:, 0].max() == 1.0  # it reached the face and stayed on it
    inner = env.unwrapped  # the same trial in a box 5 times wider: the estimate would leave [-1, 1]
    sim = inner.core.simulator
    wide_box = sim.adaptation(inner.iss_spec.basis, -5 * np.ones(2), 5 * np.ones(2),
                              XSwapping(law="gradient", gain=100.0))
    wide = sim.run_adaptive(inner.iss_spec.E(inner.true_theta), wide_box, np.zeros(2), record=True)
    assert wide.estimates["theta_hat"][:, 0].max() > 1.05  # without the bound the estimate would leave the box


@pytest.mark.parametrize("true_theta", [(-1.6, 0.2), (1.6, -0.2)])
@pytest.mark.filterwarnings("ignore:true_theta .* lies outside the box")
def test_projection_holds_the_estimate_on_either_face_at_no_extra_cost(true_theta):
    # The truth beyond the lower (or upper) face: the estimate runs into that face and stays on it,
    # its derivative zeroed there. A derivative left pushing outwards (the estimate only put back
    # after each step) makes the trial stiff: many times the steps of the same trial in a box wide
    # enough never to bind.
    gain = 100.0
    env = gym.make("TwoLinkISS-v0", true_theta=true_theta, adaptation=XSwapping(law="gradient", gain=gain))
    env.reset(seed=0)
    info = env.unwrapped.simulate([0.0, 0.0], record=True)
    est = info["estimates"]["theta_hat"]
    face = float(np.sign(true_theta[0]))
    assert info["status"] == "ok"
    assert np.all(est >= -1.0) and np.all(est <= 1.0)
    assert np.any(est[:, 0] == face)  # it reached the face
    inner = env.unwrapped
    sim = inner.core.simulator
    wide_box = sim.adaptation(inner.iss_spec.basis, -5 * np.ones(2), 5 * np.ones(2),
                              XSwapping(law="gradient", gain=gain))
    wide = sim.run_adaptive(inner.iss_spec.E(inner.true_theta), wide_box, np.zeros(2), record=True)
    assert (face * wide.estimates["theta_hat"][:, 0]).max() > 1.05  # without the bound it would leave the box
    assert info["n_steps"] <= 1.5 * wide.n_steps, (info["n_steps"], wide.n_steps)


@pytest.mark.parametrize("env_id", ["TwoLinkISS-v0", "TwoLinkISSFull-v0"])
def test_batch_least_squares_is_exact_from_one_noiseless_trial(env_id):
    env = gym.make(env_id, adaptation=XSwapping(law="filters"), record_trajectory=True)
    learner = agents.BatchLeastSquares(env.action_space)
    history = agents.run(learner, env, n_trials=1, seed=0)
    assert learner.gram_condition_ < 1e3  # well conditioned along the reference
    truth = env.unwrapped.true_theta
    np.testing.assert_allclose(history.estimates[0], truth, rtol=1e-6, atol=0)


def test_model_free_learners_cannot_read_the_trajectory():
    env = gym.make("TwoLinkISS-v0", record_trajectory=True, adaptation=XSwapping(law="filters"))
    seen = []
    for name in ("mes", "gpucb", "quadgp", "random"):
        learner = agents.make(name, env.action_space, seed=0)
        assert learner.info_keys == ()
        learner.observe = lambda info, _s=seen: _s.append(info)  # would record anything run handed over
        told = []
        tell = learner.tell
        learner.tell = lambda *args, _t=told, _f=tell: (_t.append(args), _f(*args))
        agents.run(learner, env, n_trials=3, seed=0)
        assert all(len(args) == 2 and np.ndim(args[1]) == 0 for args in told)  # (action, reward) only
    assert seen == []


def test_run_hands_a_model_based_learner_only_what_it_names():
    env = gym.make("TwoLinkISS-v0", record_trajectory=True, adaptation=XSwapping(law="filters"))
    learner = agents.BatchLeastSquares(env.action_space)
    got = []
    observe = learner.observe
    learner.observe = lambda info: (got.append(sorted(info)), observe(info))
    agents.run(learner, env, n_trials=2, seed=0)
    assert got == [["trajectory"], ["trajectory"]]
    with pytest.raises(ValueError, match="trajectory"):
        agents.run(agents.BatchLeastSquares(env.action_space), gym.make("TwoLinkISS-v0"), n_trials=1)


def test_least_squares_gain_carries_across_reset_and_restarts_with_a_seed():
    env = gym.make("TwoLinkISS-v0", adaptation=XSwapping(law="least_squares"))
    env.reset(seed=0)
    first = env.step(np.zeros(2, dtype=np.float32))[4]
    env.reset()
    second = env.step(np.zeros(2, dtype=np.float32))[4]
    env.reset(seed=0)
    third = env.step(np.zeros(2, dtype=np.float32))[4]
    assert not np.allclose(first["theta_final"], second["theta_final"])  # a smaller gain the second time
    np.testing.assert_array_equal(first["theta_final"], third["theta_final"])


def test_online_identifier_learns_trial_to_trial():
    env = gym.make("TwoLinkISS-v0", adaptation=XSwapping(law="least_squares"))
    history = agents.run(agents.OnlineIdentifier(env.action_space), env, n_trials=5, seed=0)
    assert np.all(np.diff(history.costs) < 0)
    np.testing.assert_array_equal(history.actions[1:], history.estimates[:-1].astype(np.float32))


@pytest.mark.parametrize("kwargs", [dict(adaptation=XSwapping(law="least_squares")),
                                    dict(adaptation=XSwapping(law="gradient", gain=30.0), noise_std=0.01),
                                    dict(model_error=ModelError(viscous=0.5, payload=0.3), noise_std=0.01)],
                         ids=["least-squares", "gradient-noisy", "model-error-noisy"])
def test_vector_env_adapts_exactly_as_single_envs_step_for_step(kwargs):
    """Each env of the batched adapting trial is the single env's trial, bitwise: its own noise,
    and its own least-squares gain carried from step to step and restarted by a seeded reset."""
    n = 3
    vec = gym.make_vec("TwoLinkISS-v0", num_envs=n, **kwargs)
    singles = [gym.make("TwoLinkISS-v0", **kwargs).unwrapped for _ in range(n)]
    rng = np.random.default_rng(5)
    for seed in (4, 9):
        vec.reset(seed=seed)
        for i, env in enumerate(singles):
            env.reset(seed=seed + i)
        for _ in range(3):
            actions = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
            _, rewards, *_, infos = vec.step(actions)
            final = infos["final_info"]
            assert final["theta_final"].shape == (n, 2)
            for i, env in enumerate(singles):
                _, reward, *_, info = env.step(actions[i])
                env.reset()  # the vector env's same-step autoreset
                assert rewards[i] == reward
                assert "estimates" not in info  # a time series: neither records one unless asked
                assert sorted(info) == sorted(k for k in final if not k.startswith("_") and final["_" + k][i])
                for key, value in info.items():
                    np.testing.assert_array_equal(final[key][i], value, err_msg=key)


anything = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                     st.text(max_size=3), st.lists(st.floats(-5, 5), max_size=3), st.complex_numbers())


@settings(max_examples=60, deadline=None)
@given(gain=anything, pole=anything, nu=anything, law=st.one_of(anything, st.sampled_from(["gradient", "filters"])))
def test_xswapping_input_contract(gain, pole, nu, law):
    try:
        x = XSwapping(law=law, gain=gain, filter_pole=pole, normalisation=nu)
    except ValueError:
        return
    assert x.gain > 0 and np.isfinite(x.gain) and x.filter_pole > 0 and x.normalisation >= 0


@settings(max_examples=60, deadline=None)
@given(viscous=anything, coulomb=anything, speed=anything, payload=anything)
def test_model_error_input_contract(viscous, coulomb, speed, payload):
    try:
        me = ModelError(viscous=viscous, coulomb=coulomb, coulomb_speed=speed, payload=payload)
        me.friction(2)
    except ValueError:
        return
    assert np.all(np.isfinite(me.viscous)) and np.all(me.viscous >= 0) and me.coulomb_speed > 0


@pytest.mark.parametrize("kwargs, match", [
    ({"adaptation": "least_squares"}, "adaptation"), ({"adaptation": 1.0}, "adaptation"),
    ({"model_error": {"viscous": 1.0}}, "model_error"),
    ({"model_error": ModelError(viscous=(1.0, 2.0, 3.0))}, "viscous"),
])
def test_env_refuses_bad_adaptation_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("TwoLinkISS-v0", **kwargs)


def test_payload_needs_the_two_link_arm():
    with pytest.raises(ValueError, match="payload"):
        gym.make("ThreeLinkISS-v0").unwrapped.iss_spec.replace(model_error=ModelError(payload=1.0))


def test_law_codes_are_the_kernels():
    from iac_gym.engine import layout as kernel

    codes = {"filters": kernel.LAW_FILTERS, "gradient": kernel.LAW_GRADIENT, "least_squares": kernel.LAW_LEAST_SQUARES}
    assert {law: XSwapping(law=law).law_code for law in codes} == codes


@pytest.mark.parametrize("env_id", ["TwoLinkISS-v0", "TwoLinkISSFull-v0"])
@pytest.mark.parametrize("law", ["filters", "gradient", "least_squares"])
def test_the_adapting_jacobian_is_the_derivative_of_the_adapting_field(env_id, law):
    """The integrator's Jacobian of an adapting trial (its identifier rows written out by hand)
    against central differences of the adapting field itself, at random states inside the box
    (no projection)."""
    env = gym.make(env_id, adaptation=XSwapping(law=law, gain=3.0, filter_pole=1.5, normalisation=0.7))
    core, spec = env.unwrapped.core, env.unwrapped.iss_spec
    trials, adaptation = core.trials, core.adaptation
    d, (i_theta, i_omega0, _, i_gamma, N) = adaptation.d, adaptation.slots
    n = spec.system.n_states
    true_E, E_hat = spec.E(spec.true_theta), np.zeros_like(spec.E(spec.true_theta))
    rng = np.random.default_rng(7)
    for _ in range(3):
        y = np.zeros(N)
        y[:n] = rng.normal(0, 0.05, n)
        y[n] = rng.uniform(0, 1)
        y[i_theta:i_theta + d] = rng.uniform(-0.8, 0.8, d)
        y[i_omega0:i_gamma] = rng.normal(0, 1.0, i_gamma - i_omega0)
        if law == "least_squares":
            R = rng.normal(0, 1.0, (d, d))
            y[i_gamma:] = (R @ R.T + d * np.eye(d)).ravel()
        t = rng.uniform(0.1, 1.9)
        jac, ft = trials.vector_jacobian(t, y, true_E, E_hat, adaptation)
        field = lambda t_, y_: trials.vector_field(t_, y_, true_E, E_hat, adaptation)[0]  # noqa: E731
        fd = np.empty((N, N))
        for k in range(N):
            h = 1e-6 * max(1.0, abs(y[k]))
            up, down = y.copy(), y.copy()
            up[k] += h
            down[k] -= h
            fd[:, k] = (field(t, up) - field(t, down)) / (2 * h)
        h = 1e-6
        fd_t = (field(t + h, y) - field(t - h, y)) / (2 * h)
        scale = np.abs(fd).max(axis=1, keepdims=True) + 1.0
        np.testing.assert_allclose(jac / scale, fd / scale, atol=2e-5)
        np.testing.assert_allclose(ft / scale[:, 0], fd_t / scale[:, 0], atol=2e-5)
