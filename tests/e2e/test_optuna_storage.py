"""A study sampled by ``AgentSampler`` in Optuna's storage, across processes: killed with SIGKILL
mid-trial and resumed in another process, it gives the trials of an uninterrupted one; two
worker processes on one storage (SQLite, or Optuna's journal file) finish the trials asked,
at valid points, distinct for any two trials that ran at once, without an error."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import optuna
import pytest
from optuna.trial import TrialState

ROOT = Path(__file__).resolve().parents[2]
WORKER = Path(__file__).with_name("optuna_worker.py")
NAMES = ("x0", "x1")
N, K = 12, 5


def worker(storage: str, n_trials: int, *extra: str, cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, str(WORKER), storage, "s", str(n_trials), *extra], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc: subprocess.Popen) -> str:
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    return out


def load(storage):
    return optuna.load_study(study_name="s", storage=storage)


def table(study, states=(TrialState.COMPLETE,)) -> np.ndarray:
    """(params..., value) of the trials in those states, in trial order."""
    return np.array([[*(t.params[n] for n in NAMES), t.value if t.value is not None else np.nan]
                     for t in study.get_trials(states=states)])


def test_a_study_killed_mid_trial_and_resumed_gives_the_trials_of_an_uninterrupted_one(tmp_path):
    whole = f"sqlite:///{tmp_path / 'whole.db'}"
    finish(worker(whole, N, cwd=tmp_path))

    crashed = f"sqlite:///{tmp_path / 'crashed.db'}"
    proc = worker(crashed, N, "--block-at", str(K), cwd=tmp_path)
    ready, _, _ = select.select([proc.stdout], [], [], 300)
    assert ready and proc.stdout.readline().strip() == f"blocked {K}", proc.stderr.read()[-3000:]
    proc.send_signal(signal.SIGKILL)  # trials 0..K-1 complete, trial K left RUNNING
    proc.wait(timeout=60)
    assert [t.state for t in load(crashed).trials] == [TrialState.COMPLETE] * K + [TrialState.RUNNING]
    time.sleep(3)  # past the heartbeat's grace period: the resumed study fails trial K first
    finish(worker(crashed, N - K, cwd=tmp_path))

    resumed, uninterrupted = load(crashed), load(whole)
    states = [t.state for t in resumed.trials]
    assert states == [TrialState.COMPLETE] * K + [TrialState.FAIL] + [TrialState.COMPLETE] * (N - K)
    assert resumed.trials[K].params == resumed.trials[K + 1].params  # the killed trial's point, retried
    np.testing.assert_array_equal(table(resumed), table(uninterrupted))  # every param and value


@pytest.mark.parametrize("kind", ["sqlite", "journal"])
def test_two_workers_on_one_storage_finish_distinct_valid_trials(kind, tmp_path):
    storage = f"sqlite:///{tmp_path / 's.db'}" if kind == "sqlite" else f"journal:{tmp_path / 's.log'}"
    if kind == "sqlite":  # made before the workers start, so that they do not race to make its tables
        optuna.create_study(study_name="s", storage=storage)
    workers = [worker(storage, N // 2, "--delay", "1.0", cwd=tmp_path) for _ in range(2)]
    outs = [finish(w) for w in workers]
    if kind == "journal":
        from optuna.storages.journal import JournalFileBackend, JournalStorage

        study = load(JournalStorage(JournalFileBackend(str(tmp_path / "s.log"))))
    else:
        study = load(storage)
    trials = study.trials
    assert [t.state for t in trials] == [TrialState.COMPLETE] * N
    assert all(-1.0 <= v <= 1.0 for t in trials for v in t.params.values())
    # Two trials that ran at once are at distinct points (the learner may repeat a point it was
    # told the value of, as it does on its own).
    together = [(a, b) for a in trials for b in trials if a.number < b.number
                and a.user_attrs["entered"] < b.user_attrs["left"] and b.user_attrs["entered"] < a.user_attrs["left"]]
    assert len(together) >= N // 2, "the workers hardly overlapped: the test shows nothing"
    clashes = [(a.number, b.number) for a, b in together if a.params == b.params]
    assert not clashes, clashes
    print(kind, len(together), "pairs ran together;", *outs)
