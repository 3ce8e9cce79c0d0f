"""Every constructor argument of TwoLinkISS-v0 reaches the simulation.

Each case changes one argument alone (on top of a base configuration where the argument only
matters in one, e.g. a diverging trial for the penalty) and checks that the trial changes as it
must. Only the public surface is used: ``gym.make``, ``step``/``info``, ``render`` and
``env.unwrapped.simulate``.
"""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from test_accuracy import reference_kwargs

import iac_gym  # noqa: F401
from iac_gym.adaptation import ModelError, XSwapping
from iac_gym.envs import TwoLinkISSEnv, entry_basis
from iac_gym.envs.drift import StepChange
from iac_gym.envs.presets import preset_arguments
from iac_gym.paper_model import radau_cost, state_to_z
from iac_gym.reference import rest_to_rest

ARGUMENTS_PAGE = Path(__file__).resolve().parents[2] / "docs" / "guide" / "environments.md"
ACTION = np.zeros(2, dtype=np.float32)


def trial(seed: int = 0, **kwargs) -> dict:
    env = gym.make("TwoLinkISS-v0", **kwargs)
    env.reset(seed=seed)
    info = env.step(ACTION)[4]
    info["frame"] = env.render()
    return info


def radau_J(kwargs: dict) -> float:
    return radau_cost(tuple(ACTION.astype(float)), rtol=1e-9, atol=1e-11, **reference_kwargs(kwargs))


def physics_changes_J(kwargs, base, changed):
    """J moves away from the base and agrees with an independent Radau solution with the change.

    1e-6 relative is a few times the integrator's measured error (test_accuracy pins that down)
    and far below the 1e-3 the change moves J by."""
    assert abs(changed["J"] - base["J"]) > 1e-3 * base["J"]
    assert changed["J"] == pytest.approx(radau_J(kwargs), rel=1e-6)


def inertia_changes_torque_only(kwargs, base, changed):
    """The controller cancels H exactly, so J is the same (Q = -G has no I1, I2); the torque is not."""
    assert changed["J"] == pytest.approx(base["J"], rel=1e-9)
    assert changed["J"] == pytest.approx(radau_J(kwargs), rel=1e-6)
    env = gym.make("TwoLinkISS-v0", **kwargs).unwrapped
    tau = env.simulate(ACTION, record=True)["trajectory"]["tau"]
    tau0 = gym.make("TwoLinkISS-v0").unwrapped.simulate(ACTION, record=True)["trajectory"]["tau"]
    assert np.abs(tau[-1] - tau0[-1]).max() > 1e-3 * np.abs(tau0[-1]).max()


def renders(kwargs, base, changed):
    assert base["frame"] is None and "trajectory" not in base
    frame = changed["frame"]
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.std() > 10
    assert changed["J"] == base["J"]


def records(kwargs, base, changed):
    assert "trajectory" not in base
    tr = changed["trajectory"]
    assert tr["t"][-1] == pytest.approx(2.0) and tr["cost"][-1] == pytest.approx(changed["J"], rel=1e-12)
    assert changed["J"] == base["J"]


def adds_noise(kwargs, base, changed):
    assert "J_noiseless" not in base and changed["J_noiseless"] == base["J"]
    assert abs(changed["J"] - base["J"]) > 1e-3 * base["J"]


def samples_at_the_rate(kwargs, base, changed):
    """With negligible noise, J is the trapezoid sum of the errors sampled at measurement_rate."""
    _, sol = radau_cost(tuple(ACTION.astype(float)), rtol=1e-10, atol=1e-12, dense=True)
    t = np.arange(int(2.0 * kwargs["measurement_rate"]) + 1) / kwargs["measurement_rate"]
    x = sol.sol(t)
    z = state_to_z(x[0:2].T, x[2:4].T, t)
    J_trapezoid = np.trapezoid(100.0 * np.sum(z**2, axis=1), t)
    assert abs(changed["J"] - base["J"]) > 1e-3 * base["J"]
    assert changed["J"] == pytest.approx(J_trapezoid, rel=1e-6)


