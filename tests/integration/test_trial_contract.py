"""TrialSimulator's input contract and trial statuses.

Invalid input of any type raises ValueError naming the argument, at construction (or at ``run``
for the run's own arguments), before any compiled work; valid extreme input gives a finite J
with status "ok" or a named non-ok status, never an exception or a NaN cost with "ok".
Regression tests for issue 11's adversarial findings a, b, c, d (simulator part), g and h.
"""

import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from toy_systems import Bernoulli, ProtheroRobinson, scalar_simulator

from iac_gym import simulate
from iac_gym.control import ISSDesign
from iac_gym.engine import kernel, layout
from iac_gym.reference import PolynomialReference, quintic_coefficients
from iac_gym.simulate import STATUS_NAMES, TrialSimulator, TrialStatus
from iac_gym.systems import TwoLinkArm
from iac_gym.validate import MAX_SAMPLES, MAX_STEPS_LIMIT, check_measurement

E_TRUE = np.array([[0.3, 0.6], [0.0, 0.0]])
E_ZERO = np.zeros((2, 2))
W = 100.0 * np.eye(4)


def arm_simulator(arm=None, **kwargs) -> TrialSimulator:
    """The paper's arm and reference, as the environment builds them."""
    c = quintic_coefficients(0.0, 1.5, 2.0)  # a polynomial beyond t = 2 s: fine for longer trials
    kwargs.setdefault("t_final", 2.0)
    return TrialSimulator(arm or TwoLinkArm(), ISSDesign((2, 2), [(10.0, 5.0), (10.0, 5.0)]),
                          PolynomialReference(np.stack([c, c])), kwargs.pop("cost_weight", W), **kwargs)


def test_statuses_are_defined_once_and_the_kernel_writes_their_codes():
    assert simulate.TrialStatus is layout.TrialStatus and simulate.STATUS_NAMES is layout.STATUS_NAMES
    assert STATUS_NAMES == tuple(s.name.lower() for s in sorted(TrialStatus))
    assert list(range(len(STATUS_NAMES))) == sorted(TrialStatus)
    codes = {name: getattr(kernel, name) for name in TrialStatus.__members__}  # the kernel's compiled-in codes
    assert codes == {s.name: s.value for s in TrialStatus}
    assert all(type(code) is int for code in codes.values())


def test_options_are_the_simulators_settings():
    sim = arm_simulator(rtol=1e-5, atol=1e-7, first_step=2e-4, max_step=0.05, max_steps=1234,
                        divergence_threshold=7.0, time_limit=12.5)
    options = sim.trials.options(0.25, 10.0)
    assert options == layout.Options(t_final=2.0, rtol=1e-5, atol=1e-7, first_step=2e-4, max_step=0.05, z_limit=7.0,
                                     noise_std=0.25, sample_dt=0.1, n_samples=21, max_steps=1234, time_limit=12.5,
                                     record=False)
    assert [type(v) for v in options] == [float] * 8 + [int, int, float, bool]  # the types the kernel is compiled for


# --- a: fewer than one measurement interval per trial -------------------------------------------

@pytest.mark.parametrize("t_final, rate", [(1e-4, 1000.0), (2.0, 0.1)])
def test_less_than_one_sample_interval_measures_at_the_two_ends(t_final, rate):
    sim = arm_simulator(t_final=t_final)
    assert sim.run(E_TRUE, E_ZERO, measurement_rate=rate).status == "ok"
    res = sim.run(E_TRUE, E_ZERO, noise_std=0.01, measurement_rate=rate)
    assert res.status == "ok" and math.isfinite(res.J_measured)
    assert sim.trials.options(0.01, rate).n_samples == 2


# --- b: extreme robot parameters end with a status, single and batched --------------------------

@pytest.mark.parametrize("arm", [dict(m1=1e-170, m2=1e-170, I1=1e-170, I2=1e-170), dict(lc2=1e10)])
def test_extreme_robot_parameters_end_with_a_status(arm):
    sim = arm_simulator(TwoLinkArm(**arm))
    res = sim.run(E_TRUE, E_ZERO)
    assert res.status in STATUS_NAMES and res.status != "ok"
    batch = sim.run_batch(E_TRUE, np.stack([E_ZERO, E_TRUE, E_ZERO]))
    assert list(batch.status) == [res.status, batch.status[1], res.status] and batch.status[1] != "ok"


