"""The compiled kernel reads and writes only inside its arrays (numba's bounds checking on).

The kernel runs without reference counting or bounds checks for speed; an out-of-bounds read
there is silent and makes results depend on whatever lies in memory. This test recompiles it
in a subprocess with NUMBA_BOUNDSCHECK=1, which turns any such access into an IndexError.
"""

import os
import subprocess
import sys
from pathlib import Path

CODE = """
import numpy as np
from iac_gym.envs import TwoLinkISSEnv
import toy_systems as t2
env = TwoLinkISSEnv(record_trajectory=True)
for a in [(0.0, 0.0), (1.0, -1.0), (0.3, 0.6)]:
    assert env.step(np.array(a))[4]["status"] == "ok"
env.core.simulator.error_derivative(0.3, np.full(4, 0.01), np.eye(2), np.zeros((2, 2)))
sim = t2.make_sim()
assert sim.run(t2.E_TRUE, np.zeros((2, 2)), record=True).status == "ok"
print("ok")
"""


def test_kernel_is_in_bounds():
    # The engine's cache folder is keyed on NUMBA_BOUNDSCHECK: a bounds-checked build never meets a plain one.
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1")
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, env=env,
                         cwd=Path(__file__).parents[1])  # tests/: toy_systems
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]
