"""Figures of the recommended configurations of the new systems (three-link arm, actuator, robots).

For each configuration (``three_link_defaults``, ``actuator_defaults``, ``robot_defaults``): the
number d of unknowns, J at theta = 0, the median time of one trial (``TrialSimulator.run``, the
env's default tolerances), J's Hessian at the truth in the normalised parameters (the box
scaled to [-1, 1]^d, as the registered ids see it; central differences, one batch): its
condition number and its smallest and largest eigenvalues, and, over the box's corners (all of
them up to 2^10, else ``--corners`` random ones) and a random sample, the trial statuses, the
largest |z| and the smallest J away from the truth. The robots' every eigenvalue follows the
table, with how close their references come to the URDF's limits.

    python benchmarks/system_configs.py       # a few minutes (the d = 49 Hessian is 4803 trials)
"""

from __future__ import annotations

import dataclasses

import numpy as np
from common import arg, machine_line, median_seconds, parse_args

from iac_gym.control import ISSDesign
from iac_gym.reference import preset_reference
from iac_gym.simulate import TrialSimulator
from iac_gym.systems.actuator import actuator_defaults
from iac_gym.systems.rigid_body import robot_defaults
from iac_gym.systems.three_link import three_link_defaults


@dataclasses.dataclass
class Args:
    repeats: int = arg(100, "timed trials per configuration", low=1)
    samples: int = arg(200, "random points of the box checked", low=0)
    corners: int = arg(200, "random corners checked where the box has more than 2^10", low=0)
    step: float = arg(0.01, "finite-difference step of the Hessian", positive=True)


CONFIGS = {
    "three-link, E row 1 (d=3)": lambda: three_link_defaults("row"),
    "three-link, full E (d=9)": lambda: three_link_defaults("full"),
    "actuator, stiffness+preload (d=2)": lambda: actuator_defaults(),
    "actuator, +damping (d=3)": lambda: actuator_defaults(("stiffness", "damping", "preload")),
    "Panda, E row 1 (d=7)": lambda: robot_defaults("panda", "row"),
    "Panda, full E (d=49)": lambda: robot_defaults("panda", "full"),
    "UR5, diagonal (d=6)": lambda: robot_defaults("ur5", "diagonal"),
}


def simulator(cfg: dict) -> TrialSimulator:
    system = cfg["system"](**cfg["system_kwargs"])
    return TrialSimulator(system, ISSDesign(system.relative_degrees, cfg["gains"]),
                          preset_reference(cfg), cfg["cost_weight"], cfg["t_final"])


def normalised(cfg: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The basis, truth and box of ``cfg`` with a symmetric box scaled to [-1, 1]^d (``spec_from_config``'s rule)."""
    basis, truth, lo, hi = cfg["basis"], cfg["true_theta"], cfg["low"], cfg["high"]
    if np.all(lo == -hi):
        half = hi
        return basis * half[:, None, None], truth / half, -np.ones_like(lo), np.ones_like(hi)
    return basis, truth, lo, hi


def hessian(sim: TrialSimulator, basis: np.ndarray, truth: np.ndarray, step: float) -> np.ndarray:
    """J's Hessian at the truth by central differences, every trial in one batch."""
    d = len(truth)
    eye = np.eye(d) * step
    points = [truth]
    for a in range(d):
        points += [truth + eye[a], truth - eye[a]]
        points += [truth + s * eye[a] + r * eye[b] for b in range(a) for s, r in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
    J = sim.run_batch(np.tensordot(truth, basis, 1), np.tensordot(np.array(points), basis, 1)).J
    H, k = np.zeros((d, d)), 1
    for a in range(d):
        H[a, a] = (J[k] - 2 * J[0] + J[k + 1]) / step**2
        k += 2
        for b in range(a):
            H[a, b] = H[b, a] = (J[k] - J[k + 1] - J[k + 2] + J[k + 3]) / (4 * step**2)
            k += 4
    return H


def main(args: Args) -> None:
    print(machine_line())
    print("| configuration | d | J(theta=0) | ms per trial (median) | Hessian condition | Hessian eigenvalues "
          "(min, max) | box: statuses | max abs z | min J off truth |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    rng = np.random.default_rng(0)
    robots = []
    for name, make in CONFIGS.items():
        cfg = make()
        sim = simulator(cfg)
        basis, truth, lo, hi = normalised(cfg)
        d = len(truth)
        true_E, E_zero = np.tensordot(truth, basis, 1), np.zeros(basis.shape[1:])
        J0 = sim.run(true_E, E_zero).J
        ms = 1e3 * median_seconds(lambda: sim.run(true_E, E_zero), args.repeats)
        if 2**d <= 1024:
            corners = lo + (hi - lo) * np.array(np.meshgrid(*[[0.0, 1.0]] * d)).reshape(d, -1).T
        else:
            corners = lo + (hi - lo) * rng.integers(0, 2, (args.corners, d))
        thetas = np.vstack([corners, rng.uniform(lo, hi, (args.samples, d))])
        res = sim.run_batch(true_E, np.tensordot(thetas, basis, 1))
        eig = np.linalg.eigvalsh(hessian(sim, basis, truth, args.step))
        cond = float(eig.max() / eig.min()) if eig.min() > 0 else float("inf")
        print(f"| {name} | {d} | {J0:.3f} | {ms:.2f} | {cond:.3g} | {eig.min():.3g}, {eig.max():.3g} | "
              f"{sorted(set(res.status.tolist()))} | {res.max_abs_z.max():.3f} | {res.J.min():.3g} |")
        if cfg["system"] is robot_defaults.__globals__["shipped_robot"]:
            robots.append((name, cfg, sim, eig))
    for name, cfg, sim, eig in robots:
        limits = sim.system.limit_check(preset_reference(cfg), cfg["t_final"])
        print(f"\n{name}: Hessian eigenvalues {np.array2string(eig, precision=3, max_line_width=110)}; the "
              f"reference reaches {limits['position'].max():.0%} of a joint's half-range, "
              f"{limits['velocity'].max():.0%} of a velocity limit, {limits['effort'].max():.0%} of an effort limit "
              f"(nominal torques)")


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
