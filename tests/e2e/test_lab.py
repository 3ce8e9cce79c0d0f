"""The lab's recipe end to end: ``python -m agents.study`` commands as separate processes, the
plant's J computed elsewhere (here, by the test), the study in SQLite. A lab process killed
between ``ask`` and ``tell``, and an ``ask`` killed in flight, leave the study where the next
``ask`` picks it up: the trials are those of ``agents.run`` on the same cost."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import optuna

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bandits import FunctionBandit, quadratic  # noqa: E402

import agents  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
BOWL = quadratic((0.3, -0.2))
N = 5


def study(tmp_path: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "agents.study", *args, "--storage", f"sqlite:///{tmp_path / 'arm.db'}",
            "--study", "arm"]


def call(tmp_path: Path, *args: str) -> dict:
    done = subprocess.run(study(tmp_path, *args), cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


def test_a_lab_that_crashes_between_ask_and_tell_and_during_ask_resumes_where_it_was(tmp_path):
    box = ["--learner", "best", "--low", "-1", "-1", "--high", "1", "1", "--dtype", "float32"]
    # a lab process that asks, then dies before it can tell (SIGKILL, the whole process group)
    lab = subprocess.Popen(["bash", "-c", f"{' '.join(study(tmp_path, 'ask', *box))} > asked.json; sleep 600"],
                           cwd=tmp_path, env=ENV, start_new_session=True)
    asked, deadline = tmp_path / "asked.json", time.monotonic() + 120
    while not (asked.exists() and asked.read_text().strip()):
        assert time.monotonic() < deadline and lab.poll() is None, "the lab's ask did not print"
        time.sleep(0.2)
    os.killpg(lab.pid, signal.SIGKILL)
    lab.wait(timeout=60)
    lost = json.loads(asked.read_text())
    again = call(tmp_path, "ask")
    assert again["reissued"] and (again["trial"], again["params"]) == (lost["trial"], lost["params"])

    # an ask killed in flight, whenever it is (before the trial exists, before or after its params)
    flight = subprocess.Popen(study(tmp_path, "ask", "--concurrent"), cwd=tmp_path, env=ENV,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(3.0)
    flight.send_signal(signal.SIGKILL)
    flight.wait(timeout=60)

    trial = again
    for _ in range(N):
        x = np.array(list(trial["params"].values()))
        call(tmp_path, "tell", "--trial", str(trial["trial"]), "--value", repr(BOWL(x)),
             "--safety", f"max_abs_e={float(np.abs(x).max())!r}")
        status = call(tmp_path, "status")
        if status["trials"]["complete"] == N:
            break
        trial = call(tmp_path, "ask")  # gives back the killed ask's trial, if it made one

    env = FunctionBandit(BOWL, 2)
    history = agents.run(agents.make("best", env.action_space, seed=0), env, N, seed=0)
    arm = optuna.load_study(study_name="arm", storage=f"sqlite:///{tmp_path / 'arm.db'}")
    complete = [t for t in arm.trials if t.state == optuna.trial.TrialState.COMPLETE]
    np.testing.assert_array_equal([list(t.params.values()) for t in complete], history.actions)
    assert [t.user_attrs["safety"]["max_abs_e"] for t in complete] == [max(map(abs, t.params.values()))
                                                                       for t in complete]
    assert status["running"] == [] and status["told"] == N
    np.testing.assert_array_equal(list(status["estimate"].values()), history.estimates[-1])
