"""Any learner of this package as an Optuna sampler: ``AgentSampler``.

```python
import optuna
from agents.optuna import AgentSampler

def objective(trial):
    x = [trial.suggest_float("D1", -1, 1), trial.suggest_float("D2", -1, 1)]
    return (x[0] - 0.3) ** 2 + (x[1] - 0.6) ** 2     # J, minimised

sampler = AgentSampler("best", seed=0, search_space={"D1": optuna.distributions.FloatDistribution(-1, 1),
                                                     "D2": optuna.distributions.FloatDistribution(-1, 1)})
study = optuna.create_study(sampler=sampler, storage="sqlite:///arm.db", study_name="arm", load_if_exists=True)
study.optimize(objective, n_trials=12)
sampler.estimate(study)        # the learner's estimate, e.g. {"D1": 0.3, "D2": 0.6}
```

How it works, and why:

- **The learner is rebuilt from the storage.** The sampler keeps no state that the storage does
  not hold. Its learner is a function of the study's COMPLETE trials, fed in trial-number
  order the way ``agents.run`` drives it: for each trial the learner is asked a point
  (``ask()``) and, when the trial's parameters are exactly that point, told the trial's value
  (``tell(point, reward)``, reward = -value when minimising, +value when maximising; an
  infinite value is told as the largest finite float). A trial whose parameters are not the
  point the learner waits for (sampled by the fallback, enqueued by hand, or run by another
  worker from another state: see below) is not told: the learner's ask/tell contract takes
  back only the point it asked, so it keeps waiting for that point. In one process the learner
  is cached and only fed the trials completed since the last call; a fresh process (a resumed
  study, another worker, the command line's ``agents.study``) rebuilds it and gets, for the
  same seed, the same learner, random state included. So a study killed and resumed from its
  storage proposes the same points as one that ran without a stop, and a study run one trial
  at a time proposes exactly the points of ``agents.run(agents.make(learner, box, seed=seed),
  ...)`` on the same objective.
- **FAIL and PRUNED trials are skipped**: the learner does not see them, and the next trial is
  proposed at the point the learner still waits for, i.e. a failed trial is retried at the same
  point. An objective that can fail at a point for good should return a large cost there
  instead of raising (the environments return a divergence penalty). A trial killed with its
  process stays RUNNING; with a heartbeat (``optuna.storages.RDBStorage(url,
  heartbeat_interval=..., grace_period=...)``) Optuna fails it once it is stale, and it is then
  retried; until then it counts as running (below).
- **Trials running elsewhere** (other workers on the same storage, ``n_jobs`` threads) are
  hallucinated, so that the next point differs from theirs: on a copy of the learner, each
  RUNNING trial of a lower number than the one being sampled, in number order, is told the
  worst value the learner has been told so far (a constant liar, as Optuna's
  ``constant_liar`` treats running trials; 0 before any) if its parameters are the point the
  copy asks at its turn; one that has no parameters yet (being sampled in another worker) is
  taken to be getting that point. Running trials of higher numbers defer to this one by the
  same rule (so two workers sampling at once do not both step aside); if the copy then asks a
  point that a running trial already has, that point is hallucinated too and the copy asked
  again. Several workers therefore run distinct
  points, but the learner learns only from the trials whose points it asked from the COMPLETE
  data alone, one chain of trials: the other workers' trials are valid, distinct trials of
  the study that the learner does not use. Several workers make a study finish more trials;
  they do not make the learner need fewer. ``told(study)`` says which trials it was told.
- **The search space**: with ``search_space=`` (a dict name -> ``FloatDistribution``) the
  learner proposes every trial, the first included, and its box has the dict's order of
  coordinates. Without it, the space is inferred as Optuna's other model-based samplers do:
  the intersection of the COMPLETE trials' distributions (sorted by name), restricted to
  plain ``FloatDistribution``s (not log-scaled, no step, low < high); until a trial has
  completed, and for every other parameter (integers, categoricals, log-scaled floats), the
  values come from the fallback below, and the learner starts once the space is known. A
  ``search_space=`` entry of another kind is refused.
- **The fallback** (``sample_independent``): Optuna's ``RandomSampler`` seeded from
  (``seed``, the trial's number, the parameter's name), so that it too holds no state outside
  the storage and a resumed study draws the same values.
- **dtype**: the learner's box is float64 by default; ``dtype="float32"`` gives the box of
  the registered environments (the bounds are rounded inwards to float32), so that the
  learner proposes exactly the points it proposes on them.
- **The safety signal** of a trial (e.g. the environments' ``info["max_abs_e"]``) is stored as
  the trial's user attribute ``SAFETY_ATTR`` (``"safety"``), a dict name -> value
  (``trial.set_user_attr("safety", {"max_abs_e": 0.12})``, or ``agents.study tell --safety``),
  beside the value, where a learner with a limit on it can read it; the learners here do not.

Multi-objective studies are refused (the learners minimise one cost). Optuna's own command
line (``optuna ask``) takes only the samplers of ``optuna.samplers`` by class name, so it
cannot run this one: ``python -m agents.study`` is the command line for it.
"""