def test_an_exception_in_the_model_ends_that_trial_only():
    """affine_terms raises where z > 0.5: with E_hat = 0, z = sin t gets there; with E_hat = E it stays 0."""
    system = ProtheroRobinson(K=10.0, fail_above=0.5)
    sim = scalar_simulator(system, 10.0, 2.0)
    E = np.array([[system.Lambda, 0.0]])
    assert sim.run(E, np.zeros((1, 2))).status == "model_error"
    batch = sim.run_batch(E, np.stack([np.zeros((1, 2)), E, np.zeros((1, 2))]))
    assert list(batch.status) == ["model_error", "ok", "model_error"] and batch.J[1] == 0.0


# --- c: a measured cost that overflows is not "ok" ----------------------------------------------

@pytest.mark.parametrize("noise_std", [1e200, 1e308])
def test_non_finite_measured_cost_gets_a_status(noise_std):
    sim = arm_simulator()
    res = sim.run(E_TRUE, E_ZERO, noise_std=noise_std)
    assert res.status == "measurement_overflow" and math.isfinite(res.J)
    batch = sim.run_batch(E_TRUE, np.stack([E_ZERO, E_TRUE]), noise_std=noise_std)
    assert list(batch.status) == ["measurement_overflow"] * 2


# --- d, g: huge options are refused up front, naming the argument -------------------------------

@pytest.mark.parametrize("kwargs, name", [
    (dict(max_steps=1e30), "max_steps"), (dict(max_steps=2**63), "max_steps"),
    (dict(max_steps=math.inf), "max_steps"), (dict(max_steps=MAX_STEPS_LIMIT + 1), "max_steps"),
    (dict(t_final=1e62), "t_final"), (dict(t_final=1e6 + 1, max_step=0.1), "t_final / max_step"),
    (dict(t_final=10**400), "t_final"),
])
def test_huge_options_are_refused_at_construction(kwargs, name):
    with pytest.raises(ValueError, match=name):
        TrialSimulator(TwoLinkArm(), ISSDesign((2, 2), [(10.0, 5.0), (10.0, 5.0)]),
                       PolynomialReference(np.zeros((2, 6))), W, **dict(dict(t_final=2.0), **kwargs))


@pytest.mark.parametrize("noise_std, rate, t_final", [(0.0, 1e20, 2.0), (0.01, 1e6, 100.0), (0.01, 1e9, 100.0)])
def test_too_many_samples_are_refused_before_any_work(noise_std, rate, t_final):
    sim = arm_simulator(t_final=t_final, max_step=1.0)
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="measurement_rate"):
        sim.run(E_TRUE, E_ZERO, noise_std=noise_std, measurement_rate=rate)
    with pytest.raises(ValueError, match="measurement_rate"):
        sim.run_batch(E_TRUE, E_ZERO[None], noise_std=noise_std, measurement_rate=rate)
    with pytest.raises(ValueError, match="measurement_rate"):
        check_measurement(noise_std, rate, t_final)
    assert time.perf_counter() - t0 < 1.0
    check_measurement(noise_std, MAX_SAMPLES / t_final, t_final)  # the limit itself is allowed


# --- h: step-size underflow and cost overflow have their own statuses ---------------------------

@pytest.mark.parametrize("kwargs", [dict(rtol=1e-14, atol=1e-300), dict(cost_weight=np.diag([1e300, 100.0] * 2))])
def test_unreachable_tolerances_report_step_underflow(kwargs):
    """The environment's Q1 = 1e300 I makes atol negligible against J: pure relative control of J
    from J(0) = 0. Weighted on the angles, J ~ t^5 near t = 0, the order of the method's local
    error, so J's relative error does not shrink with h and the first step underflows."""
    assert arm_simulator(**kwargs).run(E_TRUE, E_ZERO).status == "step_underflow"


def test_a_cost_beyond_the_float_range_reports_cost_overflow():
    """z' = 99.5 z - z^3 / 2 settles at z = 14 while z^T W z = 1e308 z^2 overflows."""
    sim = scalar_simulator(Bernoulli(), 1.0, 1.0, w=1e308, xi0=[0.1], atol=1e300)
    res = sim.run(np.array([[100.5]]), np.zeros((1, 1)))
    assert res.status == "cost_overflow" and np.all(np.abs(res.final_z) < 20)


# --- the contract as properties -----------------------------------------------------------------

INVALID_ANY = st.sampled_from([None, "1.0", "x", 1j, 1 + 0j, [1.0, 2.0], (1.0,), {}, object(), True, False,
                               np.array([1.0, 2.0]), 10**400, -(10**400)])
