"""The constructor, ``step`` and vector-env contracts as properties (hypothesis).

Invalid input of any type raises ``ValueError`` naming the argument; valid input never gives a
non-finite reward or another exception type.
"""

import datetime

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import iac_gym  # noqa: F401
from iac_gym.envs import TwoLinkISSEnv, TwoLinkISSFullEnv, TwoLinkISSVectorEnv

SCALARS = ("t_final", "m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g", "divergence_threshold",
           "divergence_penalty", "rtol", "atol", "max_steps", "noise_std", "measurement_rate")
VECTORS = ("true_theta", "y_final")
PROPERTY = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

# Never a real number: the types of issue 11's findings d, e and f, and non-finite values.
NOT_A_NUMBER = st.one_of(
    st.none(), st.text(max_size=5), st.booleans(), st.complex_numbers(allow_infinity=True, allow_nan=True),
    st.sampled_from([float("nan"), float("inf"), -float("inf"), 10**400, -(10**400), {}, object(),
                     np.datetime64("2020-01-01"), np.timedelta64(3, "s"), datetime.date(2020, 1, 1),
                     np.array([1.0, 2.0]), "1.5", b"2", 1j, np.complex128(0.5 + 0j), np.bool_(True)]),
    st.lists(st.floats(allow_nan=False), min_size=2, max_size=3),
)


def _names(exc: pytest.ExceptionInfo, name: str) -> bool:
    return name in str(exc.value)


@PROPERTY
@given(name=st.sampled_from(SCALARS), value=NOT_A_NUMBER, cls=st.sampled_from([TwoLinkISSEnv, TwoLinkISSFullEnv]))
def test_scalar_arguments_refuse_anything_but_a_finite_real_number(name, value, cls):
    assume(not (name == "max_steps" and value is None))  # None: the default budget
    with pytest.raises(ValueError) as exc:
        cls(**{name: value})
    assert _names(exc, name), str(exc.value)


@pytest.mark.parametrize("kwargs", [dict(t_final=1e62), dict(measurement_rate=1e20), dict(max_steps=1e30),
                                    dict(max_steps=2**63), dict(max_steps=float("inf")), dict(t_final=1e-4),
                                    dict(measurement_rate=0.1), dict(y_final=1e400)])
def test_out_of_range_scalars_raise_value_errors_not_overflow(kwargs):
    """Issue 11 d and a: these raised OverflowError or ZeroDivisionError (at construction or step)."""
    (name,) = kwargs
    with pytest.raises(ValueError, match=name):
        TwoLinkISSEnv(**kwargs)


BAD_ENTRY = st.one_of(st.none(), st.text(max_size=3), st.booleans(), st.complex_numbers(),
                      st.sampled_from([float("nan"), float("inf"), 10**400, np.timedelta64(1, "s")]))


@PROPERTY
@given(name=st.sampled_from(VECTORS), data=st.data())
def test_vector_arguments_refuse_bad_entries_and_lengths(name, data):
    size = 4 if name == "true_theta" and data.draw(st.booleans()) else 2
    cls = TwoLinkISSFullEnv if size == 4 else TwoLinkISSEnv
    entries = [0.5] * size
    if data.draw(st.booleans()):
        entries[data.draw(st.integers(0, size - 1))] = data.draw(BAD_ENTRY)
        value = entries
    else:
        value = data.draw(st.one_of(NOT_A_NUMBER, st.lists(st.floats(0.5, 2.0), min_size=0, max_size=6)).filter(
            lambda v: not (isinstance(v, (list, np.ndarray)) and np.ndim(v) == 1 and len(v) == size)))  # may be valid
    with pytest.raises(ValueError) as exc:
        cls(**{name: value})
    assert _names(exc, name), str(exc.value)


@PROPERTY
@given(entry=BAD_ENTRY, where=st.tuples(st.integers(0, 1), st.integers(0, 1)))
def test_gains_refuse_bad_entries(entry, where):
    gains = [[10.0, 5.0], [10.0, 5.0]]
    gains[where[0]][where[1]] = entry
    with pytest.raises(ValueError) as exc:
        TwoLinkISSEnv(gains=gains)
    assert _names(exc, "gains"), str(exc.value)


