"""A system of the user's own is tried before any trial: its mistakes are refused when the spec or
the simulator is made, with a ValueError naming affine_terms, the state, the signature and the shapes.

Each broken function below once failed late or not at all: an undefined name or a missing ``t`` at
the first step, with numba's raw TypingError or "Signature mismatch: 6 argument types given, but
function takes 5"; a write to Q[2] with p = 2 ran silently with status "ok"; a singular A was
reported as "diverged".
"""

import math

import gymnasium as gym
import numpy as np
import pytest

import iac_gym  # noqa: F401
from iac_gym import simulate
from iac_gym.control import ISSDesign
from iac_gym.envs import ISSBanditSpec
from iac_gym.reference import PolynomialReference
from iac_gym.simulate import TrialSimulator
from iac_gym.systems import ControlAffineSystem

REFERENCE = PolynomialReference([[0.0, 0.0, 0.0, 1.25, -0.9375, 0.1875], [0.5, 0.0, 0.0, 0.0, 0.0, 0.0]])


def good(xi, t, p, b, A, Q):  # two pendulums, p = 2: y_i'' = -g sin y_i + u_i + E Q
    b[0], b[1] = -p[0] * math.sin(xi[0]), -p[0] * math.sin(xi[2])
    A[0, 0], A[0, 1], A[1, 0], A[1, 1] = p[1], 0.0, 0.0, p[1]
    Q[0], Q[1] = math.sin(xi[0]), math.sin(xi[2])


def undefined_name(xi, t, p, b, A, Q):
    good(xi, t, p, b, A, Q)
    b[0] = -p[0] * sinn(xi[0])  # noqa: F821


def no_t(xi, p, b, A, Q):
    good(xi, 0.0, p, b, A, Q)


def outside_Q(xi, t, p, b, A, Q):
    good(xi, t, p, b, A, Q)
    Q[2] = 1.0


def A_half_written(xi, t, p, b, A, Q):
    b[0], b[1] = -p[0] * math.sin(xi[0]), -p[0] * math.sin(xi[2])
    A[0, 0], A[1, 1] = p[1], p[1]
    Q[0], Q[1] = math.sin(xi[0]), math.sin(xi[2])


def writes_xi(xi, t, p, b, A, Q):
    xi[0] = 0.0
    good(xi, t, p, b, A, Q)


def returns_b(xi, t, p, b, A, Q):
    good(xi, t, p, b, A, Q)
    return b


def python_helper(x):  # not compiled: numba cannot call it
    return math.sin(x)


def calls_python(xi, t, p, b, A, Q):
    b[0], b[1] = -p[0] * python_helper(xi[0]), 0.0
    A[0, 0], A[0, 1], A[1, 0], A[1, 1] = p[1], 0.0, 0.0, p[1]
    Q[0], Q[1] = 0.0, 0.0


def singular_A(xi, t, p, b, A, Q):
    good(xi, t, p, b, A, Q)
    A[1, 1] = 0.0


def nan_b(xi, t, p, b, A, Q):
    good(xi, t, p, b, A, Q)
    b[1] = math.nan


BROKEN = {undefined_name: "NameError: name 'sinn' is not defined", no_t: "it takes (xi, p, b, A, Q)",
          outside_Q: "IndexError", A_half_written: "it left A[0, 1], A[1, 0] unwritten",
          writes_xi: "read-only (a write into xi or params)", returns_b: "it returned array",
          calls_python: "numba cannot compile it", singular_A: "singular A", nan_b: "non-finite b"}


def system_of(terms):
    class Pendulums(ControlAffineSystem):
        relative_degrees, affine_terms = (2, 2), terms

        def __init__(self):
            self.params = np.array([9.8, 1.0])

    return Pendulums()


def spec(system) -> ISSBanditSpec:
    basis = np.zeros((2, 2, 2))
    basis[0, 0, 0] = basis[1, 1, 1] = 1.0
    return ISSBanditSpec(system=system, basis=basis, low=-np.ones(2), high=np.ones(2), true_theta=[0.3, -0.2],
                         reference=REFERENCE, gains=[(10.0, 5.0), (10.0, 5.0)], cost_weight=100 * np.eye(4),
                         t_final=2.0)


def simulator(system) -> TrialSimulator:
    return TrialSimulator(system, ISSDesign((2, 2), [(10.0, 5.0), (10.0, 5.0)]), REFERENCE, 100 * np.eye(4), 2.0)


@pytest.mark.parametrize("build", [spec, simulator], ids=["ISSBanditSpec", "TrialSimulator"])
@pytest.mark.parametrize("terms", list(BROKEN), ids=lambda f: f.__name__)
def test_a_broken_affine_terms_is_refused_when_the_spec_or_simulator_is_made(build, terms):
    with pytest.raises(ValueError) as refused:
        build(system_of(terms))
    message = str(refused.value)
    assert message.startswith(f"affine_terms of Pendulums ({terms.__qualname__})"), message
    assert BROKEN[terms] in message, message
    assert "affine_terms(xi, t, params, b, A, Q)" in message and "b (2,), A (2, 2) and Q (2,)" in message, message


def test_a_correct_affine_terms_runs_and_is_tried_on_the_reference(monkeypatch):
    tried = []
    states = simulate._reference_states
    monkeypatch.setattr(simulate, "_reference_states", lambda *args: tried.append(states(*args)) or tried[-1])
    env_spec = spec(system_of(good))
    assert [t for t, _ in tried[0]] == [0.0, 1.0, 2.0]  # t_final = 2 s
    np.testing.assert_allclose(tried[0][-1][1], [1.0, 0.0, 0.5, 0.0])  # at rest at the references' ends
    result = env_spec.simulator().run(env_spec.E(env_spec.true_theta), np.zeros((2, 2)))
    assert result.status == "ok" and result.J > 0 and len(tried) == 2  # the spec's dry run, then the simulator's


def test_the_packages_own_systems_are_not_dry_run(monkeypatch):
    # Trusted and compiled from the cache: making their environments calls nothing of the dry run.
    monkeypatch.setattr(simulate, "_reference_states", lambda *args: pytest.fail("dry run of a package system"))
    for env_id in iac_gym.ENV_IDS:
        gym.make(env_id).close()
        gym.make_vec(env_id, num_envs=2).close()


@pytest.mark.parametrize("terms", [None, 3, "f", np.zeros(3)])
def test_an_affine_terms_that_is_no_function_is_refused_naming_it(terms):
    with pytest.raises(ValueError, match="affine_terms"):
        spec(system_of(terms))
