"""The run queue of the sweep scripts: independent runs as jobs on local workers or a Dask / Ray cluster.

A sweep (``compare_agents.py``, ``learner_suite.py``, ``sample_efficiency.py``,
``model_based_vs_model_free.py``, ``realism.py``, ``safe_learning.py``) lists its independent runs as ``Job``s, each
a function, its arguments (the run's seed among them) and a key naming it, and hands them to
``run_jobs``, which runs them through joblib on the back-end its ``QueueArgs`` choose and returns
their results keyed and ordered as the jobs were listed, whatever order they finished in, so the
results do not depend on the back-end or the number of workers. Its Args inherit ``QueueArgs``:

- ``--backend loky`` (the default): ``--n-jobs`` local processes; ``--n-jobs 1`` runs the jobs
  in the script's own process. ``--backend threading``: ``--n-jobs`` threads.
- ``--backend dask``: the Dask scheduler at ``--scheduler`` (e.g. ``tcp://host:8786``), or
  without it a local cluster of ``--n-jobs`` worker processes.
- ``--backend ray``: the Ray cluster at ``--scheduler`` (``auto``: the running one), or without
  it a local Ray instance of ``--n-jobs`` CPUs.

On a cluster the workers import the benchmark modules of this folder (``common``, ``plots``,
``external``, the scripts, ...) as they are in this checkout: each Dask worker is sent every
``.py`` file of the folder (``Client.upload_file``), and a Ray job gets the folder as its
working directory. The results come back to the script's process, which writes them, so the
workers need no shared file system.

A local worker whose script is gone (killed) starts no further job and ends within a second,
also in the middle of a job (``guard_worker``).
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import os
import socket
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any, Callable, Hashable, Iterator, Sequence

from common import arg

BACKENDS = ("loky", "threading", "dask", "ray")
LOCAL = ("loky", "threading")
"""The back-ends whose workers are this machine's processes or threads."""
HERE = Path(__file__).resolve().parent


def cluster_only(scheduler: str, args: Any) -> None:
    """``--scheduler``'s check: an address is for the cluster back-ends only."""
    if scheduler and args.backend in LOCAL:
        raise ValueError(f"is the address of a Dask or Ray cluster: give it with --backend dask or ray, "
                         f"not {args.backend} (got {scheduler!r})")


@dataclasses.dataclass
class QueueArgs:
    """Where a sweep's runs go: ``--backend``, ``--scheduler``, ``--n-jobs``."""

    n_jobs: int = arg(2, "workers: local processes or threads, or the local Dask / Ray cluster's when no "
                         "--scheduler is given (a cluster at --scheduler uses all of its workers); 1 runs "
                         "in-process", low=1)
    backend: str = arg("loky", f"joblib back-end: {', '.join(BACKENDS)} (dask, ray: a cluster, see --scheduler)",
                       choices=BACKENDS)
    scheduler: str = arg("", "the Dask scheduler's address (tcp://host:8786) or the Ray cluster's (auto); "
                             "empty: start a local one", check=cluster_only)


@dataclasses.dataclass(frozen=True)
class Job:
    """One independent run: ``fn(*args)``, named ``key`` (unique in its queue) in the results and errors.

    The run's randomness must come from its arguments (its seed), never from the worker, so that
    it gives the same result wherever it runs."""

    key: Hashable
    fn: Callable
    args: tuple = ()


class JobError(RuntimeError):
    """A job raised: the message names the job (its key), the worker and the error, with the
    worker's traceback (on a cluster it is seen nowhere else)."""

    def __init__(self, key: Hashable, error: str):
        super().__init__(key, error)
        self.key = key

    def __str__(self) -> str:
        return f"run {self.key!r} failed {self.args[1]}"


def owner_alive(owner_pid: int | None) -> bool:
    """Whether the benchmark process that queued a run still runs: True in that process or in one
    of its local workers (joblib's loky workers are its children), or when not tracked (None:
    cluster workers)."""
    return owner_pid is None or owner_pid in (os.getpid(), os.getppid())


_GUARDED: set[int] = set()


def guard_worker(owner_pid: int | None, poll: float = 0.5) -> None:
    """The parent-alive guard: the first call of every job ``run_jobs`` queues.

    ``owner_pid`` is the benchmark's process (its ``os.getpid()`` where it queues the runs on local
    workers), None where it is not tracked (cluster workers). In a local worker process whose
    benchmark is gone, the worker ends at once (``os._exit``: nothing waits for its result) and the
    run never starts; otherwise the worker gets, once, a daemon thread that ends it within ``poll``
    seconds of the benchmark's end, in the middle of a run or waiting for the next. So a killed
    benchmark leaves no worker running its queue. In the benchmark's own process (``n_jobs=1``,
    threads) it does nothing.
    """
    if owner_pid is None or owner_pid == os.getpid():
        return
    if not owner_alive(owner_pid):
        os._exit(1)
    if owner_pid not in _GUARDED:
        _GUARDED.add(owner_pid)
        threading.Thread(target=_end_without, args=(owner_pid, poll), daemon=True, name="benchmark-guard").start()


