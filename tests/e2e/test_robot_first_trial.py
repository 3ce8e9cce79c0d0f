"""A robot in a fresh process on a warm install: a URDF the process has never seen compiles nothing (the
rigid-body functions and the kernel are loaded from the cache: read from the dispatchers' cache-hit and
cache-miss statistics, not inferred from timing). The first trial's time is measured by
``benchmarks/compile_time.py`` (its page: docs/measured/compile-time), not asserted here: it depends on the
machine's load."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

PROBE = """
import json, sys
import gymnasium as gym
import numpy as np
import iac_gym
from iac_gym.engine.kernel import entry
from iac_gym.systems import _tree_dynamics as td
out = {}
env = gym.make("PandaISS-v0")
env.reset(seed=0)
out["J"] = float(-env.step(np.zeros(7, dtype=np.float32))[1])
if len(sys.argv) > 1:  # a URDF never seen: the Panda with a heavier third link, through Pinocchio
    from iac_gym.envs import ISSBanditEnv
    from iac_gym.systems import RigidBodySystem
    from iac_gym.systems.rigid_body import robot_regressor
    system = RigidBodySystem.from_urdf(sys.argv[1], locked_joints=["panda_finger_joint1", "panda_finger_joint2"],
                                       regressor=robot_regressor("panda"))
    spec = env.unwrapped.iss_spec.replace(system=system)
    new = ISSBanditEnv(spec)
    new.reset(seed=0)
    out["J_new"] = float(-new.step(np.zeros(7, dtype=np.float32))[1])
for name, dispatcher in (("trial", entry.run.dispatcher), ("terms", td.rigid_body_affine_terms),
                         ("dynamics", td.dynamics_at)):
    out[name + "_hits"] = sum(dispatcher.stats.cache_hits.values())
    out[name + "_misses"] = sum(dispatcher.stats.cache_misses.values())
print(json.dumps(out))
"""


def probe(*args: str) -> dict:
    environ = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True, env=environ,
                         cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_new_urdf_in_a_fresh_process_compiles_nothing(tmp_path):
    pytest.importorskip("pinocchio")
    from iac_gym.systems.rigid_body import robot_files

    urdf = robot_files("panda")["urdf"].read_text()
    assert urdf.count('<mass value="3.228604"') == 1
    path = tmp_path / "heavier_panda.urdf"
    path.write_text(urdf.replace('<mass value="3.228604"', '<mass value="3.9"'))
    probe()  # warms the cache if this installation has never run a robot (compiles, once)
    fresh = probe(str(path))
    for name in ("trial", "terms", "dynamics"):
        assert fresh[name + "_misses"] == 0 and fresh[name + "_hits"] >= 1, fresh
    assert fresh["J_new"] != fresh["J"]  # the new robot is another plant, through the same compiled code
