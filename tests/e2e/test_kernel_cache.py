"""The compiled engine's on-disk cache at work: compiled once and shared by every system, per
user, trusted only when only this user can write it, repaired when damaged, usable when
read-only (the folder and trust checks alone: unit/test_engine_cache.py).

End-to-end checks run in fresh processes (numba's caches are per process); "loaded from the
cache" and "compiled" are read from the dispatchers' cache-hit and cache-miss statistics, not
inferred from timing or an equal result.
"""

import json
import os
import pickle
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

# One pytest-xdist worker runs this module: its folder ``warm`` is then made once.
pytestmark = pytest.mark.xdist_group("kernel_cache")

ROOT = Path(__file__).resolve().parents[2]
J_ZERO = 1.2520349949  # J of the paper's arm at the estimate (0, 0)
OTHER_UID = 65534  # nobody

PROBE = """
import json, os, sys, warnings
import numpy as np
with warnings.catch_warnings(record=True) as caught:  # the folder is checked at the first compilation
    warnings.simplefilter("always")
    from iac_gym.engine.cache import KernelCacheWarning, active_folder
    from iac_gym.engine.kernel import entry
    from iac_gym.envs import TwoLinkISSEnv
    env = TwoLinkISSEnv()
    out = {}
    if "trial" in sys.argv:
        out["J"] = env.simulate(np.zeros(2))["J"]
    if "second" in sys.argv:  # another system through the same kernel
        import toy_systems as t2
        out["second"] = t2.make_sim().run(t2.E_TRUE, np.zeros((2, 2))).J
    import kernel_standin
    if "standin" in sys.argv:
        out["standin"] = kernel_standin.call()
    for name, point in (("trial", entry.run), ("standin", kernel_standin.entry)):
        stats = point.dispatcher.stats
        out[name + "_hits"] = sum(stats.cache_hits.values())
        out[name + "_misses"] = sum(stats.cache_misses.values())
        out[name + "_cache"] = str(stats.cache_path) if stats.cache_path is None else os.path.realpath(stats.cache_path)
    folder = active_folder()
out["folder"] = None if folder is None else str(folder)
out["warnings"] = [str(w.message) for w in caught if issubclass(w.category, KernelCacheWarning)]
print(json.dumps(out))
"""


def run(code: str, *args: str, prefix: tuple = (), cwd=None, **env) -> str:
    """stdout of ``code`` in a fresh interpreter with ``env`` added (a None value unsets a variable)."""
    paths = [str(ROOT), str(ROOT / "tests"), str(ROOT / "tests" / "e2e")]
    environ = dict(os.environ, PYTHONPATH=os.pathsep.join(paths))
    for key, value in env.items():
        environ.pop(key, None) if value is None else environ.__setitem__(key, value)
    out = subprocess.run([*prefix, sys.executable, "-c", code, *args], capture_output=True, text=True,
                         env=environ, cwd=cwd)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout.strip()


def probe(folder: Path, *calls: str, **env) -> dict:
    env.setdefault("IAC_GYM_KERNEL_DIR", str(folder))
    return json.loads(run(PROBE, *calls, **env).splitlines()[-1])


@pytest.fixture(scope="module")
def warm(tmp_path_factory) -> tuple[Path, dict, dict]:
    """A private cache folder holding the trial and the stand-in, the probe of the process that
    compiled the stand-in into it, and the probe of a second process on it (which also runs a
    second system).

    The trial's compiled code is copied from this user's own kernel folder, where the first trial
    of any test (or ``python -m iac_gym.engine``) puts it: compiling it cold takes minutes, and
    the stand-in shows an entry point compiled into an empty folder."""
    user = json.loads(run(PROBE, "trial").splitlines()[-1])  # compiled there first if need be
    assert user["folder"] is not None and user["warnings"] == [], user
    folder = tmp_path_factory.mktemp("warm") / "kernels"
    folder.mkdir(mode=0o700)
    engine = Path(user["folder"])  # <kernel folder>/engine-<version>
    shutil.copytree(engine, folder / engine.name, ignore=shutil.ignore_patterns("*.tmp.*"))  # numba's partial writes
    first = probe(folder, "trial", "standin")
    second = probe(folder, "trial", "standin", "second")
    return folder, first, second