from __future__ import annotations

import copy
import threading
import zlib
from typing import Any, Callable

import numpy as np
from gymnasium import spaces

try:
    from optuna.distributions import BaseDistribution, FloatDistribution
    from optuna.samplers import BaseSampler, RandomSampler
    from optuna.search_space import intersection_search_space
    from optuna.study import Study, StudyDirection
    from optuna.trial import FrozenTrial, TrialState
except ImportError as exc:  # pragma: no cover - the bench extra installs it
    raise ImportError("agents.optuna needs Optuna: install the bench extra (pip install -e \".[bench]\") "
                      "or pip install optuna") from exc

from .base import Agent, check_int
from .registry import make, names

SAFETY_ATTR = "safety"
"""The user attribute holding a trial's safety signals, a dict name -> float."""
DTYPES = ("float32", "float64")
"""The dtypes of the learner's box."""
_LOCK = threading.RLock()  # one learner cache per sampler, shared by n_jobs threads


def unsupported(distribution) -> str | None:
    """Why a distribution cannot be a coordinate of a learner's box; None if it can (a plain
    ``FloatDistribution``: finite bounds, low < high, not log-scaled, no step)."""
    if not isinstance(distribution, FloatDistribution):
        return f"must be an optuna FloatDistribution (suggest_float), got {distribution!r:.100}"
    if distribution.log:
        return "must not be log-scaled (log=True): suggest the logarithm on a plain range instead"
    if distribution.step is not None:
        return f"must have no step (got step={distribution.step!r}): the learners propose any real point"
    low, high = distribution.low, distribution.high
    if not (np.isfinite(low) and np.isfinite(high)) or not low < high:
        return f"must have finite bounds with low < high, got [{distribution.low!r}, {distribution.high!r}]"
    return None


def check_search_space(search_space) -> dict[str, FloatDistribution]:
    """A non-empty dict name -> plain ``FloatDistribution``; ``ValueError`` naming the entry otherwise."""
    if not isinstance(search_space, dict) or not search_space:
        raise ValueError(f"search_space must be a non-empty dict of parameter name -> optuna FloatDistribution, "
                         f"got {search_space!r:.100}")
    for name, distribution in search_space.items():
        if not isinstance(name, str):
            raise ValueError(f"search_space's parameter names must be strings, got {name!r:.100}")
        why = unsupported(distribution)
        if why:
            raise ValueError(f"search_space[{name!r}] {why}")
    return dict(search_space)


