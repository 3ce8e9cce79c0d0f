"""The sweeps' run queue after a crash: orphaned workers start no queued run and end with the
benchmark; compare_agents.py's runs and recorded configuration are written atomically, and a
damaged configuration is read with a clear error."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"
sys.path.insert(0, str(BENCH))

import compare_agents  # noqa: E402
import runqueue  # noqa: E402


def a_dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (an exited child nobody reaped yet)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_owner_alive_only_in_the_benchmark_and_its_children():
    assert runqueue.owner_alive(None)  # cluster workers: not tracked
    assert runqueue.owner_alive(os.getpid())  # n_jobs=1: the benchmark itself
    assert runqueue.owner_alive(os.getppid())  # a worker whose parent is the benchmark
    assert not runqueue.owner_alive(a_dead_pid())


ORPHAN = """
import sys
sys.path.insert(0, {bench!r})
import runqueue
runqueue.run_job(runqueue.Job("a run", print, ("the run started",)), owner_pid={owner})
"""


def test_an_orphaned_worker_starts_no_queued_run(tmp_path):
    """A worker process whose benchmark is gone ends at its next job, before the job starts."""
    run = lambda owner: subprocess.run([sys.executable, "-c", ORPHAN.format(bench=str(BENCH), owner=owner)],  # noqa: E731
                                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    out = run(a_dead_pid())
    assert out.returncode == 1 and "the run started" not in out.stdout, out.stderr[-2000:]
    assert "the run started" in run(os.getpid()).stdout  # the same job, its benchmark (this test) alive: runs


WORKER = """
import sys, time
sys.path.insert(0, {bench!r})
import runqueue
runqueue.guard_worker(int(sys.argv[1]), poll=0.1)
print("guarded", flush=True)
time.sleep(120)
"""
OWNER = """
import os, subprocess, sys
worker = subprocess.Popen([sys.executable, "-c", sys.argv[1], str(os.getpid())])
print(worker.pid, flush=True)
worker.wait()
"""


def test_a_guarded_worker_ends_when_its_benchmark_is_killed():
    """A worker in the middle of a run (here: sleeping) ends within seconds of its benchmark's kill -9."""
    owner = subprocess.Popen([sys.executable, "-c", OWNER, WORKER.format(bench=str(BENCH))], stdout=subprocess.PIPE,
                             text=True)
    try:
        worker = int(owner.stdout.readline())
        assert owner.stdout.readline().strip() == "guarded"
        assert running(worker)
        time.sleep(0.5)
        assert running(worker)  # the guard leaves a worker of a live benchmark alone
        os.kill(owner.pid, signal.SIGKILL)
        owner.wait()
        t0 = time.perf_counter()
        while running(worker) and time.perf_counter() - t0 < 10:
            time.sleep(0.05)
        assert not running(worker), "the worker outlived its benchmark"
        assert time.perf_counter() - t0 < 5
    finally:
        owner.kill()


def descendants(pid: int) -> dict[int, str]:
    """The processes below ``pid`` (children, their children, ...) and their command lines."""
    out = subprocess.run(["ps", "-ww", "-eo", "pid=,ppid=,args="], capture_output=True, text=True, check=True).stdout
    children: dict[int, list[tuple[int, str]]] = {}
    for line in out.splitlines():
        child, parent, args = (line.split(None, 2) + [""])[:3]
        children.setdefault(int(parent), []).append((int(child), args))
    found, todo = {}, [pid]
    while todo:
        for child, args in children.get(todo.pop(), []):
            found[child] = args
            todo.append(child)
    return found


@pytest.mark.e2e
@pytest.mark.parametrize("argv", [["learner_suite.py", "--learners", "best", "--configs", "default", "--seeds",
                                   *map(str, range(8))],
                                  ["compare_agents.py", "--agents", "best", "random", "--budget", "30", "--seeds",
                                   *map(str, range(4))]], ids=lambda argv: argv[0])
def test_after_kill_9_of_the_benchmark_its_workers_end(tmp_path, argv):
    """``--n-jobs 2``: kill -9 once both workers run; within seconds no worker (nor their helpers) is
    left, and the queue was not worked through."""
    proc = subprocess.Popen([sys.executable, str(BENCH / argv[0]), *argv[1:], "--n-jobs", "2", "--out",
                             str(tmp_path)], cwd=BENCH, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.perf_counter()
        workers = lambda: [p for p, args in descendants(proc.pid).items() if "LokyProcess" in args]  # noqa: E731
        while len(workers()) < 2 and time.perf_counter() - t0 < 900:  # a cold kernel cache compiles first
            time.sleep(0.2)
        time.sleep(3)  # the workers start their first runs
        assert len(workers()) == 2, "the workers did not start"
        below = list(descendants(proc.pid))
    finally:
        proc.kill()
        proc.wait()
    t0 = time.perf_counter()
    while any(running(pid) for pid in below) and time.perf_counter() - t0 < 30:
        time.sleep(0.1)
    left = [pid for pid in below if running(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)  # do not leave them behind if the test fails
    assert not left, f"{len(left)} processes outlived the benchmark by 30 s"
    assert time.perf_counter() - t0 < 15  # unguarded, idle loky workers wait 300 s for work
    finished = [p for p in [*tmp_path.rglob("*.json"), *tmp_path.rglob("*.csv")] if p.name != "config.json"]
    assert len(finished) < 8  # of the 8 runs queued


def test_a_run_is_saved_atomically(tmp_path):
    path = tmp_path / "random__seed0.csv"
    compare_agents.save_run(path, compare_agents.run_one("random", 0, 3, "TwoLinkISS-v0", {}, [0.3, 0.6]), 2)
    assert len(path.read_text().splitlines()) == 4  # header + 3 trials
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left


@pytest.mark.parametrize("damage", ["", '{"budget": 3, "env_kw', "\x00\x01"])
def test_a_damaged_config_is_named_not_a_traceback(tmp_path, damage):
    (tmp_path / "runs").mkdir()
    (tmp_path / "config.json").write_text(damage)
    args = compare_agents.Args(out=str(tmp_path), agents=["random"], seeds=[0], budget=3, n_jobs=1)
    with pytest.raises(SystemExit, match="config.json is unreadable"):
        compare_agents.main(args)


def test_the_config_is_written_atomically(tmp_path, monkeypatch):
    """The config reaches its name by os.replace from a temporary file, never by a partial write."""
    replaced = []
    real_replace = os.replace
    monkeypatch.setattr(compare_agents.os, "replace", lambda a, b: (replaced.append(Path(b).name), real_replace(a, b)))
    args = compare_agents.Args(out=str(tmp_path), agents=["random"], seeds=[0], budget=3, n_jobs=1)
    compare_agents.main(args)
    assert "config.json" in replaced and "random__seed0.csv" in replaced
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
