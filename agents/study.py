"""A study for a plant outside Python: propose an estimate, run the trial elsewhere, report J.

```bash
python -m agents.study ask --storage sqlite:///arm.db --study arm --learner best --low -1 -1 --high 1 1
# {"study": "arm", "trial": 0, "params": {"x0": 0.0, "x1": 0.0}, "reissued": false}
python -m agents.study tell --storage sqlite:///arm.db --study arm --trial 0 --value 1.252 --safety max_abs_e=0.12
python -m agents.study status --storage sqlite:///arm.db --study arm
```

Every command prints one line of JSON. The study lives in Optuna's storage only (any database
URL Optuna takes: SQLite for one lab machine, PostgreSQL or MySQL for several), with its
sampler ``agents.optuna.AgentSampler``: nothing else is written, and each command rebuilds the
learner from the storage, so a crash of this process (or of the machine) loses nothing that
was told.

- ``ask`` proposes the next trial. The first ``ask`` makes the study: ``--low``/``--high`` the
  box (``--names`` the parameters' names, default ``x0``, ``x1``, ...), ``--learner`` (default
  ``best``), ``--seed`` (default 0), ``--learner-kwargs`` (JSON), ``--dtype``, ``--maximize``;
  they are kept in the study (its user attribute ``agent_study``), so later calls need only
  ``--storage`` and ``--study`` (an option given again must be what the study was made with).
  **A trial asked and never told stays RUNNING** (the lab crashed between ``ask`` and
  ``tell``): the next ``ask`` gives that same trial back (``"reissued": true``, same number,
  same parameters) instead of a new one, so a lab that runs one trial at a time just asks
  again. With ``--concurrent`` (several rigs at once) ``ask`` always starts a new trial, at a
  point distinct from the running ones (the sampler hallucinates them: see
  ``agents.optuna``); a rig that will never report its trial gives it up with ``tell --fail``.
- ``tell --trial N --value J`` completes trial N (it may be told any time after its ``ask``,
  after a crash too), with its safety signals as ``--safety NAME=VALUE`` (repeatable), kept as
  the trial's user attribute ``safety``. Telling a COMPLETE trial the same value again is a
  no-op (a ``tell`` retried after a crash); another value is refused. ``tell --trial N --fail``
  marks it FAIL (its ``--safety`` signals kept too): the learner does not see it and proposes
  its point again.
- ``status`` prints the trials' counts, the best trial, and the learner's current estimate.

Optuna's own ``optuna ask``/``optuna tell`` commands take only the samplers of
``optuna.samplers`` by class name, so they cannot run ``AgentSampler``; the study this script
makes is an ordinary Optuna study otherwise (``optuna-dashboard``, ``optuna.load_study``).
"""

from __future__ import annotations

if __name__ == "__main__" and not __package__:  # run as a file, agents/optuna.py would shadow Optuna
    raise SystemExit("run it as a module: python -m agents.study ...")

import argparse
import json
import math
import sys

import optuna
from optuna.distributions import FloatDistribution
from optuna.trial import TrialState

from .base import check_int
from .optuna import DTYPES, SAFETY_ATTR, AgentSampler, check_learner, check_search_space

CONFIG_ATTR = "agent_study"
"""The study's user attribute holding what ``ask`` made it with (learner, seed, box, ...)."""
DEFAULTS = {"learner": "best", "seed": 0, "dtype": "float64", "learner_kwargs": {}}