@PROPERTY
@given(entry=BAD_ENTRY, where=st.tuples(st.integers(0, 3), st.integers(0, 3)))
def test_cost_weight_refuses_bad_entries(entry, where):
    W = np.eye(4).tolist()
    W[where[0]][where[1]] = entry
    with pytest.raises(ValueError) as exc:
        TwoLinkISSEnv(cost_weight=W)
    assert _names(exc, "cost_weight"), str(exc.value)


@pytest.mark.filterwarnings("ignore:true_theta .* lies outside the box")  # truths beyond the box on purpose
@settings(max_examples=25, deadline=None)
@given(t_final=st.floats(0.2, 4.0), y_final=st.floats(-3.0, 3.0),
       masses=st.tuples(st.floats(0.5, 20.0), st.floats(0.5, 20.0)),
       lengths=st.tuples(st.floats(0.2, 2.0), st.floats(0.2, 2.0)), kp=st.floats(1.0, 50.0), kd=st.floats(1.0, 20.0),
       truth=st.lists(st.floats(-2.0, 2.0), min_size=4, max_size=4), noise=st.sampled_from([0.0, 0.01]),
       action=st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4), full=st.booleans(), integer_steps=st.booleans())
def test_valid_configurations_give_finite_rewards(t_final, y_final, masses, lengths, kp, kd, truth, noise, action, full,
                                                   integer_steps):
    cls, d = (TwoLinkISSFullEnv, 4) if full else (TwoLinkISSEnv, 2)
    env = cls(true_theta=truth[:d], t_final=t_final, y_final=y_final, m1=masses[0], m2=masses[1], l1=lengths[0],
              l2=lengths[1], lc1=lengths[0] / 2, lc2=lengths[1] / 2, gains=[(kp, kd)] * 2, noise_std=noise,
              max_steps=20_000 if integer_steps else 2e4)
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.array(action[:d]))
    assert type(reward) is float and np.isfinite(reward) and reward <= 0
    assert terminated is True and truncated is False
    assert np.all(np.isfinite(info["theta_hat"])) and np.all(np.abs(info["theta_hat"]) <= 1)


@pytest.fixture(scope="module")
def env():
    e = TwoLinkISSEnv()
    e.reset(seed=0)
    return e


NOT_AN_ACTION = st.one_of(
    NOT_A_NUMBER.filter(lambda v: not (isinstance(v, (list, np.ndarray)) and len(v) == 2
                                       and np.all(np.isfinite(np.asarray(v, dtype=float))))),
    st.tuples(st.floats(-1, 1), BAD_ENTRY).map(list),
    st.tuples(BAD_ENTRY, st.floats(-1, 1)).map(list),
    st.sampled_from([np.array([0.3 + 1j, 0.6]), np.array(["0.3", "0.6"]), np.array([True, False]),
                     np.array(["2020-01-01", "2020-01-02"], dtype="datetime64[D]"),
                     np.array([1, 2], dtype="timedelta64[s]"), np.array([1, 2], dtype="timedelta64"),
                     [10**400, 0], [0.1, [0.2]], [[0.1, 0.2]], np.zeros(3), np.zeros((2, 1)), [], 0.3]),
)


@PROPERTY
@given(action=NOT_AN_ACTION)
def test_step_refuses_anything_but_two_finite_real_numbers(env, action):
    with pytest.raises(ValueError, match="action"):
        env.step(action)


@PROPERTY
@given(action=st.one_of(
    st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=2, max_size=2),
    st.lists(st.integers(-(10**300), 10**300), min_size=2, max_size=2),
    st.lists(st.floats(-1.0, 1.0, width=32), min_size=2, max_size=2).map(lambda v: np.array(v, dtype=np.float32))))
def test_step_accepts_any_two_finite_reals_and_clips_them(env, action):
    _, reward, *_, info = env.step(action)
    a = np.asarray(action, dtype=np.float64)
    assert np.isfinite(reward) and reward <= 0
    np.testing.assert_array_equal(info["theta_hat"], np.clip(a, -1, 1))
    assert info["clipped"] == bool(np.any(np.abs(a) > 1))


