"""The ask/tell contract, for every registered learner: errors, the box, seeds, input properties."""

import numpy as np
import pytest
from bandits import FunctionBandit, quadratic
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

import agents
from agents.safety import SafetyLimit

LEARNERS = [name for name in agents.names() if name != "best"]  # "best" is an alias (test_make_registry)
SB3 = ["ppo", "a2c", "sac", "td3"]
SMALL = {  # fast settings: SB3 trains within a few trials (short tests reach its updates); fewer QuadGP restarts
    "ppo": dict(hyperparameters=dict(n_steps=4, batch_size=4, n_epochs=2)),
    "a2c": dict(hyperparameters=dict(n_steps=2)),
    "sac": dict(hyperparameters=dict(learning_starts=4, batch_size=4)),
    "td3": dict(hyperparameters=dict(learning_starts=4, batch_size=4)),
    "quadgp": dict(n_starts=2, gp_restarts=0),
    # SafeOpt's limit on the cost itself (key "J"): these bandits give no info entries to observe
    # (its observe/tell pairing for an info key is tested in test_safeopt.py)
    "safeopt": dict(safety=SafetyLimit(10.0, key="J")),
}
RANDOMISED = {"random": {}, "quadgp": {}, "gpucb": dict(n_candidates=300), "safeopt": dict(n_candidates=300),
              **{n: {} for n in SB3}}
DETERMINISTIC = {"mes": {}, "gpucb": {}, "safeopt": {}}  # their seed is unused (on their grids)
BATCH = {"gpucb", "random", *SB3}


def make(name, space, seed=0, **kwargs):
    return agents.make(name, space, seed=seed, **{**SMALL.get(name, {}), **kwargs})


def test_the_lists_cover_every_registered_learner():
    assert set(LEARNERS) == set(RANDOMISED) | set(DETERMINISTIC)


@pytest.mark.parametrize("name", LEARNERS)
def test_ask_tell_error_contract(name):
    env = FunctionBandit(quadratic([0.2, -0.1]), 2, low=-2.0, high=0.5)
    agent = make(name, env.action_space)
    with pytest.raises(ValueError, match="not asked"):
        agent.tell(np.zeros(2, dtype=np.float32), -1.0)
    for _ in range(6):
        a = agent.ask()
        assert a.shape == (2,) and a.dtype == np.float32 and env.action_space.contains(a)
        with pytest.raises(RuntimeError, match="ask\\(\\) called twice"):
            agent.ask()
        for bad in (None, {}, "a", [a[0]], np.append(a, 0.0), a[None, :, None]):
            with pytest.raises(ValueError, match="action"):
                agent.tell(bad, -1.0)
        with pytest.raises(ValueError, match="not asked"):
            agent.tell(a + np.float32(0.25), -1.0)
        with pytest.raises(ValueError, match="not asked"):
            agent.tell(np.stack([a, a]), [-1.0, -1.0])  # two actions, one asked
        with pytest.raises(ValueError, match="reward must be finite"):
            agent.tell(a, np.nan)
        for bad in (None, {}, "1.0", [-1.0, -2.0]):
            with pytest.raises(ValueError, match="reward"):
                agent.tell(a, bad)
        agent.tell(a, -quadratic([0.2, -0.1])(a.astype(np.float64)))
        est = agent.estimate
        assert est.shape == (2,) and est.dtype == np.float64 and env.action_space.contains(est.astype(np.float32))
    if name not in BATCH:
        with pytest.raises(NotImplementedError, match="one estimate at a time"):
            agent.ask(2)
    agent.close()


@pytest.mark.parametrize("name", LEARNERS)
def test_asked_actions_lie_in_the_box_even_when_the_optimum_is_outside(name):
    """The minimum lies beyond the box's corner (0.5, -2): learners push against the bounds;
    MES starts 0.02 from them, so its dither (amplitudes 0.1, 0.05) crosses them."""
    env = FunctionBandit(quadratic([0.8, -2.5]), 2, low=-2.0, high=0.5)
    kwargs = dict(x0=(0.48, -1.98)) if name == "mes" else {}
    agent = make(name, env.action_space, **kwargs)
    asked = []
    for _ in range(12 if name == "quadgp" else 30):
        asked.append(agent.ask())
        assert env.action_space.contains(asked[-1]), asked[-1]
        agent.tell(asked[-1], env.step(asked[-1])[1])
    if name in BATCH and name not in SB3:
        batch = agent.ask(4)
        assert all(env.action_space.contains(b) for b in batch), batch
    if name == "mes":  # its dithered probes did cross both bounds, and were clipped to them
        asked = np.array(asked)
        assert np.any(asked[:, 0] == 0.5) and np.any(asked[:, 1] == -2.0)
    agent.close()


def _actions(name, seed, n, kwargs):
    env = FunctionBandit(quadratic([0.2, -0.1]), 2)
    agent = make(name, env.action_space, seed=seed, **kwargs)
    h = agents.run(agent, env, n)
    agent.close()
    return h


@pytest.mark.parametrize("name", sorted(RANDOMISED))
def test_the_seed_decides_the_run(name):
    kwargs = RANDOMISED[name]
    n = 4 if name == "quadgp" else 12  # QuadGP: its design's Latin hypercube points come first
    first, again, other = (_actions(name, seed, n, kwargs) for seed in (7, 7, 8))
    np.testing.assert_array_equal(first.actions, again.actions)
    np.testing.assert_array_equal(first.estimates, again.estimates)
    assert not np.array_equal(first.actions, other.actions)


@pytest.mark.parametrize("name", sorted(DETERMINISTIC))
def test_deterministic_learners_do_not_depend_on_the_seed(name):
    first, other = (_actions(name, seed, 12, DETERMINISTIC[name]) for seed in (7, 8))
    np.testing.assert_array_equal(first.actions, other.actions)