def _end_without(owner_pid: int, poll: float) -> None:
    """End this worker process as soon as the benchmark ``owner_pid`` is gone."""
    while owner_alive(owner_pid):
        time.sleep(poll)
    os._exit(1)


def run_job(job: Job, owner_pid: int | None = None) -> tuple[Hashable, Any]:
    """``(job.key, job.fn(*job.args))`` on a worker, after ``guard_worker(owner_pid)``; a failure
    raises ``JobError`` naming the job."""
    guard_worker(owner_pid)
    try:
        return job.key, job.fn(*job.args)
    except Exception as exc:
        where = f"{socket.gethostname()}:{os.getpid()}"
        raise JobError(job.key, f"on {where}: {type(exc).__name__}: {exc}\n\n{traceback.format_exc()}") from exc


def benchmark_files() -> list[Path]:
    """The modules of the benchmarks folder, which the jobs' functions may import on a worker."""
    return sorted(HERE.glob("*.py"))


def upload_benchmarks(client: Any) -> None:
    """Make this checkout's benchmark modules importable on every worker of a Dask ``client``.

    Each file goes into the workers' folder on ``sys.path`` (not imported yet); a module of the same
    name that a long-lived worker imported for an earlier sweep is dropped from its ``sys.modules``,
    so the next job imports this checkout's."""
    names = [path.stem for path in benchmark_files()]
    for path in benchmark_files():
        client.upload_file(str(path), load=False)

    def forget(names: list[str]) -> None:  # runs on each worker (a nested function: sent by value)
        import importlib

        for name in names:
            sys.modules.pop(name, None)
        importlib.invalidate_caches()

    client.run(forget, names)


def _needs(module: str, backend: str, install: str) -> None:
    try:
        __import__(module)
    except ImportError:
        raise SystemExit(f"--backend {backend} needs {module}: pip install {install}") from None


@contextlib.contextmanager
def joblib_backend(backend: str, scheduler: str = "", n_jobs: int = 2) -> Iterator[None]:
    """joblib's back-end for the jobs, in effect inside the block: local processes or threads, or a
    Dask / Ray cluster (at ``scheduler``, or a local one of ``n_jobs`` workers), connected for the
    block's duration and sent the benchmark modules."""
    import joblib

    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend in LOCAL:
        with joblib.parallel_config(backend=backend, n_jobs=n_jobs):
            yield
    elif backend == "dask":
        _needs("dask.distributed", "dask", "'dask[distributed]' (the cluster extra)")
        from dask.distributed import Client

        with (Client(scheduler) if scheduler else
              Client(n_workers=n_jobs, threads_per_worker=1, dashboard_address=None)) as client:
            upload_benchmarks(client)
            with joblib.parallel_config(backend="dask", n_jobs=-1):
                yield
    else:
        _needs("ray", "ray", "'ray[default]'")
        import ray
        from ray.util.joblib import register_ray

        register_ray()
        where = {"address": scheduler} if scheduler else {"address": "local", "num_cpus": n_jobs}  # local: a new one
        ray.init(runtime_env={"working_dir": str(HERE)}, **where)
        try:
            with joblib.parallel_config(backend="ray", n_jobs=-1):
                yield
        finally:
            ray.shutdown()


def run_jobs(jobs: Sequence[Job], queue: QueueArgs, desc: str = "runs",
             on_done: Callable[[Hashable, Any], None] | None = None) -> dict[Hashable, Any]:
    """Run ``jobs`` on ``queue``'s back-end with a progress bar; ``{key: result}`` in the jobs' order.

    ``on_done(key, result)`` is called in this process as each job finishes (in the order they
    finish: e.g. to save a run at once). A job that raises stops the queue with its ``JobError``.
    """
    from joblib import Parallel, delayed
    from tqdm.auto import tqdm

    keys = [job.key for job in jobs]
    repeated = sorted(repr(k) for k, count in collections.Counter(keys).items() if count > 1)
    if repeated:
        raise ValueError(f"job keys must be unique, repeated: {', '.join(repeated)}")
    if not jobs:
        return {}
    owner = os.getpid() if queue.backend in LOCAL else None  # the guard tracks local workers only
    done: dict[Hashable, Any] = {}
    with joblib_backend(queue.backend, queue.scheduler, queue.n_jobs):
        calls = (delayed(run_job)(job, owner) for job in jobs)
        for key, result in tqdm(Parallel(return_as="generator_unordered")(calls), total=len(jobs), desc=desc):
            done[key] = result
            if on_done is not None:
                on_done(key, result)
    return {key: done[key] for key in keys}
