"""Invalid input of any type gets a ValueError naming the argument, where the value enters: the
reference, truth schedules and boxes, the spec's bounds, the control rate, the regressor size;
valid input never yields NaN, inf or another exception."""

from __future__ import annotations

import dataclasses
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import iac_gym  # noqa: F401  (registers the ids)
from iac_gym.envs import ISSBanditSpec
from iac_gym.envs.drift import RandomDraw
from iac_gym.reference import MAX_COEFFICIENTS, PolynomialReference

FAST = settings(max_examples=30, deadline=None)
ZERO = np.zeros(2, dtype=np.float32)
F32_MAX = float(np.finfo(np.float32).max)

# Anything that is not a real number: strings, bools, None, complex, dicts, too large for a float.
NOT_REAL = st.one_of(st.text(max_size=4), st.booleans(), st.none(), st.just(10**400), st.just(-(10**400)),
                     st.complex_numbers(allow_nan=False).filter(lambda z: z.imag != 0), st.dictionaries(
                         st.text(max_size=2), st.integers(), min_size=1, max_size=2), st.just(object()),
                     st.just(np.datetime64("2024-01-01")))


def two_link_spec(**changes) -> ISSBanditSpec:
    return gym.make("TwoLinkISS-v0").unwrapped.iss_spec.replace(**changes)


# -- the reference ---------------------------------------------------------------------------------


@FAST
@given(st.one_of(NOT_REAL, st.lists(NOT_REAL, min_size=1, max_size=3),
                 st.lists(st.lists(NOT_REAL, min_size=2, max_size=2), min_size=1, max_size=2)))
def test_a_reference_of_anything_but_real_numbers_is_refused_naming_it(coeffs):
    with pytest.raises(ValueError, match="reference"):
        PolynomialReference(coeffs)


@pytest.mark.parametrize("coeffs", [{"a": 1}, [[1j, 0]], [10**400], "abc", True, [["0.5", "1"]], [[True, 0.0]],
                                    [[np.nan, 0.0]], [[np.inf]], [], [[]], [[[0.0]]], np.zeros((1, 0)),
                                    [[1.0, 2.0], [3.0]]])
def test_the_issue_examples_of_a_bad_reference_are_refused(coeffs):
    with pytest.raises(ValueError, match="reference"):
        PolynomialReference(coeffs)


def test_a_reference_of_too_many_coefficients_is_refused_naming_the_bound():
    PolynomialReference(np.zeros((2, MAX_COEFFICIENTS)))
    with pytest.raises(ValueError, match=f"reference.*{MAX_COEFFICIENTS}"):
        PolynomialReference(np.zeros((1, 200)))  # 200: factorial(171) once overflowed a float


@FAST
@given(coeffs=st.lists(st.floats(-1e300, 1e300), min_size=1, max_size=MAX_COEFFICIENTS), order=st.integers(0, 4))
def test_a_valid_reference_gives_a_finite_derivative_table_or_a_named_error(coeffs, order):
    try:
        ref = PolynomialReference([coeffs])
    except ValueError as exc:  # only when its derivatives overflow
        assert "reference" in str(exc)
        return
    # the largest coefficient of the table, exactly: |c_k| k! / (k - d)! for d <= order
    largest = max(abs(c) * math.perm(k, d) for k, c in enumerate(coeffs) for d in range(min(order, k) + 1))
    try:
        table = ref.derivative_table(order)
    except ValueError as exc:  # only if a derivative's coefficient is beyond a float
        assert "reference" in str(exc) and largest > np.finfo(np.float64).max
        return
    assert table.shape == (1, order + 1, len(coeffs)) and np.all(np.isfinite(table))


def test_a_reference_whose_derivatives_overflow_is_refused_at_the_spec():
    huge = np.zeros((2, 12))
    huge[:, 11] = 1e307  # 11 * 10 * 1e307: the second derivative overflows
    with pytest.raises(ValueError, match="reference"):
        two_link_spec(reference=PolynomialReference(huge))


# -- truth boxes -----------------------------------------------------------------------------------


@FAST
@given(width=st.floats(9e307, 1.7976931348623157e308))
def test_a_truth_draw_wider_than_a_float_is_refused_naming_it(width):
    assert width - (-width) == math.inf
    with pytest.raises(ValueError, match="low|high"):
        RandomDraw(low=[-width] * 2, high=[width] * 2)


def test_a_wide_finite_truth_draw_gives_finite_truths():
    env = gym.make("TwoLinkISS-v0", truth_schedule=RandomDraw(low=[-1e300] * 2, high=[1e300] * 2))
    env.reset(seed=0)
    _, reward, *_ = env.step(ZERO)
    assert np.all(np.isfinite(env.unwrapped.true_theta)) and np.isfinite(reward)
    adapt = gym.make("TwoLinkISSAdapt-v0", truth_draw=RandomDraw(low=[-1e300] * 2, high=[1e300] * 2))
    adapt.reset(seed=0)
    assert np.all(np.isfinite(adapt.unwrapped.true_theta))


# -- the action box --------------------------------------------------------------------------------


@FAST
@given(bound=st.floats(F32_MAX * 1.0001, 1e308), side=st.sampled_from(["low", "high", "both"]))
def test_bounds_beyond_float32_are_refused_naming_them(bound, side):
    low, high = [-1.0, -1.0], [1.0, 1.0]
    if side in ("low", "both"):
        low = [-bound, -1.0]
    if side in ("high", "both"):
        high = [1.0, bound]
    with pytest.raises(ValueError, match="low" if side != "high" else "high"):
        two_link_spec(low=low, high=high)


