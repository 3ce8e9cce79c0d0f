"""The sweeps' run queue (benchmarks/runqueue.py) in this process: its arguments, the order of its
results, a failing job, what it sends a Dask cluster. No worker process starts here (threads and
in-process runs only; tests/e2e/test_run_queue.py runs the process and cluster back-ends)."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import sys
import threading
import time
import types
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import common  # noqa: E402
import runqueue  # noqa: E402
from runqueue import Job, JobError, QueueArgs, run_jobs  # noqa: E402


@dataclasses.dataclass
class Args(QueueArgs):
    """A sweep's arguments: its own and the run queue's."""

    seeds: list = common.seeds_arg([0, 1])


def parse(argv: list[str]) -> tuple[Args | None, str]:
    """``(args, "")`` or ``(None, stderr)`` of a refusal (exit status 2)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            return common.parse_args(Args, "", argv), ""
        except SystemExit as exc:
            assert exc.code == 2
            return None, err.getvalue()


def queue(backend: str = "threading", n_jobs: int = 1) -> QueueArgs:
    return QueueArgs(n_jobs=n_jobs, backend=backend)


def draws(seed: int, size: int) -> np.ndarray:
    """A job's result from its seed alone (size,)."""
    return np.random.default_rng(seed).normal(size=size)


# ---- the arguments ---------------------------------------------------------------------------------

def test_the_queue_arguments_and_their_defaults():
    args, _ = parse([])
    assert (args.n_jobs, args.backend, args.scheduler, args.seeds) == (2, "loky", "", [0, 1])
    args, _ = parse(["--backend", "dask", "--scheduler", "tcp://host:8786", "--n-jobs", "4"])
    assert (args.n_jobs, args.backend, args.scheduler) == (4, "dask", "tcp://host:8786")
    assert parse(["--backend", "ray", "--scheduler", "auto"])[0].scheduler == "auto"


@pytest.mark.parametrize("argv, message", [
    (["--backend", "spark"], "argument --backend: invalid choice: 'spark' (choose from loky, threading, dask, ray)"),
    (["--n-jobs", "0"], "argument --n-jobs: must be >= 1, got 0"),
    (["--scheduler", "tcp://host:8786"], "argument --scheduler: is the address of a Dask or Ray cluster: give it "
                                         "with --backend dask or ray, not loky (got 'tcp://host:8786')"),
    (["--backend", "threading", "--scheduler", "auto"], "not threading (got 'auto')"),
    (["--seeds", "1", "2", "1"], "argument --seeds: each value once, got 1 more than once"),
])
def test_a_queue_argument_that_cannot_work_is_refused_saying_why(argv, message):
    args, stderr = parse(argv)
    assert args is None and stderr.startswith("usage: ") and message in stderr, stderr


def test_an_unknown_backend_is_refused_by_the_context_manager_too():
    with pytest.raises(ValueError, match="backend must be one of loky, threading, dask, ray, got 'spark'"):
        with runqueue.joblib_backend("spark"):
            pass


def test_a_missing_cluster_package_is_named_with_its_install_command():
    with pytest.raises(SystemExit, match=r"--backend ray needs no_such_module_xyz: pip install 'ray\[default\]'"):
        runqueue._needs("no_such_module_xyz", "ray", "'ray[default]'")


# ---- the results -----------------------------------------------------------------------------------

def test_results_come_in_the_jobs_order_whatever_order_they_finish():
    """Four threads, the first job the slowest: they finish in reverse, the results keep the jobs' order."""
    finished = []
    jobs = [Job(("run", k), time.sleep, (0.1 * (3 - k),)) for k in range(4)]
    results = run_jobs(jobs, queue(n_jobs=4), on_done=lambda key, result: finished.append(key))
    assert list(results) == [job.key for job in jobs]
    assert finished == [job.key for job in reversed(jobs)]  # on_done: as each finished


