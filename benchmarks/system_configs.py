"""Figures of the recommended configurations of the new systems (three-link arm, actuator).

For each configuration (``three_link_defaults``, ``actuator_defaults``): the number d of
unknowns, J at theta = 0, the median time of one trial (``TrialSimulator.run``, the env's
default tolerances), the condition number of J's Hessian at the truth (central differences),
and, over the box's corners and a random sample, the trial statuses, the largest |z| and the
smallest J away from the truth.

    python benchmarks/system_configs.py       # about a minute (first run compiles two kernels)
"""

from __future__ import annotations

import dataclasses

import numpy as np
from common import arg, machine_line, median_seconds, parse_args

from iac_gym.control import ISSDesign
from iac_gym.reference import preset_reference
from iac_gym.simulate import TrialSimulator
from iac_gym.systems.actuator import actuator_defaults
from iac_gym.systems.three_link import three_link_defaults


@dataclasses.dataclass
class Args:
    repeats: int = arg(100, "timed trials per configuration", low=1)
    samples: int = arg(200, "random points of the box checked", low=0)
    step: float = arg(0.01, "finite-difference step of the Hessian", positive=True)


CONFIGS = {
    "three-link, E row 1 (d=3)": lambda: three_link_defaults("row"),
    "three-link, full E (d=9)": lambda: three_link_defaults("full"),
    "actuator, stiffness+preload (d=2)": lambda: actuator_defaults(),
    "actuator, +damping (d=3)": lambda: actuator_defaults(("stiffness", "damping", "preload")),
}


def simulator(cfg: dict) -> TrialSimulator:
    system = cfg["system"](**cfg["system_kwargs"])
    return TrialSimulator(system, ISSDesign(system.relative_degrees, cfg["gains"]),
                          preset_reference(cfg), cfg["cost_weight"], cfg["t_final"])


def hessian_condition(sim: TrialSimulator, cfg: dict, step: float) -> float:
    basis, truth = cfg["basis"], cfg["true_theta"]
    true_E = np.tensordot(truth, basis, 1)
    f = lambda th: sim.run(true_E, np.tensordot(th, basis, 1)).J  # noqa: E731
    eye = np.eye(len(truth)) * step
    hess = np.array([[(f(truth + a + b) - f(truth + a - b) - f(truth - a + b) + f(truth - a - b)) / (4 * step**2)
                      for b in eye] for a in eye])
    eig = np.linalg.eigvalsh(0.5 * (hess + hess.T))
    return float(eig.max() / eig.min()) if eig.min() > 0 else float("inf")


def main(args: Args) -> None:
    print(machine_line())
    print("| configuration | d | J(theta=0) | ms per trial (median) | Hessian condition | box: statuses | "
          "max abs z | min J off truth |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    rng = np.random.default_rng(0)
    for name, make in CONFIGS.items():
        cfg = make()
        sim = simulator(cfg)
        basis, truth, lo, hi = cfg["basis"], cfg["true_theta"], cfg["low"], cfg["high"]
        d = len(truth)
        true_E, E_zero = np.tensordot(truth, basis, 1), np.zeros(basis.shape[1:])
        J0 = sim.run(true_E, E_zero).J
        ms = 1e3 * median_seconds(lambda: sim.run(true_E, E_zero), args.repeats)
        corners = lo + (hi - lo) * np.array(np.meshgrid(*[[0.0, 1.0]] * d)).reshape(d, -1).T
        thetas = np.vstack([corners, rng.uniform(lo, hi, (args.samples, d))])
        res = sim.run_batch(true_E, np.tensordot(thetas, basis, 1))
        cond = hessian_condition(sim, cfg, args.step)
        print(f"| {name} | {d} | {J0:.3f} | {ms:.2f} | {cond:.3g} | {sorted(set(res.status.tolist()))} | "
              f"{res.max_abs_z.max():.3f} | {res.J.min():.3g} |")


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