def check_dtype(dtype) -> np.dtype:
    """``"float32"`` or ``"float64"`` (or those numpy types or dtypes)."""
    if isinstance(dtype, str) and dtype in DTYPES or isinstance(dtype, np.dtype) and dtype.name in DTYPES:
        return np.dtype(dtype)
    if isinstance(dtype, type) and dtype in (np.float32, np.float64):
        return np.dtype(dtype)
    raise ValueError(f"dtype must be one of {', '.join(DTYPES)}, got {dtype!r:.100}")


def search_box(search_space: dict[str, FloatDistribution], dtype="float64") -> spaces.Box:
    """The learner's action space: one coordinate per parameter, in the dict's order.

    With float32 the bounds are rounded inwards (every float32 point of the box lies in the
    distributions' ranges)."""
    dtype = check_dtype(dtype)
    low = np.array([d.low for d in search_space.values()], dtype=np.float64)
    high = np.array([d.high for d in search_space.values()], dtype=np.float64)
    if dtype == np.float32:
        lo, hi = low.astype(np.float32), high.astype(np.float32)
        lo = np.where(lo < low, np.nextafter(lo, np.float32(np.inf)), lo)
        hi = np.where(hi > high, np.nextafter(hi, np.float32(-np.inf)), hi)
        if np.any(lo >= hi):
            raise ValueError(f"search_space is narrower than float32 resolves: {dict(zip(search_space, lo))}; "
                             "use dtype='float64'")
        low, high = lo, hi
    return spaces.Box(low, high, dtype=dtype)


def check_learner(learner) -> str | Callable[..., Agent]:
    """A registered learner's name (``agents.names()``) or a factory ``(action_space, seed=...,
    **kwargs) -> Agent`` (a learner class included)."""
    if isinstance(learner, str):
        if learner.lower() not in names():
            raise ValueError(f"learner must be a registered learner, one of {', '.join(names())}, or a factory "
                             f"(action_space, seed=..., **kwargs) -> Agent; got {learner!r:.100}")
    elif not callable(learner):
        raise ValueError(f"learner must be a registered learner's name or a factory (action_space, seed=..., "
                         f"**kwargs) -> Agent; got {learner!r:.100}")
    return learner


class _Chain:
    """A learner fed trials in order: told a trial exactly when its point is the one it asked."""

    def __init__(self, learner: Agent):
        self.learner = learner
        self.fed: list[int] = []  # numbers of the COMPLETE trials fed, told or not
        self.told: list[int] = []  # the ones it was told
        self.worst: float | None = None  # the lowest reward told: the liar for running trials
        self.pending: np.ndarray | None = None  # the point asked and not yet told (the box's dtype)

    def next_point(self) -> np.ndarray:
        if self.pending is None:
            self.pending = self.learner.ask()
        return self.pending

    def feed(self, x: np.ndarray, reward: float) -> bool:
        """Tell (x, reward) if x is the point the learner waits for; whether it was told."""
        asked = self.next_point()
        if not np.array_equal(x, asked.astype(np.float64)):
            return False
        self.learner.tell(asked, reward)
        self.pending = None
        return True


def _point(trial: FrozenTrial, names_: list[str]) -> np.ndarray | None:
    """The trial's parameters in the box's order (float64), None unless it has them all."""
    if not all(name in trial.params for name in names_):
        return None
    return np.array([trial.params[name] for name in names_], dtype=np.float64)