INVALID_POSITIVE = st.one_of(INVALID_ANY, st.sampled_from([0.0, -1.0, -1e-300, math.nan, math.inf, -math.inf]))
SCALARS = ["t_final", "rtol", "atol", "first_step", "max_step", "max_steps", "divergence_threshold"]


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(SCALARS), value=INVALID_POSITIVE)
def test_invalid_scalar_options_raise_value_error_naming_them(name, value):
    assume(not (name == "max_steps" and value is None))  # None is max_steps' default: the default budget
    with pytest.raises(ValueError, match=name):
        arm_simulator(**{name: value})


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(["cost_weight", "xi0", "system", "design", "reference"]),
       value=st.one_of(INVALID_ANY, st.sampled_from([np.eye(3), np.full((4, 4), np.nan), -np.eye(4),
                                                      np.triu(np.ones((4, 4))), np.ones(3), ["a"] * 4])))
def test_invalid_arrays_and_objects_raise_value_error_naming_them(name, value):
    kwargs = {name: value}
    if name == "xi0" and value is None:
        return  # the default: z(0) = 0
    with pytest.raises(ValueError, match=name):
        if name in ("system", "design", "reference"):
            args = dict(system=TwoLinkArm(), design=ISSDesign((2, 2), [(10.0, 5.0), (10.0, 5.0)]),
                        reference=PolynomialReference(np.zeros((2, 6))), cost_weight=W, t_final=2.0)
            TrialSimulator(**dict(args, **kwargs))
        else:
            arm_simulator(**kwargs)


@pytest.fixture(scope="module")
def sim():
    return arm_simulator()


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(["true_E", "E_hat", "noise_std", "measurement_rate", "noise_seed"]),
       value=st.one_of(INVALID_ANY, st.sampled_from([np.full((2, 2), np.inf), np.zeros((3, 2)), -1.0, math.nan,
                                                      2.0**32, -1, 0.5])))
def test_invalid_run_arguments_raise_value_error_naming_them(sim, name, value):
    args = dict(true_E=E_TRUE, E_hat=E_ZERO, noise_std=0.01, measurement_rate=100.0, noise_seed=1)
    if isinstance(value, float) and (name, value) in {("noise_std", 0.5), ("noise_std", 2.0**32),
                                                       ("measurement_rate", 0.5)}:
        return  # valid values
    with pytest.raises(ValueError, match=name):
        sim.run(**dict(args, **{name: value}))


log_uniform = lambda lo, hi: st.floats(math.log(lo), math.log(hi)).map(math.exp)  # noqa: E731


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(masses=st.lists(log_uniform(1e-200, 1e200), min_size=9, max_size=9),
       E_hat=st.lists(st.floats(-1e6, 1e6), min_size=2, max_size=2),
       rtol=log_uniform(1e-300, 1e300), atol=log_uniform(1e-300, 1e300), first_step=log_uniform(1e-300, 10.0),
       max_step=log_uniform(1e-3, 1e3), threshold=log_uniform(1e-300, 1e300), weight=log_uniform(1e-300, 1e300),
       noise_std=st.one_of(st.just(0.0), log_uniform(1e-300, 1.7e308)), rate=log_uniform(1e-3, 1e3),
       t_final=log_uniform(1e-6, 100.0))
def test_valid_extreme_input_gives_finite_cost_or_a_named_status(masses, E_hat, rtol, atol, first_step, max_step,
                                                                threshold, weight, noise_std, rate, t_final):
    names = ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g")
    sim = arm_simulator(TwoLinkArm(**dict(zip(names, masses))), t_final=t_final, rtol=rtol, atol=atol,
                        first_step=first_step, max_step=max_step, max_steps=500, divergence_threshold=threshold,
                        cost_weight=weight * np.eye(4))
    E = np.array([E_hat, [0.0, 0.0]])
    res = sim.run(E_TRUE, E, noise_std=noise_std, measurement_rate=rate, noise_seed=3)
    batch = sim.run_batch(E_TRUE, E[None], noise_std=noise_std, measurement_rate=rate, noise_seeds=[3])
    assert res.status in STATUS_NAMES and res.status != "record_full"
    if res.status == "ok":
        assert math.isfinite(res.J) and (noise_std == 0 or math.isfinite(res.J_measured))
    assert batch.status[0] == res.status and (batch.J[0] == res.J or not math.isfinite(res.J))
