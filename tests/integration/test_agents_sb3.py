"""SB3Agent's thread: no deadlock in any order of calls, timeouts, garbage collection, pickling,
independence of agents in one process, rewards beyond float32."""

import gc
import pickle
import random
import threading
import weakref

import numpy as np
import pytest
import torch
from bandits import FunctionBandit, quadratic
from hypothesis import given, settings
from hypothesis import strategies as st

import agents
import agents.sb3
from agents.rewards import COMPRESS_LIMIT, compress

SB3 = ["ppo", "a2c", "sac", "td3"]
SMALL = {  # settings that reach SB3's updates within a few trials
    "ppo": dict(n_steps=4, batch_size=4, n_epochs=2),
    "a2c": dict(n_steps=2),
    "sac": dict(learning_starts=4, batch_size=4),
    "td3": dict(learning_starts=4, batch_size=4),
}
LIMIT = 20.0  # s: a call still blocked after this is a deadlock


def within(seconds, fn):
    """fn() in a thread, failing the test if it blocks longer than ``seconds`` (instead of hanging)."""
    out = {}

    def target():
        try:
            out["value"] = fn()
        except BaseException as exc:  # re-raised in the test's thread
            out["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        pytest.fail(f"still blocked after {seconds} s")
    if "error" in out:
        raise out["error"]
    return out["value"]


def space():
    return FunctionBandit(quadratic([0.2, -0.1]), 2).action_space


def make(name, seed=0, **kwargs):
    return agents.make(name, space(), seed=seed, hyperparameters=SMALL[name], **kwargs)


@pytest.mark.parametrize("name", SB3)
def test_estimate_can_be_read_in_any_order(name):
    """Before the first ask, between ask and tell (the trainer waits for the reward), after tell
    (it may be in a gradient step), twice in a row, after close: never blocked, always the same
    policy's action until the next tell."""
    f = quadratic([0.2, -0.1])
    agent = make(name)
    before = within(LIMIT, lambda: agent.estimate)
    for _ in range(10):  # past SMALL's first updates
        a = within(LIMIT, agent.ask)
        between = within(LIMIT, lambda: agent.estimate)
        np.testing.assert_array_equal(between, before)  # the model has not moved since
        np.testing.assert_array_equal(within(LIMIT, lambda: agent.estimate), between)
        agent.tell(a, -f(a.astype(np.float64)))
        before = within(LIMIT, lambda: agent.estimate)
        assert np.all(np.isfinite(before))
    a = within(LIMIT, agent.ask)
    agent.close()
    np.testing.assert_array_equal(within(LIMIT, lambda: agent.estimate), before)
    with pytest.raises(RuntimeError, match="closed"):
        agent.tell(a, -1.0)
    with pytest.raises(RuntimeError, match="closed"):
        agent.ask()
    agent.close()  # twice is fine


def test_waits_are_bounded_by_the_timeout():
    """While another agent's model computes (it holds the process-wide lock), set-up and the
    wait for the next action give up after ``timeout`` with a TimeoutError, then recover."""
    lock = agents.sb3._COMPUTE_LOCK
    agent = make("ppo", timeout=0.5)
    with lock:
        with pytest.raises(TimeoutError, match="timeout=0.5"):
            within(LIMIT, agent.ask)  # the model is built under the lock
    a = within(LIMIT, agent.ask)  # set-up is retried
    agent.tell(a, -1.0)
    with lock:  # the trainer cannot compute its next action
        with pytest.raises(TimeoutError, match="timeout=0.5"):
            within(LIMIT, lambda: agent.estimate)
        with pytest.raises(TimeoutError, match="timeout=0.5"):
            within(LIMIT, agent.ask)
    a = within(LIMIT, agent.ask)
    agent.tell(a, -1.0)
    assert np.all(np.isfinite(within(LIMIT, lambda: agent.estimate)))
    agent.close()
    with pytest.raises(ValueError, match="timeout must be a positive"):
        make("ppo", timeout=0).ask()


@pytest.mark.parametrize("pending", [False, True])
def test_garbage_collection_stops_the_training_thread(pending):
    agent = make("ppo")
    a = agent.ask()
    agent.tell(a, -1.0)
    if pending:
        agent.ask()  # the trainer then waits for a reward that never comes
    thread, ref = agent.trainer_.thread, weakref.ref(agent)
    del agent, a
    gc.collect()
    assert ref() is None  # nothing (the thread included) keeps the agent alive
    thread.join(LIMIT)
    assert not thread.is_alive()


def test_pickling_before_set_up_works_after_it_is_refused():
    agent = make("sac", seed=3)
    copy = pickle.loads(pickle.dumps(agent))
    assert (copy.algo, copy.seed, copy.hyperparameters) == ("SAC", 3, SMALL["sac"])
    a = agent.ask()
    with pytest.raises(TypeError, match="cannot be pickled once set up"):
        pickle.dumps(agent)
    agent.tell(a, -1.0)
    with pytest.raises(TypeError, match="cannot be pickled once set up"):
        pickle.dumps(agent)
    agent.close()
    np.testing.assert_array_equal(agents.run(copy, FunctionBandit(quadratic([0.2, -0.1]), 2), 3).actions[0],
                                  a)  # the copy starts the same run
    copy.close()


def _alone(name, seed, n):
    env = FunctionBandit(quadratic([0.2, -0.1]), 2)
    with make(name, seed) as agent:
        return agents.run(agent, env, n).actions


@pytest.mark.parametrize("name", ["ppo", "sac"])
def test_two_agents_in_one_process_run_as_they_would_alone(name):
    """SB3 seeds and draws from the process's global generators; each agent has its own."""
    n = 16
    alone = {seed: _alone(name, seed, n) for seed in (1, 2)}
    assert not np.array_equal(alone[1], alone[2])  # the seeds reach the generators
    # Interleaved in one thread.
    f = quadratic([0.2, -0.1])
    pair = {seed: make(name, seed) for seed in (1, 2)}
    rows = {seed: [] for seed in pair}
    for _ in range(n):
        for seed, agent in pair.items():
            a = agent.ask()
            rows[seed].append(a)
            agent.tell(a, -f(a.astype(np.float64)))
    for seed, agent in pair.items():
        agent.close()
        np.testing.assert_array_equal(np.array(rows[seed]), alone[seed])
    # In two threads at once (e.g. joblib's threading backend).
    out = {}
    threads = [threading.Thread(target=lambda s=seed: out.__setitem__(s, _alone(name, s, n))) for seed in (1, 2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    for seed in (1, 2):
        np.testing.assert_array_equal(out[seed], alone[seed])


def test_the_callers_global_generators_are_left_alone():
    random.seed(5), np.random.seed(5), torch.manual_seed(5)
    states = random.getstate(), np.random.get_state()[1].copy(), torch.get_rng_state().clone()
    _alone("ppo", 1, 10)
    assert random.getstate() == states[0]
    np.testing.assert_array_equal(np.random.get_state()[1], states[1])
    assert torch.equal(torch.get_rng_state(), states[2])


@pytest.mark.parametrize("name", SB3)
def test_rewards_beyond_float32_keep_training_finite(name):
    """-1e200 and -1.7e308 once gave NaN losses (PPO, A2C, SAC) and NaN actions (TD3)."""
    f = quadratic([0.2, -0.1])
    with make(name) as agent:
        for k in range(24):
            a = agent.ask()
            assert np.all(np.isfinite(a)), a
            reward = (-1e200, -1.7e308, 1e300)[k % 3] if k % 2 == 0 else -f(a.astype(np.float64))
            agent.tell(a, reward)
        assert np.all(np.isfinite(agent.estimate))
        for p in agent.model_.policy.parameters():
            assert torch.all(torch.isfinite(p))


@settings(max_examples=200, deadline=None)
@given(x=st.floats(allow_nan=False, allow_infinity=False), y=st.floats(allow_nan=False, allow_infinity=False))
def test_compress_is_monotone_bounded_and_the_identity_up_to_its_limit(x, y):
    cx, cy = float(compress(x)), float(compress(y))
    bound = COMPRESS_LIMIT * (1 + np.log(np.finfo(np.float64).max / COMPRESS_LIMIT))
    assert abs(cx) <= bound < 1e9
    if x < y:
        assert cx <= cy
    if abs(x) <= COMPRESS_LIMIT:
        assert cx == x
    else:
        assert np.sign(cx) == np.sign(x) and abs(cx) > COMPRESS_LIMIT
    np.testing.assert_array_equal(compress(np.array([x, y])), [cx, cy])


def test_compress_is_continuous_with_slope_one_at_its_limit():
    for v in (COMPRESS_LIMIT, -COMPRESS_LIMIT):
        h = 1e-4 * v  # beyond the limit the slope is limit / |x| = 1 - h / limit + O(h^2)
        assert (float(compress(v + h)) - v) / h == pytest.approx(1, abs=1e-4)
        assert float(compress(v)) == v
    assert float(compress(np.e * COMPRESS_LIMIT)) == pytest.approx(2 * COMPRESS_LIMIT, rel=1e-15)


def test_torch_threads_is_process_wide_and_none_leaves_it_alone():
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        with make("a2c", torch_threads=None) as agent:
            agent.ask()
        assert torch.get_num_threads() == 2
        with make("a2c", torch_threads=1) as agent:
            agent.ask()
        assert torch.get_num_threads() == 1  # for the whole process, not only the agent's thread
    finally:
        torch.set_num_threads(before)