class AgentSampler(BaseSampler):
    """An Optuna sampler whose points are proposed by one of this package's learners.

    Args:
        learner: a registered learner's name (``"best"``, ``"gpucb"``, ``"mes"``, ...: see
            ``agents.names()``) or a factory ``(action_space, seed=..., **kwargs) -> Agent`` such
            as a learner class. Learners that read more than the rewards (``info_keys``, the
            model-based ones) are refused: a study gives them the values only.
        seed: the learner's seed, an integer >= 0 (None is refused: the learner is rebuilt from
            the storage, which needs a seeded learner); it also seeds the fallback.
        search_space: None (default: inferred from the COMPLETE trials, the first trials then
            come from the fallback) or a dict parameter name -> plain ``FloatDistribution``
            (the learner proposes every trial; the dict's order is the box's).
        dtype: ``"float64"`` (default) or ``"float32"``, the box's dtype (see the module).
        **learner_kwargs: passed to the learner (e.g. ``kappa=2.0`` for ``"best"``).

    Unlike the learners, whose checks run at their first ``ask``, the sampler checks its
    arguments when it is made (the learner's too, when ``search_space`` is given), so that a
    bad argument fails before a study starts. Learned state: ``chain_``, the cached learner
    (rebuilt from the storage whenever needed).
    """

    def __init__(self, learner: str | Callable[..., Agent] = "best", seed: int = 0,
                 search_space: dict[str, FloatDistribution] | None = None, dtype="float64", **learner_kwargs):
        self.learner = check_learner(learner)
        if seed is None:
            raise ValueError("seed must be an integer >= 0, got None: the sampler rebuilds its learner from the "
                             "storage, which needs a seeded learner")
        self.seed = check_int("seed", seed, 0)
        self.search_space = None if search_space is None else check_search_space(search_space)
        self.dtype = check_dtype(dtype).name
        self.learner_kwargs = learner_kwargs
        self.chain_: _Chain | None = None
        self._chain_key: tuple | None = None
        if self.search_space is not None:
            self._new_learner(self.search_space).close()

    def __repr__(self) -> str:
        return f"AgentSampler(learner={self.learner!r}, seed={self.seed!r})"

    __str__ = __repr__

    def __getstate__(self) -> dict:  # the cached learner is rebuilt, not pickled
        return {**self.__dict__, "chain_": None, "_chain_key": None}

    # -- the learner --------------------------------------------------------------------------
    def _new_learner(self, search_space: dict[str, FloatDistribution]) -> Agent:
        box = search_box(search_space, self.dtype)
        if isinstance(self.learner, str):
            learner = make(self.learner, box, seed=self.seed, **self.learner_kwargs)
        else:
            learner = self.learner(box, seed=self.seed, **self.learner_kwargs)
            if not isinstance(learner, Agent):
                raise ValueError(f"learner must return an agents.Agent, got {type(learner).__name__}")
        if learner.info_keys:
            raise ValueError(f"learner {type(learner).__name__} reads info{list(learner.info_keys)} besides the "
                             "rewards: a study gives it the objective values only")
        learner.estimate  # noqa: B018  (sets the learner up: its own argument checks run here)
        return learner

    def _reward(self, study: Study, value: float) -> float:
        sign = -1.0 if study.direction == StudyDirection.MINIMIZE else 1.0
        top = np.finfo(np.float64).max
        return float(np.clip(sign * value, -top, top))

    def _feed(self, chain: _Chain, study: Study, trials: list[FrozenTrial], names_: list[str]) -> None:
        for trial in trials:
            reward = self._reward(study, trial.value)
            if chain.feed(_point(trial, names_), reward):
                chain.told.append(trial.number)
                chain.worst = reward if chain.worst is None else min(chain.worst, reward)
            chain.fed.append(trial.number)

    def _complete_chain(self, study: Study, search_space: dict, trials: list[FrozenTrial]
                        ) -> tuple[_Chain, list[FrozenTrial]]:
        """The learner fed the COMPLETE ones of ``trials`` (the cached one when it is a prefix)."""
        names_ = list(search_space)
        complete = sorted((t for t in trials if t.state == TrialState.COMPLETE and _point(t, names_) is not None),
                          key=lambda t: t.number)
        key = (id(study._storage), study._study_id, tuple((n, d.low, d.high) for n, d in search_space.items()))
        chain = self.chain_
        if chain is None or self._chain_key != key or [t.number for t in complete[:len(chain.fed)]] != chain.fed:
            if chain is not None:
                chain.learner.close()
            chain = _Chain(self._new_learner(search_space))
            self.chain_, self._chain_key = chain, key
        self._feed(chain, study, complete[len(chain.fed):], names_)
        return chain, complete

    def _beside(self, chain: _Chain, study: Study, search_space: dict, complete: list[FrozenTrial],
                running: list[FrozenTrial], number: int) -> np.ndarray:
        """The point of trial ``number`` given the running trials, hallucinated on a copy of the learner.

        The running trials of lower numbers take their points first (one without parameters
        yet, being sampled in another worker, is taken to get the point asked at its turn);
        those of higher numbers defer to this one by the same rule, and only their points, if
        they have them, are avoided."""
        names_ = list(search_space)
        try:
            spec = copy.deepcopy(chain)
        except TypeError:  # a learner that cannot be copied (SB3's training thread): rebuild one
            spec = _Chain(self._new_learner(search_space))
            self._feed(spec, study, complete, names_)
        liar = 0.0 if spec.worst is None else spec.worst
        taken = []
        for trial in running:
            x = _point(trial, names_)
            if trial.number > number:
                if x is not None:
                    taken.append(x)
                continue
            if x is None:  # its parameters are being sampled: it gets the point asked at its turn
                x = spec.next_point().astype(np.float64)
            else:
                taken.append(x)
            spec.feed(x, liar)
        point = spec.next_point()
        for _ in range(len(taken)):
            if not any(np.array_equal(point.astype(np.float64), x) for x in taken):
                break
            spec.feed(point.astype(np.float64), liar)
            point = spec.next_point()
        spec.learner.close()
        return point

    # -- Optuna's sampler interface -----------------------------------------------------------
    def infer_relative_search_space(self, study: Study, trial: FrozenTrial | None) -> dict[str, BaseDistribution]:
        if len(study.directions) > 1:
            raise ValueError(f"AgentSampler minimises one objective; this study has {len(study.directions)} "
                             "directions (multi-objective studies are not supported)")
        if self.search_space is not None:
            return dict(self.search_space)
        space = intersection_search_space(study.get_trials(deepcopy=False))
        return {name: d for name, d in space.items() if unsupported(d) is None}

    def sample_relative(self, study: Study, trial: FrozenTrial, search_space: dict[str, BaseDistribution]
                        ) -> dict[str, Any]:
        if not search_space:
            return {}
        with _LOCK:  # one read of the storage: a trial completing meanwhile is either complete or running here
            trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING))
            chain, complete = self._complete_chain(study, search_space, trials)
            running = sorted((t for t in trials if t.state == TrialState.RUNNING and t.number != trial.number),
                             key=lambda t: t.number)
            point = (self._beside(chain, study, search_space, complete, running, trial.number) if running
                     else chain.next_point())
        return {name: float(v) for name, v in zip(search_space, point)}

    def sample_independent(self, study: Study, trial: FrozenTrial, param_name: str,
                           param_distribution: BaseDistribution) -> Any:
        seed = np.random.SeedSequence([self.seed, trial.number, zlib.crc32(param_name.encode())]).generate_state(1)[0]
        return RandomSampler(seed=int(seed)).sample_independent(study, trial, param_name, param_distribution)

    # -- what the learner knows ---------------------------------------------------------------
    def estimate(self, study: Study) -> dict[str, float] | None:
        """The learner's estimate given the study's COMPLETE trials (name -> value); None while
        the search space is not known."""
        space = self.infer_relative_search_space(study, None)
        if not space:
            return None
        with _LOCK:
            estimate = self._complete_chain(study, space, study.get_trials(deepcopy=False))[0].learner.estimate
        return {name: float(v) for name, v in zip(space, estimate)}

    def told(self, study: Study) -> list[int]:
        """The numbers of the COMPLETE trials the learner was told (the others it skipped)."""
        space = self.infer_relative_search_space(study, None)
        if not space:
            return []
        with _LOCK:
            return list(self._complete_chain(study, space, study.get_trials(deepcopy=False))[0].told)
