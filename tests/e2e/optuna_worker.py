"""A worker process of an Optuna study sampled by ``AgentSampler("best")`` on a synthetic bowl.

    python optuna_worker.py STORAGE STUDY N_TRIALS [--block-at K] [--delay S]

STORAGE is a database URL (``sqlite:///x.db``, opened with a 1 s heartbeat and a 2 s grace
period, so that a trial left RUNNING by a killed worker is failed once stale) or
``journal:PATH`` (Optuna's journal file). ``--block-at K`` prints ``blocked K`` when trial K
starts and then hangs (for a kill mid-trial); ``--delay S`` makes each trial take S seconds
(so that two workers overlap); each trial records when its objective ran (user attributes
``entered``, ``left``).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import optuna
from optuna.distributions import FloatDistribution

from agents.optuna import AgentSampler

CENTRE = np.array([0.3, -0.2])
SPACE = {"x0": FloatDistribution(-1.0, 1.0), "x1": FloatDistribution(-1.0, 1.0)}


def storage(spec: str):
    if spec.startswith("journal:"):
        from optuna.storages.journal import JournalFileBackend, JournalStorage

        return JournalStorage(JournalFileBackend(spec[len("journal:"):]))
    return optuna.storages.RDBStorage(spec, heartbeat_interval=1, grace_period=2)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("storage")
    p.add_argument("study")
    p.add_argument("n_trials", type=int)
    p.add_argument("--block-at", type=int)
    p.add_argument("--delay", type=float, default=0.0)
    args = p.parse_args()
    optuna.logging.set_verbosity(optuna.logging.WARNING)

    def objective(trial):
        x = np.array([trial.suggest_float(name, d.low, d.high) for name, d in SPACE.items()])
        if trial.number == args.block_at:
            print(f"blocked {trial.number}", flush=True)
            time.sleep(600)
        trial.set_user_attr("entered", time.time())  # when its point was in use: from here
        time.sleep(args.delay)
        trial.set_user_attr("left", time.time())  # to here
        return float(np.sum((x - CENTRE) ** 2))

    sampler = AgentSampler("best", seed=0, search_space=SPACE, dtype="float32")
    study = optuna.create_study(study_name=args.study, storage=storage(args.storage), sampler=sampler,
                                load_if_exists=True)
    study.optimize(objective, n_trials=args.n_trials)
    print(f"done; the learner was told {len(sampler.told(study))} trials", flush=True)


if __name__ == "__main__":
    sys.exit(main())
