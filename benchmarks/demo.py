"""The main job until the learner benchmarks exist: J of one ISS-controlled trial for a few estimates.

    python benchmarks/demo.py

Prints, for each estimate (D_hat1, D_hat2) of the paper's uncertain parameters (true value
(0.3, 0.6)), the tracking cost J, the final and peak q1 errors, and the time one trial took.
"""

from __future__ import annotations

import dataclasses
import time

import gymnasium as gym
import numpy as np

import iac_gym  # noqa: F401
from common import parse_args


@dataclasses.dataclass
class Args:
    estimates: list = dataclasses.field(
        default_factory=lambda: ["0,0", "0.15,0.3", "0.25,0.55", "0.3,0.6", "1,1", "-1,-1"],
        metadata={"help": "estimates (D_hat1,D_hat2) to try, each as 'a,b'"})
    seed: int = dataclasses.field(default=0, metadata={"help": "seed passed to env.reset"})


def main(args: Args) -> None:
    env = gym.make("TwoLinkISS-v0")
    env.reset(seed=args.seed)
    print("TwoLinkISS-v0, true (D1, D2) = (0.3, 0.6); the first trial compiles the kernel (or loads it from the cache)\n")
    print(f"{'D_hat':>14} | {'J':>10} | {'final e1 [rad]':>14} | {'max |e1_dot| [rad/s]':>20} | {'trial [ms]':>10}")
    print("-" * 80)
    for text in args.estimates:
        d = np.array([float(v) for v in text.split(",")])
        t0 = time.perf_counter()
        _, reward, _, _, info = env.step(d)
        ms = (time.perf_counter() - t0) * 1e3
        print(f"({d[0]:5.2f}, {d[1]:5.2f}) | {info['J']:10.3e} | {info['final_e'][0]:14.3e} | "
              f"{info['max_abs_e_dot'][0]:20.3e} | {ms:10.2f}")


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
