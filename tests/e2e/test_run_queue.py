"""The sweeps' run queue on worker processes and on a Dask cluster: the same results as loky's.

A sweep run by its command line on a local Dask cluster (``--backend dask --scheduler ADDRESS``)
writes, run for run, the same trials as on loky's local processes; the cluster's workers, which
cannot import the benchmark modules beforehand, are sent them by the script and ran the trials.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
BENCH = ROOT / "benchmarks"
sys.path.insert(0, str(BENCH))

from runqueue import Job, JobError, QueueArgs, run_jobs  # noqa: E402

TIMINGS = ("trial_seconds", "worker")
"""The columns of a run's CSV that say when and where it ran, not what it computed."""


def sweep(out: Path, *queue: str) -> None:
    """A tiny compare_agents.py sweep: two learners x two seeds x 3 trials, into ``out``."""
    done = subprocess.run([sys.executable, str(BENCH / "compare_agents.py"), "--agents", "random", "mes", "--seeds",
                           "0", "1", "--budget", "3", "--out", str(out), *queue], capture_output=True, text=True,
                          cwd=BENCH, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]


def runs(out: Path) -> dict[str, list[dict]]:
    """Each run's rows (``runs/*.csv``), as written, text for text."""
    found = {}
    for path in sorted((out / "runs").glob("*.csv")):
        with open(path, newline="") as fh:
            found[path.name] = list(csv.DictReader(fh))
    return found


def computed(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items() if k not in TIMINGS} for row in rows]


def pids(found: dict[str, list[dict]]) -> set[int]:
    return {int(row["worker"].rsplit(":", 1)[1]) for rows in found.values() for row in rows}


@pytest.fixture
def local_cluster(monkeypatch):
    """A Dask cluster of two worker processes whose sys.path holds no benchmarks folder (as on
    another machine), and a client of it."""
    distributed = pytest.importorskip("dask.distributed")
    monkeypatch.setattr(sys, "path", [p for p in sys.path if Path(p or ".").resolve() != BENCH])  # the workers copy it
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        yield cluster, client


def test_a_sweep_on_a_local_dask_cluster_writes_the_runs_loky_writes(tmp_path, local_cluster):
    import importlib.util

    cluster, client = local_cluster
    workers = set(client.run(os.getpid).values())
    assert set(client.run(importlib.util.find_spec, "runqueue").values()) == {None}  # not importable yet
    sweep(tmp_path / "dask", "--backend", "dask", "--scheduler", cluster.scheduler_address)
    sweep(tmp_path / "loky", "--backend", "loky", "--n-jobs", "2")
    on_dask, on_loky = runs(tmp_path / "dask"), runs(tmp_path / "loky")
    assert sorted(on_dask) == ["mes__seed0.csv", "mes__seed1.csv", "random__seed0.csv", "random__seed1.csv"]
    assert sorted(on_loky) == sorted(on_dask)
    for name in on_dask:
        assert len(on_dask[name]) == 3 and computed(on_dask[name]) == computed(on_loky[name]), name
    assert pids(on_dask) <= workers and not pids(on_loky) & workers  # the cluster ran the trials, loky did not


# ---- the queue itself on loky's worker processes -------------------------------------------------

def draws(seed: int, size: int) -> np.ndarray:
    """A job's result from its seed alone (size,)."""
    return np.random.default_rng(seed).normal(size=size)


def bad_seed(seed: int) -> None:
    raise ValueError(f"seed {seed} is cursed")


def test_loky_workers_give_the_in_process_results_in_the_jobs_order():
    jobs = [Job(("run", seed), draws, (seed, 4)) for seed in (5, 3, 9, 1, 7)]
    alone = run_jobs(jobs, QueueArgs(n_jobs=1, backend="loky"))
    pooled = run_jobs(jobs, QueueArgs(n_jobs=2, backend="loky"))
    assert list(pooled) == list(alone) == [job.key for job in jobs]
    for key in alone:
        np.testing.assert_array_equal(pooled[key], alone[key])


def test_a_failing_job_on_a_worker_process_is_named():
    jobs = [Job(("mes", 0), draws, (0, 2)), Job(("mes", 13), bad_seed, (13,))]
    failed = r"run \('mes', 13\) failed on [^:]+:\d+: ValueError: seed 13 is cursed"
    with pytest.raises(JobError, match=failed) as caught:
        run_jobs(jobs, QueueArgs(n_jobs=2, backend="loky"))
    assert f":{os.getpid()}:" not in str(caught.value).splitlines()[0]  # it ran in a worker, not here
