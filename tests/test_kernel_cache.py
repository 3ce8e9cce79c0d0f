"""The compiled kernel is cached on disk per system and source version, with in-memory fallbacks."""

import os
import subprocess
import sys
from pathlib import Path

TRIAL = "import numpy as np; from iac_gym.envs import TwoLinkISSEnv; print(TwoLinkISSEnv().simulate(np.zeros(2))['J'])"

MAIN_SYSTEM = """
import math, numba, numpy as np
from iac_gym.control import ISSDesign
from iac_gym.reference import PolynomialReference
from iac_gym.simulate import TrialSimulator
from iac_gym.systems import ControlAffineSystem

@numba.njit
def terms(xi, t, p, b, A, Q):
    b[0] = -xi[0]
    A[0, 0] = 2.0
    Q[0] = math.cos(xi[0])

class Scalar(ControlAffineSystem):
    relative_degrees = (1,)
    affine_terms = terms
    params = np.zeros(1)

sim = TrialSimulator(Scalar(), ISSDesign((1,), [(3.0,)]), PolynomialReference([[0.0, 1.0]]), np.eye(1), 1.0)
exact = sim.run(np.array([[0.4]]), np.array([[0.4]]))
off = sim.run(np.array([[0.4]]), np.zeros((1, 1)))
print(exact.status, exact.J < 1e-12, off.J > 1e-6)
"""


def python(code: str, **env) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=dict(os.environ, **env))
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip()


def test_kernel_is_written_and_cached_in_the_kernel_folder(tmp_path):
    J = python(TRIAL, IAC_GYM_KERNEL_DIR=str(tmp_path))
    assert abs(float(J) - 1.2520349949) < 1e-9
    kernels = list(tmp_path.glob("_iac_kernel_*.py"))
    assert len(kernels) == 1
    assert any((tmp_path / "__pycache__").glob(f"{kernels[0].stem}.integrate-*.nbi"))
    assert python(TRIAL, IAC_GYM_KERNEL_DIR=str(tmp_path)) == J  # loaded from the cache
    assert len(list(tmp_path.glob("_iac_kernel_*.py"))) == 1


def test_unwritable_kernel_folder_falls_back_to_memory(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert abs(float(python(TRIAL, IAC_GYM_KERNEL_DIR=str(blocker / "sub"))) - 1.2520349949) < 1e-9


def test_system_defined_in_main_compiles_in_memory(tmp_path):
    assert python(MAIN_SYSTEM, IAC_GYM_KERNEL_DIR=str(tmp_path)) == "ok True True"
    assert not list(tmp_path.glob("_iac_kernel_*.py"))


def test_kernel_file_name_follows_the_sources(tmp_path):
    """An edit to the system, the law or the linear algebra gives a new kernel, never a stale cache."""
    import iac_gym.simulate as simulate
    from iac_gym.systems.two_link import two_link_affine_terms

    sources = simulate._kernel_sources(two_link_affine_terms)
    assert [p.name for p in sources] == ["two_link.py", "control.py", "_linalg.py"]
    assert all(Path(p).exists() for p in sources)
    dep = tmp_path / "system.py"
    dep.write_text("def f(): return 1\n")
    first = simulate._kernel_name("kernel source", [dep])
    assert simulate._kernel_name("kernel source", [dep]) == first
    dep.write_text("def f(): return 2\n")
    assert simulate._kernel_name("kernel source", [dep]) != first
    assert simulate._kernel_name("other kernel source", [dep]) != simulate._kernel_name("kernel source", [dep])
