"""J of one ISS-controlled trial for a few estimates: a first look at the environment.

    python benchmarks/demo.py                      # seconds
    python benchmarks/demo.py --noise-std 0.01     # the same trials, cost from noisy measurements

Prints, for each estimate (theta_hat_1, theta_hat_2) of the paper's uncertain parameters (true value
(0.3, 0.6)), the tracking cost J, the final q1 error, the peak q1 velocity error, and the time
one trial took; the same text goes to ``--out``/report.txt. (The main job, the learners'
comparison, is ``compare_agents.py --quick``.)
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
from common import DEFAULT_ENV, CommonArgs, arg, make_env, parse_args, seed_arg, tee_stdout, vector_text


@dataclasses.dataclass
class Args(CommonArgs):
    out: str = arg("results/demo", "output folder for report.txt (results/ is git-ignored)")
    estimates: list = arg(["0,0", "0.15,0.3", "0.25,0.55", "0.3,0.6", "1,1", "-1,-1"],
                          "estimates (theta_hat_1,theta_hat_2) to try, each as 'a,b' in the box [-1, 1]^2",
                          parse=vector_text(2, -1.0, 1.0))
    seed: int = seed_arg("seed passed to env.reset (the measurement noise)")


def main(args: Args) -> None:
    env = make_env(args)
    env.reset(seed=args.seed)
    with tee_stdout(Path(args.out) / "report.txt"):
        print(f"{DEFAULT_ENV}, true (D1, D2) = (0.3, 0.6), noise_std = {args.noise_std}; the first trial compiles "
              "the kernel (or loads it from the cache)\n")
        print(f"{'theta_hat':>14} | {'J':>10} | {'final e1 [rad]':>14} | {'max |e1_dot| [rad/s]':>20} | "
              f"{'trial [ms]':>10}")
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