def test_the_largest_float32_bounds_give_a_finite_box():
    env = gym.make("TwoLinkISS-v0")
    spec = env.unwrapped.iss_spec.replace(low=[-F32_MAX] * 2, high=[F32_MAX] * 2)
    box = iac_gym.envs.ISSBanditEnv(spec).action_space
    assert np.all(np.isfinite(box.low)) and np.all(np.isfinite(box.high))


# -- the control rate ------------------------------------------------------------------------------


@FAST
@given(rate=st.floats(1e300, 1.7976931348623157e308))
def test_an_enormous_control_rate_is_refused_naming_it(rate):
    with pytest.raises(ValueError, match="control_rate"):
        gym.make("TwoLinkISS-v0", control_rate=rate)


# -- a newcomer's mistakes -------------------------------------------------------------------------


def test_a_basis_for_another_regressor_size_names_regressor_dim():
    from iac_gym.systems import ControlAffineSystem

    def terms(xi, t, p, b, A, Q):
        b[0], A[0, 0], Q[0], Q[1] = 0.0, 1.0, xi[0], 1.0

    class TwoRegressors(ControlAffineSystem):  # Q has two entries, but regressor_dim is forgotten
        relative_degrees, affine_terms = (2,), terms

        def __init__(self):
            self.params = np.zeros(1)

    with pytest.raises(ValueError, match="regressor_dim"):
        ISSBanditSpec(system=TwoRegressors(), basis=np.eye(2).reshape(2, 1, 2), low=-np.ones(2), high=np.ones(2),
                      true_theta=np.zeros(2), reference=PolynomialReference([[0.0, 1.0]]), gains=[(4.0, 4.0)],
                      cost_weight=np.eye(2), t_final=1.0)


def test_a_truth_outside_the_box_warns_once_at_the_spec():
    spec = gym.make("TwoLinkISS-v0").unwrapped.iss_spec
    with pytest.warns(UserWarning, match="true_theta.*outside"):
        spec.replace(true_theta=[1.6, -0.2])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        spec.replace(true_theta=[1.0, -1.0])  # on the box's faces: inside


def test_the_frozen_spec_is_changed_with_dataclasses_replace():
    spec = gym.make("TwoLinkISS-v0").unwrapped.iss_spec
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.t_final = 3.0
    longer = dataclasses.replace(spec, t_final=3.0)
    assert longer.t_final == 3.0 and spec.t_final == 2.0
    with pytest.raises(ValueError, match="t_final"):
        dataclasses.replace(spec, t_final=-1.0)  # validated again


NOT_A_DICT = st.one_of(st.integers(), st.text(max_size=3), st.lists(st.integers(), max_size=2), st.booleans(),
                       st.floats(allow_nan=True), st.just(iter([1])))


@settings(max_examples=20, deadline=None)
@given(options=NOT_A_DICT, env_id=st.sampled_from(["TwoLinkISS-v0", "TwoLinkISSAdapt-v0"]))
def test_reset_options_other_than_a_dict_are_refused_naming_them(options, env_id):
    env = gym.make(env_id).unwrapped
    with pytest.raises(ValueError, match="options must be a dict"):
        env.reset(seed=0, options=options)


def test_a_payload_that_breaks_the_arm_is_refused_naming_payload():
    from iac_gym.adaptation import ModelError

    with pytest.raises(ValueError, match="payload") as exc:
        gym.make("TwoLinkISS-v0", model_error=ModelError(payload=1.7e308))
    assert str(exc.value).startswith("payload")


@pytest.mark.parametrize("env_id", ["Nope-v0", 3, "TwoLinkISSAdapt-v0"])
def test_the_sb3_vec_env_refuses_an_unknown_id_naming_env_id(env_id):
    from iac_gym.envs.sb3_vec import ISSBanditSB3VecEnv

    with pytest.raises(ValueError, match="env_id"):
        ISSBanditSB3VecEnv(2, env_id=env_id)


@pytest.mark.parametrize("seed", ["x", 1.5, -1, True, [1]])
def test_the_sb3_vec_env_refuses_a_bad_seed_naming_it(seed):
    from iac_gym.envs.sb3_vec import ISSBanditSB3VecEnv

    with pytest.raises(ValueError, match="seed"):
        ISSBanditSB3VecEnv(2, seed=seed)
    venv = ISSBanditSB3VecEnv(2, seed=np.int64(4))
    with pytest.raises(ValueError, match="seed"):
        venv.seed(seed)


def test_the_sb3_vec_env_keeps_a_reward_beyond_float32_finite():
    from iac_gym.envs.sb3_vec import ISSBanditSB3VecEnv

    venv = ISSBanditSB3VecEnv(2, divergence_penalty=1e300, divergence_threshold=1e-12)
    venv.reset()
    _, rewards, _, infos = venv.step(np.zeros((2, 2), dtype=np.float32))
    assert rewards.dtype == np.float32 and np.all(np.isfinite(rewards))
    assert np.all(rewards == np.finfo(np.float32).min) and infos[0]["J"] == 1e300


@settings(max_examples=30, deadline=None)
@given(field=st.sampled_from(["parameter_names", "parameter_units", "output_names", "output_units"]),
       value=st.one_of(st.integers(), st.floats(), st.booleans(), st.just({1: 2}), st.lists(st.integers(), max_size=3),
                       st.just(object())))
def test_label_arguments_other_than_strings_are_refused_naming_them(field, value):
    from toy_systems import toy_spec

    with pytest.raises(ValueError, match=field):
        toy_spec(**{field: value})