class StudyError(ValueError):
    """A command that cannot be carried out; the message names the option at fault."""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m agents.study", description=__doc__.split("\n\n")[0])
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--storage", required=True, help="Optuna's storage: a database URL, e.g. sqlite:///arm.db")
    common.add_argument("--study", required=True, help="the study's name")
    sub = p.add_subparsers(dest="command", required=True)
    ask = sub.add_parser("ask", parents=[common], help="propose the next trial (or give back the one not told)")
    ask.add_argument("--learner", help=f"a registered learner (default {DEFAULTS['learner']})")
    ask.add_argument("--seed", type=int, help="the learner's seed (default 0)")
    ask.add_argument("--low", type=float, nargs="+", help="the box's lower bounds, one per parameter")
    ask.add_argument("--high", type=float, nargs="+", help="the box's upper bounds")
    ask.add_argument("--names", nargs="+", help="the parameters' names (default x0, x1, ...)")
    ask.add_argument("--dtype", choices=DTYPES, help="the learner's box dtype (default float64)")
    ask.add_argument("--learner-kwargs", help='the learner\'s arguments as JSON, e.g. \'{"kappa": 2.0}\'')
    ask.add_argument("--maximize", action="store_true", help="the value is maximised (default: minimised, a cost J)")
    ask.add_argument("--concurrent", action="store_true",
                     help="start a new trial even while others run (several rigs), never give one back")
    tell = sub.add_parser("tell", parents=[common], help="report a trial's value (and safety signals)")
    tell.add_argument("--trial", type=int, required=True, help="the trial's number, as ask printed it")
    result = tell.add_mutually_exclusive_group(required=True)
    result.add_argument("--value", type=float, help="the trial's value (J)")
    result.add_argument("--fail", action="store_true", help="the trial could not be run: mark it FAIL")
    tell.add_argument("--safety", action="append", default=[], metavar="NAME=VALUE",
                      help="a safety signal of the trial, e.g. max_abs_e=0.12 (repeatable)")
    sub.add_parser("status", parents=[common], help="the trials, the best one and the learner's estimate")
    return p


def check_storage(url: str) -> str:
    if not isinstance(url, str) or "://" not in url:
        raise StudyError(f"--storage must be a database URL such as sqlite:///arm.db, got {url!r}")
    return url


def _config(args, stored: dict | None) -> dict:
    """What the study is (to be) made with: the stored config, checked against the options given."""
    given = {"learner": args.learner, "seed": args.seed, "dtype": args.dtype, "low": args.low, "high": args.high,
             "names": args.names}
    if args.learner_kwargs is not None:
        try:
            given["learner_kwargs"] = json.loads(args.learner_kwargs)
        except json.JSONDecodeError as exc:
            raise StudyError(f"--learner-kwargs must be a JSON object, got {args.learner_kwargs!r}: {exc}") from None
        if not isinstance(given["learner_kwargs"], dict):
            raise StudyError(f"--learner-kwargs must be a JSON object, got {args.learner_kwargs!r}")
    if stored is not None:
        for key, value in given.items():
            if value is not None and value != stored[key]:
                raise StudyError(f"--{key.replace('_', '-')}: the study {args.study!r} was made with "
                                 f"{stored[key]!r}, got {value!r}")
        return stored
    if args.low is None or args.high is None:
        raise StudyError(f"the study {args.study!r} does not exist yet: --low and --high (its box) make it")
    if len(args.low) != len(args.high):
        raise StudyError(f"--low and --high must have one bound per parameter, "
                         f"got {len(args.low)} and {len(args.high)}")
    names = args.names or [f"x{i}" for i in range(len(args.low))]
    if len(names) != len(args.low) or len(set(names)) != len(names):
        raise StudyError(f"--names must be {len(args.low)} distinct names, got {names}")
    for i, (lo, hi) in enumerate(zip(args.low, args.high)):
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise StudyError(f"--low and --high must be finite with low < high, got [{lo}, {hi}] for {names[i]}")
    config = {**DEFAULTS, **{k: v for k, v in given.items() if v is not None}, "names": names}
    check_learner(config["learner"])
    check_int("--seed", config["seed"], 0)
    return config


def search_space(config: dict) -> dict[str, FloatDistribution]:
    return check_search_space({n: FloatDistribution(lo, hi) for n, lo, hi in
                               zip(config["names"], config["low"], config["high"])})


def sampler_of(config: dict) -> AgentSampler:
    try:
        return AgentSampler(config["learner"], seed=config["seed"], search_space=search_space(config),
                            dtype=config["dtype"], **config["learner_kwargs"])
    except TypeError as exc:  # an argument the learner does not take
        raise StudyError(f"--learner-kwargs: {exc}") from None


def open_study(storage: str, study_name: str) -> tuple[optuna.Study, AgentSampler]:
    """An existing study made by this script, with its sampler (e.g. to read it from Python)."""
    try:
        study = optuna.load_study(study_name=study_name, storage=check_storage(storage))
    except KeyError:
        raise StudyError(f"--study: there is no study {study_name!r} in {storage}") from None
    config = study.user_attrs.get(CONFIG_ATTR)
    if config is None:
        raise StudyError(f"--study: {study_name!r} was not made by agents.study (no {CONFIG_ATTR!r} attribute)")
    sampler = sampler_of(config)
    return optuna.load_study(study_name=study_name, storage=storage, sampler=sampler), sampler