def diverges(kwargs, base, changed):
    assert not base["diverged"] and changed["diverged"] and changed["status"] == "diverged"
    assert changed["J"] == 1e6


def pays_the_penalty(kwargs, base, changed):
    assert base["diverged"] and changed["diverged"]
    assert base["J"] == 1e6 and changed["J"] == kwargs["divergence_penalty"]


def fewer_steps_same_J(kwargs, base, changed):
    """A looser tolerance takes fewer steps and still gives J to about that tolerance."""
    assert changed["n_steps"] < 0.8 * base["n_steps"]
    assert changed["J"] == pytest.approx(base["J"], rel=1e-3)


def stops_at_max_steps(kwargs, base, changed):
    assert base["status"] == "ok" and changed["status"] == "max_steps" and changed["diverged"]
    assert changed["n_steps"] == kwargs["max_steps"]


def stops_on_time(kwargs, base, changed):
    """A 200 s trial takes thousands of steps, some milliseconds: a budget of 1 ms stops it."""
    assert base["status"] == "ok" and changed["status"] == "time_limit" and changed["diverged"]
    assert changed["n_steps"] < base["n_steps"]


def holds_the_torque(kwargs, base, changed):
    """A 5 kHz zero-order hold: at least one step per hold interval, J within the hold's first-order
    error of the continuous J (about 1e-3 relative, test_realism measures the order)."""
    assert changed["n_steps"] >= 2.0 * kwargs["control_rate"] > 10 * base["n_steps"]
    assert 1e-5 * base["J"] < abs(changed["J"] - base["J"]) < 3e-3 * base["J"]


def feeds_noise_back(kwargs, base, changed):
    assert changed["J_noiseless"] != base["J_noiseless"]


def saturates(kwargs, base, changed):
    assert "saturated_fraction" not in base and changed["saturated_fraction"] > 0.05
    assert changed["J"] > 100 * base["J"]


def changes_the_truth(kwargs, base, changed):
    assert changed["J"] != base["J"] and changed["J"] == trial(true_theta=(0.2, 0.5))["J"]


def adapts_the_estimate(kwargs, base, changed):
    """The identifier moves the estimate during the trial away from the action."""
    assert "theta_final" not in base and np.linalg.norm(changed["theta_final"] - np.asarray(ACTION)) > 0.01
    assert changed["J"] != base["J"]


def adds_friction(kwargs, base, changed):
    assert changed["J"] > 1.01 * base["J"]


def doubles_the_truth(kwargs, base, changed):
    """B_k -> 2 B_k doubles E for the truth and the estimate alike: J at theta_hat = 0 is the
    default basis's J at twice the truth."""
    with pytest.warns(UserWarning, match="outside the box"):
        doubled = trial(true_theta=(0.6, 1.2))
    assert changed["J"] != base["J"] and changed["J"] == doubled["J"]


def widens_the_box(kwargs, base, changed):
    (name, value), = ((k, v) for k, v in kwargs.items() if k in ("low", "high"))
    env = gym.make("TwoLinkISS-v0", **kwargs)
    np.testing.assert_array_equal(getattr(env.action_space, name), np.asarray(value, dtype=np.float32))
    env.reset(seed=0)
    assert not env.step(np.array([0.5, 1.5] if name == "high" else [-1.5, -0.5], dtype=np.float32))[4]["clipped"]


def is_the_quintic_to_y_final_1_2(kwargs, base, changed):
    assert changed["J"] != base["J"] and changed["J"] == trial(y_final=1.2)["J"]


def labels_the_spec(kwargs, base, changed):
    (name, value), = kwargs.items()
    spec = gym.make("TwoLinkISS-v0", **kwargs).unwrapped.iss_spec
    assert getattr(spec, name) == (value if isinstance(value, tuple) else value if name == "system_name"
                                   else (value,) * len(getattr(spec, name)))