@pytest.fixture
def cache(warm, tmp_path) -> Path:
    """A private copy of the warm cache folder."""
    folder = tmp_path / "kernels"
    shutil.copytree(warm[0], folder)
    return folder


def numba_files(folder: Path, function: str, suffix: str) -> list[Path]:
    """numba's files of ``function`` ("module.name") in the cache ``folder``."""
    return sorted(folder.rglob(f"{function}-*{suffix}"))


STANDIN = "kernel_standin.doubled_sum"


# --- written, loaded, shared by every system ----------------------------------------------------


def test_an_entry_point_is_compiled_once_then_loaded_from_the_cache(tmp_path):
    folder = tmp_path / "kernels"  # created by the cache
    first = probe(folder, "standin")
    assert (first["standin"], first["standin_hits"], first["standin_misses"]) == (6.0, 0, 1)
    assert oct(folder.stat().st_mode & 0o777) == "0o700"
    assert first["folder"].startswith(str(folder)) and first["standin_cache"].startswith(str(folder))
    assert numba_files(folder, STANDIN, ".nbi") and numba_files(folder, STANDIN, ".nbc")
    second = probe(folder, "standin")  # compiles nothing: loaded from numba's cache
    assert (second["standin"], second["standin_hits"], second["standin_misses"]) == (6.0, 1, 0)
    assert first["warnings"] == second["warnings"] == []


def test_an_entry_points_compilation_is_announced_once_on_stderr_and_a_load_is_not(tmp_path):
    # The first trial used to wait minutes in silence while the kernel compiled.
    folder = tmp_path / "kernels"
    code = "import kernel_standin; kernel_standin.call(); kernel_standin.entry._native.clear(); kernel_standin.call()"
    environ = dict(os.environ, IAC_GYM_KERNEL_DIR=str(folder),
                   PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests"), str(ROOT / "tests" / "e2e")]))
    said = []
    for _ in range(2):  # compiled into the empty folder, then loaded from it
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=environ)
        assert out.returncode == 0, out.stderr[-3000:]
        said.append([line for line in out.stderr.splitlines() if line.startswith("iac_gym:")])
    assert len(said[0]) == 1 and said[1] == [], said
    from iac_gym.engine.kernel import COMPILE_TIME

    assert f"compiling the simulation kernel (doubled_sum, plain trials), once for this installation: {COMPILE_TIME}" \
        in said[0][0]
    assert str(folder) in said[0][0]


def test_the_kernel_is_loaded_from_the_cache(warm):
    folder, first, second = warm
    assert numba_files(folder, "kernel.run", ".nbi")  # the entry point's entry holds all the code it calls:
    assert not numba_files(folder, "kernel.integrate", ".nbi")  # the driver has no cache entry of its own
    for out in (first, second):
        assert abs(out["J"] - J_ZERO) < 1e-9 and out["warnings"] == []
        assert (out["trial_hits"], out["trial_misses"]) == (1, 0) and out["trial_cache"].startswith(str(folder))
    assert (first["standin_misses"], second["standin_hits"], second["standin"]) == (1, 1, 6.0)


def test_a_second_system_does_not_recompile_the_kernel(warm):
    """In the same process (after the arm) and in a fresh one (first), a second system's trial
    goes through the kernel's one compiled signature: no miss, and no new signature."""
    folder, _, second = warm
    assert second["second"] > 1e-6 and (second["trial_hits"], second["trial_misses"]) == (1, 0)
    code = textwrap.dedent("""
        import json, numpy as np
        from iac_gym.engine.kernel import entry
        import toy_systems as t2
        J = t2.make_sim().run(t2.E_TRUE, np.zeros((2, 2))).J
        stats = entry.run.dispatcher.stats
        print(json.dumps([J, sum(stats.cache_hits.values()), sum(stats.cache_misses.values()),
                          len(entry.run.dispatcher.signatures)]))
    """)
    J, hits, misses, signatures = json.loads(run(code, IAC_GYM_KERNEL_DIR=str(folder)))
    assert J == second["second"] and (hits, misses, signatures) == (1, 0, 1)


