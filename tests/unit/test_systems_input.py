"""Input contracts of the new systems (hypothesis): invalid constants of any type raise a
ValueError naming them; valid constants give finite b, A, Q (and, for the arm, an SPD H)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iac_gym.systems import SoftLandingActuator, ThreeLinkArm
from iac_gym.systems.actuator import actuator_defaults
from iac_gym.systems.three_link import three_link_defaults

ARM_NAMES = ["m1", "m2", "m3", "l1", "l2", "l3", "lc1", "lc2", "lc3", "I1", "I2", "I3", "g"]
ACTUATOR_NAMES = ["m", "k", "eta", "x0", "a", "b"]
INVALID = st.one_of(
    st.floats(max_value=0.0), st.just(float("nan")), st.just(float("inf")), st.none(), st.text(max_size=5),
    st.just("1.5"), st.integers(max_value=0), st.just(np.array([1.0])),
    st.booleans(), st.lists(st.floats(), max_size=2), st.complex_numbers(allow_nan=False),
    st.dictionaries(st.text(), st.integers(), max_size=1))
POSITIVE = st.floats(min_value=1e-2, max_value=1e2, allow_nan=False, allow_infinity=False)


@settings(max_examples=150, deadline=None)
@given(name=st.sampled_from(ARM_NAMES + ACTUATOR_NAMES), value=INVALID)
def test_invalid_constants_raise_value_error_naming_them(name, value):
    cls = ThreeLinkArm if name in ARM_NAMES else SoftLandingActuator
    with pytest.raises(ValueError, match=f"{name} must be a positive finite number"):
        cls(**{name: value})


@settings(max_examples=60, deadline=None)
@given(values=st.lists(POSITIVE, min_size=13, max_size=13),
       xi=st.lists(st.floats(-10, 10, allow_nan=False), min_size=6, max_size=6))
def test_valid_arm_gives_finite_terms_and_spd_inertia(values, xi):
    arm = ThreeLinkArm(**dict(zip(ARM_NAMES, values)))
    b, A, Q = arm.evaluate(np.array(xi))
    assert np.all(np.isfinite(b)) and np.all(np.isfinite(A)) and np.all(np.isfinite(Q))
    assert np.linalg.eigvalsh(arm.H(np.array(xi[0::2]))).min() > 0


@settings(max_examples=60, deadline=None)
@given(values=st.lists(POSITIVE, min_size=6, max_size=6), x=st.floats(0.0, 20.0), v=st.floats(-10, 10))
def test_valid_actuator_gives_finite_terms_in_the_stroke(values, x, v):
    """Any gap x >= 0 (mm): A = -a / (2 m (b + x)^2) is finite and negative (the magnet pulls)."""
    b, A, Q = SoftLandingActuator(**dict(zip(ACTUATOR_NAMES, values))).evaluate(np.array([x, v]))
    assert np.all(np.isfinite(b)) and np.all(np.isfinite(Q)) and np.isfinite(A[0, 0]) and A[0, 0] < 0


@settings(max_examples=60, deadline=None)
@given(value=st.one_of(st.text(max_size=6), st.none(), st.integers(), st.lists(st.text(max_size=9), max_size=4),
                       st.tuples(st.sampled_from(["stiffness", "preload", "mass"]), st.sampled_from(["damping", "x"]))))
def test_defaults_reject_unknown_uncertainty_structures(value):
    if value not in ("row", "full"):
        with pytest.raises(ValueError, match="uncertainty must be"):
            three_link_defaults(value)
    names = ("stiffness", "damping", "preload")
    valid = (isinstance(value, (tuple, list)) and value and len(set(value)) == len(value)
             and all(u in names for u in value))
    if valid:
        assert actuator_defaults(value)["basis"].shape == (len(value), 1, 3)
    else:
        with pytest.raises(ValueError, match="uncertain must be"):
            actuator_defaults(value)
