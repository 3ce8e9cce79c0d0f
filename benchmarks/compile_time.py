"""How long does the first trial take: the kernel on an empty cache, then each new system on it?

Every measurement is a fresh process with the kernel cache at a folder of this run
(``IAC_GYM_KERNEL_DIR``), in this order, so that each row starts from what the rows before it left:

- "empty cache": ``TwoLinkISS-v0``'s first trial on a new empty folder (the kernel compiles);
- "warm cache": the same again (everything loads);
- ``ThreeLinkISS-v0``, ``SoftLandingISS-v0`` and ``PandaISS-v0``: a new system of the package on that
  folder (the robot's first compiles the rigid-body functions that serve every robot), then
  ``PandaISS-v0`` again on the warm folder (a robot in a fresh process on a warm install);
- "system in a module": the README's pendulum imported from a module of its own;
- "system in __main__": the same pendulum defined in the script itself;
- "make_vec after single": an id's single env steps, then the first batch of ``gym.make_vec``
  in the same process is timed (``TwoLinkISS-v0`` first, the first batch of the installation: a
  batch runs the single trial's compiled code, so it should compile nothing; then
  ``ThreeLinkISS-v0``, a second system's first batch).

Prints each row's time (s) and the process's CPU time (user + system, which a busy machine
inflates less than wall time), medians over ``--repeats`` folders. ``--source DIR`` measures
another checkout of the package (e.g. an older build) with the same rows. Before/after numbers:
run it once per checkout, one after the other.

    python benchmarks/compile_time.py                      # about a minute on 2 cores
    python benchmarks/compile_time.py --source ../old-checkout

The report (Markdown) goes to ``--out``/report.txt and to the run's results page
``--out``/index.md (``--page DIR`` copies it there, e.g. docs/measured/compile-time).
"""

from __future__ import annotations

import dataclasses
import os
import resource
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np
from common import ResultsPage, arg, checkout, markdown_row, markdown_table, page_field, parse_args

ROOT = Path(__file__).resolve().parents[1]

FIRST_TRIAL = """
import sys, time
import numpy as np, gymnasium as gym, iac_gym
env = gym.make(sys.argv[1])
env.reset(seed=0)
t0 = time.perf_counter()
env.step(np.zeros(env.action_space.shape, dtype=np.float32))
print(time.perf_counter() - t0)
"""

VECTOR_AFTER_SINGLE = """
import sys, time
import numpy as np, gymnasium as gym, iac_gym
env = gym.make(sys.argv[1])
env.reset(seed=0)
env.step(np.zeros(env.action_space.shape, dtype=np.float32))
vec = gym.make_vec(sys.argv[1], num_envs=4)
vec.reset(seed=0)
t0 = time.perf_counter()
vec.step(np.zeros((4,) + env.action_space.shape, dtype=np.float32))
print(time.perf_counter() - t0)
"""

PENDULUM = '''
import math, numba, numpy as np
from iac_gym.systems import ControlAffineSystem

@numba.njit
def pendulum_terms(xi, t, p, b, A, Q):
    b[0] = -p[0] * math.sin(xi[0])
    A[0, 0] = p[1]
    Q[0] = math.sin(xi[0])

class Pendulum(ControlAffineSystem):
    relative_degrees = (2,)
    affine_terms = pendulum_terms
    params = np.array([9.8, 1.0])
'''

PENDULUM_TRIAL = """
import time
t0 = time.perf_counter()
import numpy as np
from iac_gym.control import ISSDesign
from iac_gym.reference import PolynomialReference
from iac_gym.simulate import TrialSimulator
sim = TrialSimulator(Pendulum(), ISSDesign((2,), [(10.0, 5.0)]),
                     PolynomialReference([[0.0, 0.0, 0.0, 1.25, -0.9375, 0.1875]]), 100 * np.eye(2), 2.0)
sim.run(np.array([[0.4]]), np.zeros((1, 1)))
print(time.perf_counter() - t0)
"""


@dataclasses.dataclass
class Args:
    out: str = arg("results/compile_time", "output folder for report.txt and the page (results/ is git-ignored)")
    repeats: int = arg(1, "cache folders, each measured in order (median)", low=1)
    source: str = arg(str(ROOT), "the checkout of iac-gym to measure", parse=checkout)
    page: str = page_field()


