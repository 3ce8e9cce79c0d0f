"""compare_agents.py after a crash: orphaned workers start no queued run, and the recorded
configuration is written atomically and read with a clear error when damaged."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"
sys.path.insert(0, str(BENCH))

import compare_agents  # noqa: E402


def a_dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_owner_alive_only_in_the_benchmark_and_its_children():
    assert compare_agents.owner_alive(None)  # cluster workers: not tracked
    assert compare_agents.owner_alive(os.getpid())  # n_jobs=1: the benchmark itself
    assert compare_agents.owner_alive(os.getppid())  # a worker whose parent is the benchmark
    assert not compare_agents.owner_alive(a_dead_pid())


def test_an_orphaned_worker_starts_no_queued_run(tmp_path):
    path = tmp_path / "random__seed0.csv"
    out = compare_agents.run_one("random", 0, 3, "TwoLinkISS-v0", {}, [0.3, 0.6], str(path), owner_pid=a_dead_pid())
    assert out == "" and not path.exists() and list(tmp_path.iterdir()) == []


def test_a_run_for_a_live_owner_writes_its_file(tmp_path):
    path = tmp_path / "random__seed0.csv"
    out = compare_agents.run_one("random", 0, 3, "TwoLinkISS-v0", {}, [0.3, 0.6], str(path), owner_pid=os.getpid())
    assert out == str(path) and len(path.read_text().splitlines()) == 4  # header + 3 trials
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