@pytest.mark.parametrize("n_jobs", [1, 3])
def test_the_results_do_not_depend_on_the_worker_count(n_jobs):
    jobs = [Job((name, seed), draws, (seed, 3 + len(name))) for name in ("best", "mes") for seed in (2, 0, 1)]
    results = run_jobs(jobs, queue(n_jobs=n_jobs))
    assert list(results) == [("best", 2), ("best", 0), ("best", 1), ("mes", 2), ("mes", 0), ("mes", 1)]
    for (name, seed), value in results.items():
        np.testing.assert_array_equal(value, draws(seed, 3 + len(name)))


def test_jobs_run_in_parallel_on_threads():
    barrier = threading.Barrier(2, timeout=10)  # each job waits for the other: one worker would deadlock
    results = run_jobs([Job(k, barrier.wait) for k in ("a", "b")], queue(n_jobs=2))
    assert sorted(results.values()) == [0, 1]


def test_no_jobs_no_results():
    assert run_jobs([], queue()) == {}


def test_repeated_keys_are_refused_naming_them():
    with pytest.raises(ValueError, match=r"job keys must be unique, repeated: \('mes', 1\)"):
        run_jobs([Job(("mes", 1), draws, (1, 2)), Job(("mes", 2), draws, (2, 2)), Job(("mes", 1), draws, (1, 2))],
                 queue())


def bad_seed(seed: int) -> None:
    raise ValueError(f"seed {seed} is cursed")


@pytest.mark.parametrize("n_jobs", [1, 2])
def test_a_failing_job_raises_naming_the_job_the_worker_and_the_error(n_jobs):
    jobs = [Job(("mes", 0), draws, (0, 2)), Job(("mes", 13), bad_seed, (13,))]
    with pytest.raises(JobError) as caught:
        run_jobs(jobs, queue(n_jobs=n_jobs))
    text = str(caught.value)
    assert text.startswith("run ('mes', 13) failed on ") and ": ValueError: seed 13 is cursed" in text.splitlines()[0]
    assert 'in bad_seed\n    raise ValueError(f"seed {seed} is cursed")' in text  # the worker's traceback
    assert caught.value.key == ("mes", 13)


def test_a_job_error_survives_pickling():
    import pickle

    error = pickle.loads(pickle.dumps(JobError(("best", 4), "on host:1: KeyError: 'x'")))
    assert error.key == ("best", 4) and str(error) == "run ('best', 4) failed on host:1: KeyError: 'x'"


def test_the_guard_does_nothing_in_the_benchmarks_own_process():
    import os

    assert runqueue.run_job(Job("k", draws, (5, 2)), owner_pid=os.getpid())[0] == "k"
    assert runqueue.run_job(Job("k", draws, (5, 2)), owner_pid=None)[0] == "k"


# ---- what a Dask cluster is sent -----------------------------------------------------------------

class FakeClient:
    """Records what ``upload_benchmarks`` asks of a Dask client."""

    def __init__(self):
        self.uploaded, self.ran = [], []

    def upload_file(self, filename: str, load: bool = True) -> None:
        self.uploaded.append((Path(filename).name, load))

    def run(self, fn, *args):
        self.ran.append((fn, args))


def test_a_dask_cluster_is_sent_every_benchmark_module_and_forgets_stale_ones():
    client = FakeClient()
    runqueue.upload_benchmarks(client)
    names = sorted(p.name for p in (ROOT / "benchmarks").glob("*.py"))
    assert {"common.py", "plots.py", "external.py", "runqueue.py", "compare_agents.py"} <= set(names)
    assert client.uploaded == [(name, False) for name in names]  # each file, none imported on upload
    [(forget, (forgotten,))] = client.ran
    assert forgotten == [Path(name).stem for name in names]
    sys.modules["iac_gym_stale_module"] = types.ModuleType("iac_gym_stale_module")
    forget(["iac_gym_stale_module"])  # what each worker runs: the next job imports the uploaded file
    assert "iac_gym_stale_module" not in sys.modules