# argument -> (base configuration, changed value, check)
CASES = {
    "true_theta": ({}, (0.2, 0.5), physics_changes_J),
    "gains": ({}, [(12.0, 6.0), (9.0, 4.0)], physics_changes_J),
    "cost_weight": ({}, [[50.0, 0.0, 5.0, 0.0], [0.0, 30.0, 0.0, 0.0], [5.0, 0.0, 20.0, 0.0],
                         [0.0, 0.0, 0.0, 80.0]], physics_changes_J),
    "t_final": ({}, 2.5, physics_changes_J),
    "y_final": ({}, 1.2, physics_changes_J),
    "m1": ({}, 9.0, physics_changes_J),
    "m2": ({}, 6.0, physics_changes_J),
    "l1": ({}, 1.0, physics_changes_J),
    "l2": ({}, 1.2, physics_changes_J),
    "lc1": ({}, 0.45, physics_changes_J),
    "lc2": ({}, 0.55, physics_changes_J),
    "I1": ({}, 0.8, inertia_changes_torque_only),
    "I2": ({}, 0.3, inertia_changes_torque_only),
    "g": ({}, 9.5, physics_changes_J),
    "gravity": ({}, "textbook", physics_changes_J),
    "render_mode": ({}, "rgb_array", renders),
    "record_trajectory": ({}, True, records),
    "noise_std": ({}, 0.01, adds_noise),
    "measurement_rate": ({"noise_std": 1e-9}, 10.0, samples_at_the_rate),
    "divergence_threshold": ({}, 0.01, diverges),
    "divergence_penalty": ({"divergence_threshold": 0.01}, 123.0, pays_the_penalty),
    "rtol": ({}, 1e-4, fewer_steps_same_J),
    "atol": ({}, 1e-5, fewer_steps_same_J),
    "max_steps": ({}, 10, stops_at_max_steps),
    "time_limit": ({"t_final": 200.0, "measurement_rate": 10.0}, 1e-3, stops_on_time),
    "control_rate": ({}, 5000.0, holds_the_torque),
    "noise_in_loop": ({"control_rate": 5000.0, "noise_std": 0.01}, True, feeds_noise_back),
    "input_limit": ({}, (1000.0, 300.0), saturates),
    "truth_schedule": ({}, StepChange(0, (0.2, 0.5)), changes_the_truth),
    "adaptation": ({}, XSwapping("gradient"), adapts_the_estimate),
    "model_error": ({}, ModelError(viscous=2.0, coulomb=1.0), adds_friction),
    "basis": ({}, 2.0 * entry_basis((2, 2), [(0, 0), (0, 1)]), doubles_the_truth),
    "low": ({}, (-2.0, -1.0), widens_the_box),
    "high": ({}, (1.0, 2.0), widens_the_box),
    "reference": ({}, rest_to_rest([0.0, 0.0], [1.2, 1.2], 2.0), is_the_quintic_to_y_final_1_2),
    "parameter_names": ({}, ("a", "b"), labels_the_spec),
    "parameter_units": ({}, "m", labels_the_spec),
    "output_names": ({}, ("x", "y"), labels_the_spec),
    "output_units": ({}, "m", labels_the_spec),
    "system_name": ({}, "an arm", labels_the_spec),
}


def test_every_argument_has_a_case():
    """The arguments are the ones the environments guide's table lists (it is made by
    ``preset_arguments``), and the ones the environment takes."""
    names = [a.name for a in preset_arguments(TwoLinkISSEnv)]
    assert len(names) == len(set(names)) and set(names) == set(CASES)
    assert all(a.meaning for a in preset_arguments(TwoLinkISSEnv))
    assert "{preset-arguments} iac_gym.envs.TwoLinkISSEnv" in ARGUMENTS_PAGE.read_text()


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_argument_reaches_the_simulation(name):
    base_kwargs, value, check = CASES[name]
    kwargs = dict(base_kwargs, **{name: value})
    check(kwargs, trial(**base_kwargs), trial(**kwargs))