def test_default_folder_is_per_user_and_an_empty_variable_is_unset(cache, tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    out = probe(cache, IAC_GYM_KERNEL_DIR="", HOME=str(home), XDG_CACHE_HOME=None)
    assert out["folder"].startswith(str(home / ".cache" / "iac_gym" / "kernels"))


def test_unusable_kernel_folder_warns_and_compiles_in_memory(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    out = probe(blocker / "sub")
    assert out["folder"] is None
    assert len(out["warnings"]) == 1 and str(blocker / "sub") in out["warnings"][0]


MAIN_SYSTEM = """
import math, numba, numpy as np
from iac_gym.control import ISSDesign
from iac_gym.reference import PolynomialReference
from iac_gym.simulate import TrialSimulator
from iac_gym.systems import ControlAffineSystem

def terms(xi, t, p, b, A, Q):  # a plain function: the engine compiles it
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


def test_system_defined_in_main_is_a_plain_function(warm):
    assert run(MAIN_SYSTEM, IAC_GYM_KERNEL_DIR=str(warm[0])) == "ok True True"


def write_modules(folder: Path, **modules: str) -> None:
    for name, text in modules.items():
        (folder / f"{name}.py").write_text(textwrap.dedent(text))


SYSTEM_MODULE = """
import numba, numpy as np
from kc_stale_helper import q
from iac_gym.systems import ControlAffineSystem

@numba.njit(cache=True)  # numba alone would keep this function's machine code after q is edited
def terms(xi, t, p, b, A, Q):
    b[0] = -xi[0]
    A[0, 0] = 2.0
    Q[0] = q(xi[0])

class Scalar(ControlAffineSystem):
    relative_degrees = (1,)
    affine_terms = terms
    params = np.zeros(1)
"""

STALE_RUN = """
import numpy as np
from iac_gym.control import ISSDesign
from iac_gym.reference import PolynomialReference
from iac_gym.simulate import TrialSimulator
from kc_stale_system import Scalar

sim = TrialSimulator(Scalar(), ISSDesign((1,), [(3.0,)]), PolynomialReference([[0.0, 1.0]]), np.eye(1), 1.0)
print(repr(sim.run(np.array([[0.4]]), np.zeros((1, 1))).J))
"""


def test_edited_helper_in_another_module_gives_the_new_result(tmp_path, warm):
    """With q = 0 the controller's mismatch and robust terms vanish and J is exactly 0; after the
    edit to q = cos, a new process must not reuse stale machine code (J > 0)."""
    modules = tmp_path / "modules"
    modules.mkdir()
    write_modules(modules, kc_stale_system=SYSTEM_MODULE,
                  kc_stale_helper="import numba\n\n@numba.njit(cache=True)\ndef q(x):\n    return 0.0 * x\n")
    env = dict(IAC_GYM_KERNEL_DIR=str(warm[0]), NUMBA_CACHE_DIR=str(tmp_path / "numba"),
               PYTHONPATH=f"{ROOT}{os.pathsep}{modules}")
    assert float(run(STALE_RUN, **env)) == 0.0
    write_modules(modules, kc_stale_helper="import math, numba\n\n@numba.njit(cache=True)\ndef q(x):\n"
                                           "    return math.cos(x)\n")
    assert float(run(STALE_RUN, **env)) > 1e-6


def test_an_edit_to_the_engine_sources_gives_a_new_folder(tmp_path):
    """numba keys a cache on the function's own file: the engine's folder is keyed on all of its
    sources (and numba's code-generation settings), so an edited control law never meets old code."""
    copy = tmp_path / "pkg"
    shutil.copytree(ROOT / "iac_gym", copy / "iac_gym", ignore=shutil.ignore_patterns("__pycache__"))
    code = "import iac_gym.engine.cache as c; print(c.__file__, c._engine_version())"

    def version(**env) -> str:
        path, key = run(code, PYTHONPATH=str(copy), cwd=copy, **env).split()
        assert path.startswith(str(copy))
        return key

    before = version()
    with open(copy / "iac_gym" / "control.py", "a") as f:
        f.write("# edited\n")
    edited = version()
    assert edited != before and version(NUMBA_BOUNDSCHECK="1") not in (before, edited)


# --- trust ----------------------------------------------------------------------------------


needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="giving a file to another user needs root")


class _Trap:
    """Unpickling this creates ``marker``: proof that a file was deserialized."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return os.mkdir, (self.marker,)


def plant_traps(folder: Path, function: str) -> Path:
    """Replace ``function``'s numba index with a pickle that leaves a marker when loaded."""
    marker = folder.parent / "trap-sprung"
    for index in numba_files(folder, function, ".nbi"):
        index.write_bytes(pickle.dumps(_Trap(marker)))
    return marker


def test_group_or_world_writable_folder_is_refused(cache, warm):
    marker = plant_traps(cache, STANDIN)
    cache.chmod(0o777)
    out = probe(cache, "standin")
    assert out["folder"] is None and out["standin"] == 6.0  # compiled in memory
    assert len(out["warnings"]) == 1 and str(cache) in out["warnings"][0]
    assert "writable by group or others" in out["warnings"][0]
    assert not marker.exists()


def test_group_accessible_folder_with_a_group_writable_file_is_refused(cache):
    """numba writes 0o664 files under umask 002: fine in a folder nobody else can enter, not in
    one the group can read and enter (a group member could not replace the file, but the check
    does not rely on who is in the group)."""
    marker = plant_traps(cache, STANDIN)
    (index,) = numba_files(cache, STANDIN, ".nbi")
    index.chmod(0o664)
    cache.chmod(0o750)
    out = probe(cache)
    assert out["folder"] is None and not marker.exists()
    assert len(out["warnings"]) == 1 and str(index) in out["warnings"][0]


def test_a_folder_reached_through_a_symbolic_link_is_checked_at_its_real_path(cache, tmp_path):
    """The folder's real parent is world-writable without the sticky bit, behind a link from a
    private folder: refused (a lexical walk of the given path's ancestors sees only the link's)."""
    real = tmp_path / "ww" / "sub" / "k"
    real.parent.mkdir(parents=True)
    shutil.move(cache, real)
    (tmp_path / "ww").chmod(0o777)
    real.parent.chmod(0o700)
    (tmp_path / "link").symlink_to(real.parent)
    marker = plant_traps(real, STANDIN)
    out = probe(tmp_path / "link" / "k", "standin")
    assert out["folder"] is None and out["standin"] == 6.0 and not marker.exists()
    assert len(out["warnings"]) == 1 and "world-writable without the sticky bit" in out["warnings"][0]
    assert str(real) in out["warnings"][0] and "symbolic link" in out["warnings"][0]


SWAP = """
import json, shutil, sys, warnings
from pathlib import Path
if sys.argv[3] == "no descriptor":
    import iac_gym.engine.cache as engine_cache
    engine_cache._descriptor_path = lambda fd: None
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    from iac_gym.engine.cache import KernelCacheWarning, active_folder
    import kernel_standin
    checked = active_folder()  # the folder is checked here, before numba reads anything
    swapped, planted = Path(sys.argv[1]), Path(sys.argv[2])
    swapped.rename(swapped.with_name(swapped.name + "-checked"))
    planted.rename(swapped)  # the same path now names a folder with planted pickles
    value = kernel_standin.call()  # numba reads the function's index now
stats = kernel_standin.entry.dispatcher.stats
print(json.dumps({"standin": value, "hits": sum(stats.cache_hits.values()), "checked": checked is not None,
                  "warnings": [str(w.message) for w in caught if issubclass(w.category, KernelCacheWarning)]}))
"""


@pytest.mark.parametrize("held", ["descriptor", "no descriptor"])
@pytest.mark.parametrize("swapped", ["folder", "parent"])
def test_a_folder_swapped_after_the_check_is_never_read(cache, tmp_path, held, swapped):
    """The folder, or its parent, replaced between the trust check and numba's first read: the
    process reads the folder it checked (held open), or, where it cannot hold it, checks it again
    before the read and compiles in memory."""
    home = tmp_path / "home"
    home.mkdir()
    shutil.move(cache, home / "kernels")
    planted_home = tmp_path / "planted-home"
    shutil.copytree(home, planted_home)
    marker = plant_traps(planted_home / "kernels", STANDIN)
    if swapped == "folder":
        target, planted = home / "kernels", tmp_path / "planted-kernels"
        shutil.move(planted_home / "kernels", planted)
    else:
        target, planted = home, planted_home
    if held == "no descriptor":  # a planted folder of the user's own passes the checks: give it away
        for path in [planted, *planted.rglob("*")]:
            path.chmod(0o777) if path.is_dir() else path.chmod(0o666)
    out = json.loads(run(SWAP, str(target), str(planted), held,
                         IAC_GYM_KERNEL_DIR=str(home / "kernels")).splitlines()[-1])
    assert out["checked"] and out["standin"] == 6.0 and not marker.exists()
    if held == "descriptor":
        assert out["hits"] == 1 and out["warnings"] == []  # loaded from the folder that was checked
    else:
        assert out["hits"] == 0 and len(out["warnings"]) == 1 and "changed after it was checked" in out["warnings"][0]


@needs_root
def test_folder_of_another_user_is_refused(cache):
    marker = plant_traps(cache, "kernel.run")
    os.chown(cache, OTHER_UID, OTHER_UID)
    out = probe(cache)
    assert out["folder"] is None and not marker.exists()
    assert len(out["warnings"]) == 1 and f"owned by uid {OTHER_UID}" in out["warnings"][0]


@needs_root
def test_numba_index_of_another_user_is_not_unpickled(cache, warm):
    marker = plant_traps(cache, STANDIN)
    for index in numba_files(cache, STANDIN, ".nbi"):
        os.chown(index, OTHER_UID, OTHER_UID)
    out = probe(cache, "standin")
    assert not marker.exists()
    assert out["standin"] == 6.0 and out["standin_hits"] == 0
    assert len(out["warnings"]) == 1 and f"owned by uid {OTHER_UID}" in out["warnings"][0]
    assert str(cache) in out["warnings"][0]


PLANT = """
import pickle, sys
from numba.core.caching import FunctionCache
import iac_gym.systems.two_link as arm
from iac_gym import _linalg, control
from test_kernel_cache import _Trap
for f in (arm.two_link_affine_terms, arm._inertia, arm._gravity, control.iss_control, _linalg.lu_factor):
    path = FunctionCache(f.py_func)._cache_file._index_path  # where numba alone would look
    with open(path, "wb") as out:
        pickle.dump(_Trap(sys.argv[1]), out)
    print(path)
"""


def test_world_writable_numba_cache_dir_is_never_read(tmp_path, warm):
    """numba's own NUMBA_CACHE_DIR is not the package's: pickles planted there, at the paths numba
    would read for the arm's and the control law's functions, are never loaded, through the public
    ``TwoLinkArm().evaluate`` or a trial."""
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    marker = tmp_path / "trap-sprung"
    planted = run(PLANT, str(marker), NUMBA_CACHE_DIR=str(shared)).splitlines()
    assert len(planted) == 5 and all(p.startswith(str(shared)) for p in planted)
    evaluate = ("import numpy as np; from iac_gym.systems import TwoLinkArm; "
                "print(TwoLinkArm().evaluate(np.full(4, 0.1))[0].tolist())")
    assert json.loads(run(evaluate, NUMBA_CACHE_DIR=str(shared), IAC_GYM_KERNEL_DIR=str(warm[0])))
    out = probe(warm[0], "trial", NUMBA_CACHE_DIR=str(shared))
    assert abs(out["J"] - J_ZERO) < 1e-9 and out["warnings"] == []
    assert not marker.exists()
    assert not out["trial_cache"].startswith(str(shared))


# --- damage -----------------------------------------------------------------------------------


@pytest.mark.parametrize("damage", ["nbi truncated", "nbc truncated", "nbc garbage", "nbi folder"])
def test_damaged_numba_cache_is_discarded_and_rebuilt(cache, warm, damage):
    kind, how = damage.split()
    (path,) = numba_files(cache, STANDIN, f".{kind}")
    data = path.read_bytes()
    if how == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif how == "garbage":
        path.write_bytes(os.urandom(len(data)))
    else:
        path.unlink()
        path.mkdir()
    out = probe(cache, "standin")
    assert out["standin"] == 6.0 and out["standin_misses"] == 1
    assert len(out["warnings"]) == 1 and str(cache) in out["warnings"][0] and "damaged" in out["warnings"][0]
    again = probe(cache, "standin")  # rebuilt: the next process loads it
    assert (again["standin_hits"], again["standin_misses"], again["warnings"]) == (1, 0, [])


def test_concurrent_first_compiles_leave_a_working_cache(tmp_path):
    """Two processes starting on one empty folder at once: both get the right value without a
    warning, and the folder they leave loads in a third process without compiling (the stand-in:
    the same cache writes as the kernel's)."""
    folder = tmp_path / "kernels"
    environ = dict(os.environ, IAC_GYM_KERNEL_DIR=str(folder),
                   PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests"), str(ROOT / "tests" / "e2e")]))
    procs = [subprocess.Popen([sys.executable, "-c", PROBE, "standin"], stdout=subprocess.PIPE, text=True,
                              env=environ) for _ in range(2)]
    outs = [json.loads(p.communicate()[0].splitlines()[-1]) for p in procs]
    # Each compiled it or, if the other had written it first (a fast compile), loaded it.
    assert all(o["standin_misses"] + o["standin_hits"] == 1 and o["warnings"] == [] for o in outs)
    assert sum(o["standin_misses"] for o in outs) >= 1
    assert outs[0]["standin"] == outs[1]["standin"] == 6.0
    third = probe(folder, "standin")
    assert (third["standin_hits"], third["standin_misses"], third["standin"]) == (1, 0, 6.0)


# --- read-only --------------------------------------------------------------------------------


def read_only(folder: Path) -> tuple:
    """A command prefix under which ``folder`` is read-only: a private read-only bind mount as
    root (root writes through permission bits), plain permissions otherwise."""
    if os.geteuid() != 0:
        for path in [folder, *(p for p in folder.rglob("*") if p.is_dir())]:
            path.chmod(0o500)
        return ()
    if not shutil.which("unshare") or subprocess.run(["unshare", "-m", "true"], capture_output=True).returncode:
        pytest.skip("needs unshare and mount rights to make a read-only folder as root")
    script = f'mount --bind "{folder}" "{folder}" && mount -o remount,bind,ro "{folder}" && exec "$@"'
    return "unshare", "-m", "--propagation", "private", "sh", "-c", script, "sh"


def listing(folder: Path) -> list:
    return sorted((str(p.relative_to(folder)), p.stat().st_mtime_ns) for p in folder.rglob("*"))


@pytest.mark.parametrize("filled", [True, False])
def test_read_only_folder_is_used_without_writing_anywhere_shared(cache, tmp_path, filled):
    if not filled:
        shutil.rmtree(cache)
        cache.mkdir(mode=0o700)
    before = listing(cache)
    home = tmp_path / "home"
    home.mkdir()
    out = json.loads(run(PROBE, *(["trial"] if filled else []), prefix=read_only(cache),
                         IAC_GYM_KERNEL_DIR=str(cache), HOME=str(home), XDG_CACHE_HOME=None,
                         NUMBA_CACHE_DIR=None).splitlines()[-1])
    assert listing(cache) == before
    assert not list(home.rglob("*.nbi"))  # numba did not fall back to ~/.cache/numba
    assert not out["trial_cache"].startswith(str(home)) and not out["trial_cache"].startswith(str(cache))
    assert not out["trial_cache"].startswith(str(ROOT))  # nor to the package's __pycache__
    if filled:
        assert out["trial_hits"] == 1 and abs(out["J"] - J_ZERO) < 1e-9 and out["warnings"] == []
    else:
        assert len(out["warnings"]) == 1 and str(cache) in out["warnings"][0]
        assert "read-only" in out["warnings"][0]