def _trial(study: optuna.Study, number: int):
    for trial in study.get_trials(deepcopy=False):
        if trial.number == number:
            return trial
    raise StudyError(f"--trial: the study {study.study_name!r} has no trial {number}")


def ask(args) -> dict:
    storage = check_storage(args.storage)
    names = optuna.get_all_study_names(storage)
    stored = None
    if args.study in names:
        stored = optuna.load_study(study_name=args.study, storage=storage).user_attrs.get(CONFIG_ATTR)
        if stored is None:
            raise StudyError(f"--study: {args.study!r} was not made by agents.study (no {CONFIG_ATTR!r} attribute)")
    config = _config(args, stored)
    sampler = sampler_of(config)
    study = optuna.create_study(study_name=args.study, storage=storage, sampler=sampler, load_if_exists=True,
                                direction="maximize" if args.maximize else "minimize")
    if stored is None:
        study.set_user_attr(CONFIG_ATTR, config)
    elif args.maximize and study.direction != optuna.study.StudyDirection.MAXIMIZE:
        raise StudyError(f"--maximize: the study {args.study!r} minimises its value")
    running = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
    space = search_space(config)
    if running and not args.concurrent:  # the trial asked and not told, given back (its missing params sampled)
        trial = optuna.trial.Trial(study, min(running, key=lambda t: t.number)._trial_id)
        params = {name: trial.suggest_float(name, d.low, d.high) for name, d in space.items()}
    else:
        trial = study.ask(fixed_distributions=space)
        params = {name: trial.params[name] for name in space}
    return {"study": args.study, "trial": trial.number, "params": params,
            "reissued": bool(running and not args.concurrent)}


def _safety(pairs: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not sep or not name or name in out or not math.isfinite(number):
            raise StudyError(f"--safety must be NAME=VALUE with a new name and a finite number, got {pair!r}")
        out[name] = number
    return out


def tell(args) -> dict:
    study, _ = open_study(args.storage, args.study)
    trial = _trial(study, args.trial)
    safety = _safety(args.safety)
    if args.value is not None and not math.isfinite(args.value):
        raise StudyError(f"--value must be a finite number, got {args.value}")
    if trial.state == TrialState.COMPLETE and not args.fail:
        told = trial.user_attrs.get(SAFETY_ATTR, {})
        if trial.value == args.value and all(told.get(k) == v for k, v in safety.items()):
            return {"study": args.study, "trial": args.trial, "state": "COMPLETE", "value": trial.value,
                    "already": True}
        raise StudyError(f"--trial: trial {args.trial} is already COMPLETE with value {trial.value}, got {args.value}")
    if trial.state != TrialState.RUNNING:
        raise StudyError(f"--trial: trial {args.trial} is {trial.state.name}: only a RUNNING trial can be told")
    if safety:  # before the state: a crash in between leaves a RUNNING trial, told again later
        optuna.trial.Trial(study, trial._trial_id).set_user_attr(SAFETY_ATTR, safety)
    if args.fail:
        study.tell(args.trial, state=TrialState.FAIL)
        return {"study": args.study, "trial": args.trial, "state": "FAIL"}
    study.tell(args.trial, args.value)
    return {"study": args.study, "trial": args.trial, "state": "COMPLETE", "value": args.value, "already": False}


def status(args) -> dict:
    study, sampler = open_study(args.storage, args.study)
    trials = study.get_trials(deepcopy=False)
    count = {state.name.lower(): sum(t.state == state for t in trials) for state in TrialState}
    out = {"study": args.study, "direction": study.direction.name.lower(),
           "learner": study.user_attrs[CONFIG_ATTR]["learner"], "trials": count,
           "running": [t.number for t in trials if t.state == TrialState.RUNNING], "best": None,
           "estimate": sampler.estimate(study), "told": len(sampler.told(study))}
    if count["complete"]:
        best = study.best_trial
        out["best"] = {"trial": best.number, "value": best.value, "params": best.params,
                       "safety": best.user_attrs.get(SAFETY_ATTR, {})}
    return out


COMMANDS = {"ask": ask, "tell": tell, "status": status}


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        out = COMMANDS[args.command](args)
    except ValueError as exc:  # StudyError and the sampler's and learners' argument checks
        p.exit(2, f"{p.prog} {args.command}: error: {exc}\n")
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
