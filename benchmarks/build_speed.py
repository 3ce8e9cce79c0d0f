"""Is this checkout's trial as fast as another's? Both builds timed in alternated fresh processes.

Each round runs one fresh process per checkout (this one and ``--other``, alternately, each with
its own warm kernel cache), and each process times TwoLinkISS-v0: a plain trial
(``simulator.run`` at theta = 0), ``env.step`` and a least-squares adapting trial, as medians
over repetitions. Prints each build's medians over the rounds and the per-round ratios
this/other: this machine's speed drifts by tens of percent between minutes, so only ratios taken
side by side mean anything.

    python benchmarks/build_speed.py --other ../iac-gym-main     # about 3 minutes warm
"""

from __future__ import annotations

import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from common import arg, checkout, machine_line, parse_args

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import json, time
import numpy as np, gymnasium as gym, iac_gym
from iac_gym.adaptation import XSwapping

def median_time(f, reps=7, inner=20):
    f()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        for _ in range(inner):
            f()
        times.append((time.perf_counter() - t) / inner)
    return float(np.median(times))

env = gym.make("TwoLinkISS-v0")
env.reset(seed=0)
inner = env.unwrapped
sim = (inner.core if hasattr(inner, "core") else inner).simulator  # either layout of the env
E = inner.iss_spec.E(inner.true_theta)
action = np.zeros(2, dtype=np.float32)
adapting = gym.make("TwoLinkISS-v0", adaptation=XSwapping("least_squares")).unwrapped
print(json.dumps({"plain": median_time(lambda: sim.run(E, np.zeros((2, 2)))),
                  "step": median_time(lambda: env.step(action)),
                  "least_squares": median_time(lambda: adapting.simulate(np.zeros(2)), inner=5)}))
"""


@dataclasses.dataclass
class Args:
    other: str = arg("", "the other checkout of iac-gym (required)", parse=checkout)
    rounds: int = arg(8, "alternated pairs of fresh processes", low=1)


def probe(source: Path, folder: Path) -> dict[str, float]:
    env = dict(os.environ, IAC_GYM_KERNEL_DIR=str(folder), PYTHONPATH=str(source))
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, cwd=folder.parent,
                         check=True)
    return json.loads(out.stdout.splitlines()[-1])


def main(args: Args) -> None:
    other = Path(args.other).resolve()
    print(f"machine: {machine_line()}\nthis: {ROOT}\nother: {other}\n")
    runs: dict[str, list[dict]] = {"this": [], "other": []}
    with tempfile.TemporaryDirectory() as tmp:
        folders = {name: Path(tmp) / name / "kernels" for name in runs}
        for name, folder in folders.items():
            folder.parent.mkdir()
            probe(ROOT if name == "this" else other, folder)  # warm each build's cache
        for _ in range(args.rounds):
            for name in runs:
                runs[name].append(probe(ROOT if name == "this" else other, folders[name]))
    for name, rows in runs.items():
        med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
        print(f"{name:>5}: plain {1e3 * med['plain']:.3f} ms, env.step {1e3 * med['step']:.3f} ms "
              f"({med['step'] / med['plain'] - 1:+.0%} over the trial), "
              f"least squares {1e3 * med['least_squares']:.3f} ms "
              f"({med['least_squares'] / med['plain']:.2f}x plain)")
    for key in ("plain", "step", "least_squares"):
        ratios = [a[key] / b[key] for a, b in zip(runs["this"], runs["other"])]
        print(f"{key:>13} this/other: median {statistics.median(ratios):.3f} (rounds: "
              f"{', '.join(f'{r:.2f}' for r in ratios)})")


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