# -- the tell() input contract as properties ---------------------------------------------------

_numbers = st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.integers(-10**6, 10**6))
BAD_ACTIONS = st.one_of(
    st.none(), st.text(max_size=5), st.booleans(), st.complex_numbers(),
    st.dictionaries(st.text(max_size=2), st.floats(), max_size=2),
    st.lists(st.text(max_size=2), min_size=2, max_size=2),
    st.lists(st.complex_numbers(allow_nan=False), min_size=2, max_size=2).filter(lambda v: any(z.imag for z in v)),
    st.lists(st.booleans(), min_size=2, max_size=2),
    st.lists(_numbers, min_size=0, max_size=5).filter(lambda v: len(v) != 2),  # wrong length
    st.lists(st.lists(_numbers, min_size=1, max_size=3), min_size=1, max_size=3),  # ragged or wrong shape
    st.just([10**400, 0]), st.just(np.datetime64("2020-01-01")), st.just(np.array(["0.3", "0.6"])),
    st.just([[0.1, 0.2], [0.3]]), st.just(object()),
    st.lists(st.floats(), min_size=2, max_size=2),  # any numbers: not the asked action (see assume)
)
BAD_REWARDS = st.one_of(
    st.none(), st.text(max_size=5), st.booleans(), st.complex_numbers(),
    st.dictionaries(st.text(max_size=2), st.floats(), max_size=2),
    st.sampled_from([np.nan, np.inf, -np.inf, 10**400, np.datetime64(1, "s"), "-1.0"]),
    st.lists(_numbers, min_size=2, max_size=4),  # several rewards for one action
    st.lists(_numbers, max_size=0),
    st.just([[np.nan]]),
)


class _Asked:
    """One agent per learner, asked once and kept so: every refused tell must leave it so."""

    def __init__(self):
        self.agents = {}

    def get(self, name):
        if name not in self.agents:
            env = FunctionBandit(quadratic([0.2, -0.1]), 2)
            agent = make(name, env.action_space)
            for _ in range(3):  # past the first trials, where some learners' proposals are special
                a = agent.ask()
                agent.tell(a, env.step(a)[1])
            self.agents[name] = (agent, agent.ask())
        return self.agents[name]


@pytest.fixture(scope="module")
def asked():
    pool = _Asked()
    yield pool
    for agent, _ in pool.agents.values():
        agent.close()


def _is_asked(value, action) -> bool:
    try:
        arr = np.asarray(value)
    except Exception:
        return False
    with np.errstate(over="ignore", invalid="ignore"):
        return arr.dtype.kind in "iuf" and arr.size == 2 and np.array_equal(arr.reshape(2).astype(np.float32), action)


def _refused(agent, action, reward, word):
    with pytest.raises(ValueError, match=word):
        agent.tell(action, reward)
    with pytest.raises(RuntimeError, match="ask\\(\\) called twice"):  # the asked action is still pending
        agent.ask()


@pytest.mark.parametrize("name", LEARNERS)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(bad=BAD_ACTIONS)
def test_tell_refuses_any_bad_action_naming_it(asked, name, bad):
    agent, action = asked.get(name)
    assume(not _is_asked(bad, action))
    _refused(agent, bad, -1.0, "action")


@pytest.mark.parametrize("name", LEARNERS)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(bad=BAD_REWARDS)
def test_tell_refuses_any_bad_reward_naming_it(asked, name, bad):
    agent, action = asked.get(name)
    _refused(agent, action, bad, "reward")


FINITE_REWARDS = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([-1e200, -1.7976931348623157e308, 1.7976931348623157e308, -3.5e38, -1e6, 0.0, -5e-324]),
    st.integers(-10**9, 10**9),
)
_FORMS = st.sampled_from([lambda a: a, lambda a: a.tolist(), lambda a: a.astype(np.float64)])


@pytest.mark.filterwarnings("error::RuntimeWarning")  # no overflow or NaN inside either
@pytest.mark.parametrize("name", LEARNERS)
@settings(max_examples=12, deadline=None)
@given(rewards=st.lists(FINITE_REWARDS, min_size=1, max_size=4), form=_FORMS)
@example(rewards=[-1e200, -1e200], form=lambda a: a)  # crashed QuadGP's fit (NaN)
@example(rewards=[-1.7e308, -1.0, -1.7e308], form=lambda a: a)  # crashed it too (infinity)
@example(rewards=[3.6e306, 0.0], form=lambda a: a)  # GPUCB's posterior overflowed (NaN), at one point twice
@example(rewards=[-1e200] * 4, form=lambda a: a)  # NaN losses in SB3, TD3 asked [nan, nan]
def test_valid_finite_input_never_raises(name, rewards, form):
    """Any finite rewards, in any valid form: asks stay in the box, estimates finite and in it."""
    space = FunctionBandit(quadratic([0.2, -0.1]), 2).action_space
    agent = make(name, space)
    try:
        for reward in rewards:
            a = agent.ask()
            assert space.contains(a), a
            agent.tell(form(a), reward)
            est = agent.estimate
            assert np.all(np.isfinite(est)) and space.contains(est.astype(np.float32)), est
        if name in SB3:  # the updates after those rewards left the policy usable
            for _ in range(6):
                a = agent.ask()
                assert np.all(np.isfinite(a)) and space.contains(a), a
                agent.tell(a, -1.0)
    finally:
        agent.close()


@pytest.mark.parametrize("name", LEARNERS)
def test_constructors_only_store_parameters(name):
    agent = make(name, FunctionBandit(quadratic([0.2, -0.1]), 2).action_space)
    assert [key for key in vars(agent) if key.endswith("_")] == []
