"""The work of a trial and of a step is bounded up front: in steps and step attempts, in wall-clock
time (its own status), in the memory of its records, in hold intervals, in the number of envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import iac_gym  # noqa: F401  (registers the ids)
from iac_gym.adaptation import ModelError, XSwapping
from iac_gym.engine import layout, trials
from iac_gym.envs import ISSBanditVectorEnv
from iac_gym.envs.core import MAX_NUM_ENVS
from iac_gym.envs.sb3_vec import ISSBanditSB3VecEnv
from iac_gym.simulate import TrialSimulator
from iac_gym.validate import (
    DEFAULT_MAX_STEPS,
    DEFAULT_TIME_LIMIT,
    MAX_RECORD_BYTES,
    MAX_SAMPLES,
    MAX_STEPS_LIMIT,
)

ZERO = np.zeros(2, dtype=np.float32)
FAST = settings(max_examples=25, deadline=None)


class KernelCalls:
    """Counts the kernel's calls and keeps the room of the records each was handed."""

    def __init__(self, monkeypatch):
        self.rows: list[int] = []
        inner = trials.run_kernel

        def run_kernel(terms, problem, limits, adapt, options, out, rec):
            self.rows.append(rec.t.shape[0])
            return inner(terms, problem, limits, adapt, options, out, rec)

        monkeypatch.setattr(trials, "run_kernel", run_kernel)


# -- wall-clock time ---------------------------------------------------------------------------------


def test_a_trial_past_its_time_limit_stops_with_its_own_status():
    # 10^7 steps of compiled work are allowed by the step budget; the time limit ends the trial.
    env = gym.make("TwoLinkISS-v0", max_steps=MAX_STEPS_LIMIT, t_final=1e6, measurement_rate=10.0, time_limit=0.2)
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(ZERO)
    assert info["status"] == "time_limit" and info["diverged"] and terminated
    assert reward == -env.unwrapped.iss_spec.divergence_penalty
    assert 0 < info["n_steps"] < MAX_STEPS_LIMIT


def test_the_time_limit_stops_each_trial_of_a_batch():
    vec = gym.make_vec("TwoLinkISS-v0", num_envs=2, max_steps=MAX_STEPS_LIMIT, t_final=1e6, measurement_rate=10.0,
                       time_limit=0.2)
    vec.reset(seed=0)
    _, rewards, _, _, infos = vec.step(np.zeros((2, 2), dtype=np.float32))
    assert list(infos["final_info"]["status"]) == ["time_limit", "time_limit"]
    assert np.all(rewards == -1e6)


def test_every_trial_has_a_time_limit_by_default():
    for env_id in iac_gym.ENV_IDS:
        env = gym.make(env_id).unwrapped
        assert env.iss_spec.time_limit == DEFAULT_TIME_LIMIT == 60.0
        assert env.core.trials.options(0.0, 1000.0).time_limit == 60.0


def test_a_normal_trial_is_unchanged_by_its_time_limit():
    short, unlimited = (gym.make("TwoLinkISS-v0", time_limit=limit).unwrapped for limit in (30.0, np.inf))
    for env in (short, unlimited):
        env.reset(seed=0)
    a, b = short.simulate(ZERO), unlimited.simulate(ZERO)
    assert a["status"] == b["status"] == "ok" and a["J"] == b["J"] and a["n_steps"] == b["n_steps"]


@FAST
@given(st.one_of(st.floats(max_value=0.0), st.just(float("nan")), st.booleans(), st.text(max_size=3),
                 st.complex_numbers(allow_nan=False).filter(lambda z: z.imag != 0), st.just([1.0]),
                 st.just(-10**400)))
def test_an_invalid_time_limit_is_refused_naming_it(value):
    with pytest.raises(ValueError, match="time_limit"):
        gym.make("TwoLinkISS-v0", time_limit=value)


# -- step attempts -------------------------------------------------------------------------------------


def test_rejected_step_attempts_count_against_the_budget():
    # A first step of 1 s at rtol 1e-10 is rejected again and again (each rejection shrinks it at
    # most five-fold) down to about 3e-6 s: more than ATTEMPTS_PER_STEP attempts for one step.
    spec = gym.make("TwoLinkISS-v0").unwrapped.iss_spec
    true_E, E_hat = spec.E(spec.true_theta), spec.E(np.zeros(2))

    def first_steps(first_step, max_steps):
        sim = TrialSimulator(spec.system, spec.design(), spec.reference, spec.cost_weight, spec.t_final, rtol=1e-10,
                             atol=1e-12, first_step=first_step, max_step=1.0, max_steps=max_steps)
        return sim.run(true_E, E_hat)

    tight = first_steps(1.0, 1)
    assert tight.status == "max_steps" and tight.n_steps == 0  # stopped on its 4 attempts
    assert first_steps(1e-5, 1).n_steps == 1  # a first step that is accepted at once: 1 step
    two = first_steps(1.0, 2)  # the first step's attempts use up most of the budget of 2 (8 attempts)
    assert two.status == "max_steps" and two.n_steps < 2


# -- records -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs", [dict(adaptation=XSwapping("least_squares")),
                                    dict(model_error=ModelError(viscous=1.0, coulomb=1.0))])