def timed(code: str, folder: Path, source: Path, *argv: str, path: str | None = None) -> tuple[float, float]:
    """(the time the process prints, its CPU time) in s, from one fresh process."""
    env = dict(os.environ, IAC_GYM_KERNEL_DIR=str(folder),
               PYTHONPATH=os.pathsep.join(filter(None, [str(source), path])))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, env=env,
                         cwd=folder.parent)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if out.returncode:
        raise RuntimeError(out.stderr[-2000:])
    return float(out.stdout.split()[-1]), after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime


def rows(folder: Path, source: Path) -> dict[str, tuple[float, float]]:
    """Every row, in order, on one new cache folder."""
    modules = folder.parent / "modules"
    modules.mkdir()
    (modules / "pendulum_module.py").write_text(textwrap.dedent(PENDULUM))
    out = {"TwoLinkISS-v0, empty cache": timed(FIRST_TRIAL, folder, source, "TwoLinkISS-v0"),
           "TwoLinkISS-v0, warm cache": timed(FIRST_TRIAL, folder, source, "TwoLinkISS-v0")}
    for env_id in ("ThreeLinkISS-v0", "SoftLandingISS-v0", "PandaISS-v0"):
        out[f"{env_id}, new system"] = timed(FIRST_TRIAL, folder, source, env_id)
    out["PandaISS-v0, warm cache"] = timed(FIRST_TRIAL, folder, source, "PandaISS-v0")
    out["system in a module"] = timed("from pendulum_module import Pendulum\n" + PENDULUM_TRIAL, folder, source,
                                      path=str(modules))
    out["system in __main__"] = timed(PENDULUM + PENDULUM_TRIAL, folder, source)
    for env_id in ("TwoLinkISS-v0", "ThreeLinkISS-v0"):
        out[f"{env_id} make_vec after single"] = timed(VECTOR_AFTER_SINGLE, folder, source, env_id)
    return out


def main(args: Args, argv: list[str] | None = None) -> None:
    source = Path(args.source).resolve()
    out = Path(args.out)
    page = ResultsPage("Compile times", __file__, argv)
    with page.report(out / "report.txt"):
        times = report(args, source)
    page.verdict(verdict(times))
    page.write(out, args.page)


def verdict(times: dict[str, tuple[float, float]]) -> str:
    """The first trial on an empty and on a warm cache, the first batch after it, and the range over the
    new systems ({row: (wall s, process CPU s)})."""
    def both(name: str) -> str:
        wall, cpu = times[name]
        return f"{wall:.2f} s ({cpu:.2f} s of CPU)"
    text = (f"The first trial of a fresh installation compiles the kernel: {both('TwoLinkISS-v0, empty cache')} "
            f"on an empty cache, {both('TwoLinkISS-v0, warm cache')} once it is cached; the first batched step "
            f"after it {both('TwoLinkISS-v0 make_vec after single')}.")
    def span(rows: list[tuple[float, float]]) -> str:
        walls, cpus = [wall for wall, _ in rows], [cpu for _, cpu in rows]
        return (f"{min(walls):.2f} to {max(walls):.2f} s ({min(cpus):.2f} to {max(cpus):.2f} s of CPU, the "
                "interpreter's start included)")
    own = [t for name, t in times.items() if name.startswith("system in")]
    package = [t for name, t in times.items() if "new system" in name]
    if own:
        text += f" A system of the user's own compiles its own function only: {span(own)}."
    if package:
        text += f" A new system of the package, on the warm cache, compiles its own functions: {span(package)}."
    return text


def report(args: Args, source: Path) -> dict[str, tuple[float, float]]:
    """Print the page's table; return the median (wall time, process CPU time) of each row's first trial, s."""
    print(f"The first trial of each row, in a fresh process, on one new kernel cache folder in this order "
          f"(source: {'this checkout' if source == ROOT else f'`{source}`'}); medians over {args.repeats} cache "
          "folder(s). The process's CPU time (user + "
          "system) is inflated less than the wall time by a busy machine.\n")
    print(markdown_table(["first trial of", "time [s]", "process CPU [s]", "per folder [s]"]))
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            base = Path(tmp) / f"run{k}"
            base.mkdir()
            runs.append(rows(base / "kernels", source))
    times = {}
    for name in runs[0]:
        values = np.array([run[name] for run in runs])
        t, cpu = np.median(values, axis=0)
        print(markdown_row([name, f"{t:.2f}", f"{cpu:.2f}", ", ".join(f"{v:.2f}" for v in values[:, 0])]))
        times[name] = (float(t), float(cpu))
    return times


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
