"""How fast is one closed-loop trial? TwoLinkISS-v0 against scipy's LSODA on plain Python.

Times ``env.step`` (one ISS-controlled trial of the paper's arm, default settings) and, in the
same run, the same trial integrated by ``scipy.integrate.solve_ivp(method="LSODA", rtol=1e-6)``
on the plain-numpy right-hand side of ``iac_gym.validation`` (what a user would write instead).
Both costs are compared with a Radau solution at rtol 1e-10, atol 1e-12.

    python benchmarks/sim_speed.py            # about half a minute
"""

from __future__ import annotations

import dataclasses
import time

import gymnasium as gym
import numpy as np
import scipy.integrate

import iac_gym  # noqa: F401
from common import machine_line, median_seconds, parse_args
from iac_gym.validation import closed_loop, radau_cost


@dataclasses.dataclass
class Args:
    env_repeats: int = dataclasses.field(default=200, metadata={"help": "timed env.step calls per estimate"})
    lsoda_repeats: int = dataclasses.field(default=5, metadata={"help": "timed LSODA trials per estimate"})
    lsoda_rtol: float = dataclasses.field(default=1e-6, metadata={"help": "LSODA relative tolerance"})
    estimates: list = dataclasses.field(
        default_factory=lambda: ["0,0", "1,-1", "0.25,0.65", "0.3,0.6"],
        metadata={"help": "estimates (D_hat1,D_hat2) to time, each as 'a,b'"})


def lsoda_cost(delta_hat, rtol: float) -> float:
    f = closed_loop(delta_hat)
    sol = scipy.integrate.solve_ivp(f, (0.0, 2.0), np.zeros(5), method="LSODA", rtol=rtol)
    return float(sol.y[4, -1])


def main(args: Args) -> None:
    env = gym.make("TwoLinkISS-v0")
    env.reset(seed=0)
    t0 = time.perf_counter()
    env.step(np.zeros(2, dtype=np.float32))
    print(f"machine: {machine_line()}")
    print(f"first step (includes the one-off numba compilation): {time.perf_counter() - t0:.2f} s\n")
    header = f"{'estimate':>12} | {'env [ms]':>9} | {'LSODA [ms]':>10} | {'speed-up':>8} | {'env J rel.err':>13} | {'LSODA J rel.err':>15} | {'J (Radau)':>10}"
    print(header)
    print("-" * len(header))
    env_all, lsoda_all = [], []
    for text in args.estimates:
        d = np.array([float(v) for v in text.split(",")], dtype=np.float32)
        d64 = d.astype(np.float64)
        J_ref = radau_cost(d64)
        J_env = env.step(d)[4]["J"]
        t_env = median_seconds(lambda: env.step(d), args.env_repeats)
        J_lsoda = lsoda_cost(d64, args.lsoda_rtol)
        t_lsoda = median_seconds(lambda: lsoda_cost(d64, args.lsoda_rtol), args.lsoda_repeats)
        env_all.append(t_env)
        lsoda_all.append(t_lsoda)
        scale = max(abs(J_ref), 1e-300)
        print(f"{text:>12} | {t_env * 1e3:9.3f} | {t_lsoda * 1e3:10.1f} | {t_lsoda / t_env:7.0f}x | "
              f"{abs(J_env - J_ref) / scale:13.2e} | {abs(J_lsoda - J_ref) / scale:15.2e} | {J_ref:10.3e}")
    t_env, t_lsoda = float(np.median(env_all)), float(np.median(lsoda_all))
    print(f"\nmedian over estimates: env {t_env * 1e3:.3f} ms per trial, LSODA {t_lsoda * 1e3:.1f} ms, "
          f"speed-up {t_lsoda / t_env:.0f}x")
    print("(at the true estimate J is ~1e-20, so its relative errors compare rounding noise)")


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