def test_an_unrecorded_adapting_or_model_error_trial_keeps_nothing_of_its_steps(monkeypatch, kwargs):
    calls = KernelCalls(monkeypatch)
    env = gym.make("TwoLinkISSFull-v0", **kwargs)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(4, dtype=np.float32))
    assert info["status"] == "ok" and "theta_final" in info
    assert "estimates" not in info and "trajectory" not in info
    assert calls.rows == [0]


def test_a_recorded_trial_runs_once_however_many_steps_it_takes(monkeypatch):
    calls = KernelCalls(monkeypatch)
    env = gym.make("TwoLinkISSFull-v0", adaptation=XSwapping("least_squares"), t_final=300.0,
                   measurement_rate=10.0, record_trajectory=True)  # max_step 0.1 s: 3000 steps at least
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(4, dtype=np.float32))
    assert info["status"] == "ok" and info["n_steps"] >= 3000  # more than a first guess of the room
    assert len(calls.rows) == 1  # never rerun from the start to make room
    assert info["estimates"]["theta_hat"].shape == (info["n_steps"] + 1, 4)
    assert info["trajectory"]["t"].shape == (info["n_steps"] + 1,)


def test_a_recording_beyond_the_memory_bound_is_refused_up_front():
    for kwargs in (dict(record_trajectory=True), dict(render_mode="rgb_array")):
        with pytest.raises(ValueError, match="max_steps"):
            gym.make("TwoLinkISSFull-v0", adaptation=XSwapping("least_squares"), max_steps=MAX_STEPS_LIMIT, **kwargs)
    env = gym.make("TwoLinkISSFull-v0", adaptation=XSwapping("least_squares"), max_steps=MAX_STEPS_LIMIT)
    with pytest.raises(ValueError, match="max_steps"):
        env.unwrapped.simulate(np.zeros(4), record=True)
    sim = env.unwrapped.core.simulator
    assert sim.record_bytes(sim.vector_size(env.unwrapped.core.adaptation)) > MAX_RECORD_BYTES
    # the default budget records within the bound, for every id
    for env_id in iac_gym.ENV_IDS:
        inner = gym.make(env_id, adaptation=XSwapping("least_squares")).unwrapped
        sim = inner.core.simulator
        assert sim.record_bytes(sim.vector_size(inner.core.adaptation)) <= MAX_RECORD_BYTES


# -- hold intervals --------------------------------------------------------------------------------------


def test_the_default_budget_covers_a_fast_control_rate():
    env = gym.make("TwoLinkISS-v0", control_rate=1e5)  # 2e5 hold intervals in the 2 s trial
    env.reset(seed=0)
    _, reward, _, _, info = env.step(ZERO)
    assert info["status"] == "ok" and info["n_steps"] >= 200_000
    assert reward > -2.0  # the sampled controller at 100 kHz is the continuous one, J about 1.25


@FAST
@given(rate=st.floats(0.5, 5e6), t_final=st.floats(0.5, 4.0), max_steps=st.one_of(st.none(), st.integers(1, 10**7)))
def test_a_budget_below_the_hold_intervals_is_refused_naming_both(rate, t_final, max_steps):
    intervals = int(round(rate * t_final))
    kwargs = dict(control_rate=rate, t_final=t_final, max_steps=max_steps)
    if intervals < 1 or intervals > MAX_SAMPLES:
        with pytest.raises(ValueError, match="control_rate"):
            gym.make("TwoLinkISS-v0", **kwargs)
    elif max_steps is not None and max_steps < intervals:
        with pytest.raises(ValueError, match="max_steps") as raised:
            gym.make("TwoLinkISS-v0", **kwargs)
        assert "control_rate" in str(raised.value)
    else:
        sim = gym.make("TwoLinkISS-v0", **kwargs).unwrapped.core.simulator
        assert sim.max_steps >= intervals
        default = min(MAX_STEPS_LIMIT, DEFAULT_MAX_STEPS + intervals)
        assert sim.max_steps == (default if max_steps is None else max_steps)


def test_a_changed_spec_recomputes_the_default_budget():
    spec = gym.make("TwoLinkISS-v0").unwrapped.iss_spec
    assert spec.max_steps is None and spec.simulator().max_steps == DEFAULT_MAX_STEPS
    fast = spec.replace(control_rate=1e5)
    assert fast.simulator().max_steps == DEFAULT_MAX_STEPS + 200_000


# -- the number of envs ----------------------------------------------------------------------------------


@FAST
@given(st.integers(MAX_NUM_ENVS + 1, 3 * MAX_NUM_ENVS))  # above the cap, yet cheap to build if it were accepted
def test_every_vector_env_caps_num_envs_at_one_bound(num_envs):
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec("TwoLinkISS-v0", num_envs=num_envs)
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec("TwoLinkISSAdapt-v0", num_envs=num_envs)
    with pytest.raises(ValueError, match="num_envs"):
        ISSBanditSB3VecEnv(num_envs)


def test_the_cap_on_num_envs_is_4096():
    assert MAX_NUM_ENVS == 4096
    spec = gym.make("TwoLinkISS-v0").unwrapped.iss_spec
    with pytest.raises(ValueError, match="4096"):
        ISSBanditVectorEnv(MAX_NUM_ENVS + 1, spec=spec)
    assert ISSBanditVectorEnv(MAX_NUM_ENVS, spec=spec).num_envs == MAX_NUM_ENVS


def test_attempts_per_step_is_the_documented_factor():
    assert layout.ATTEMPTS_PER_STEP == 4