@pytest.fixture(scope="module")
def vec():
    return gym.make_vec("TwoLinkISS-v0", num_envs=3)


@PROPERTY
@given(seed=st.one_of(st.floats(allow_nan=True), st.text(max_size=3), st.booleans(), st.integers(max_value=-1),
                      st.complex_numbers(), st.just({}),
                      st.lists(st.integers(0, 100), min_size=0, max_size=5).filter(lambda v: len(v) != 3),
                      st.lists(st.one_of(st.floats(), st.text(max_size=2), st.booleans()), min_size=3, max_size=3)))
def test_vector_reset_refuses_bad_seeds(vec, seed):
    with pytest.raises(ValueError, match="seed"):
        vec.reset(seed=seed)


@PROPERTY
@given(seed=st.one_of(st.none(), st.integers(0, 2**32), st.lists(st.one_of(st.none(), st.integers(0, 2**32)),
                                                                 min_size=3, max_size=3)))
def test_vector_reset_accepts_integer_seeds(vec, seed):
    obs, info = vec.reset(seed=seed)
    assert obs.shape == (3, 1) and info == {}


@pytest.mark.parametrize("num_envs", [None, 1.5, 2.0, 0, -1, "2", True, [2], 1j])
def test_vector_env_refuses_a_bad_num_envs(num_envs):
    with pytest.raises(ValueError, match=r"num_envs must be an integer in \[1, 4096\]"):
        TwoLinkISSVectorEnv(num_envs)
    with pytest.raises(ValueError, match=r"num_envs must be an integer in \[1, 4096\]"):
        gym.make_vec("TwoLinkISS-v0", num_envs=num_envs)


@PROPERTY
@given(bad=NOT_A_NUMBER, where=st.tuples(st.integers(0, 2), st.integers(0, 1)))
def test_vector_step_refuses_bad_entries(vec, bad, where):
    actions = [[0.1, 0.2] for _ in range(3)]
    actions[where[0]][where[1]] = bad
    with pytest.raises(ValueError, match="action"):
        vec.step(actions)


SPEC_SCALARS = ("t_final", "rtol", "atol", "max_steps", "noise_std", "measurement_rate", "divergence_threshold",
                "divergence_penalty")


@PROPERTY
@given(name=st.sampled_from(SPEC_SCALARS), value=NOT_A_NUMBER, env_id=st.sampled_from(
    ["ThreeLinkISS-v0", "ThreeLinkISSFull-v0", "SoftLandingISS-v0"]))
def test_configured_presets_refuse_bad_spec_fields(name, value, env_id):
    assume(not (name == "max_steps" and value is None))  # None: the default budget
    with pytest.raises(ValueError) as exc:
        gym.make(env_id, **{name: value})
    assert _names(exc, name), str(exc.value)


@PROPERTY
@given(value=NOT_A_NUMBER, case=st.sampled_from([("ThreeLinkISS-v0", "m3"), ("ThreeLinkISS-v0", "lc1"),
                                                 ("SoftLandingISS-v0", "k"), ("SoftLandingISS-v0", "x0")]))
def test_configured_presets_refuse_bad_physical_constants(value, case):
    env_id, name = case
    with pytest.raises(ValueError) as exc:
        gym.make(env_id, **{name: value})
    assert _names(exc, name), str(exc.value)


@pytest.mark.parametrize("env_id", iac_gym.ENV_IDS)
def test_unknown_arguments_name_the_closest_valid_ones(env_id):
    with pytest.raises(ValueError, match=r"unknown argument of this environment: 'noise' \(did you mean 'noise_std'"):
        gym.make(env_id, noise=0.01)
    with pytest.raises(ValueError, match=r"'gain' \(did you mean 'gains'.*the arguments are .*true_theta"):
        gym.make_vec(env_id, num_envs=2, gain=1.0)


def test_a_system_constant_with_a_typo_names_the_constant():
    with pytest.raises(ValueError, match=r"'kk' \(did you mean 'k'\?\)"):
        gym.make("SoftLandingISS-v0", kk=1.0)
