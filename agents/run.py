"""The loop that drives any learner on any Box-action Gymnasium environment."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .base import Agent, check_int, check_seed

MAX_TRIALS = 10**6
"""The most trials one ``run`` takes (its arrays are allocated up front)."""


@dataclass
class History:
    """One learning run: row k is trial k.

    Attributes:
        actions: (n, d) estimates tried. costs: (n,) J = -reward. estimates: (n, d) the
        learner's estimate after trial k. times: (n,) wall time of trial k including the
        learner's ask/tell, s. infos: the environment's info dicts (None unless kept).
    """

    actions: np.ndarray
    costs: np.ndarray
    estimates: np.ndarray
    times: np.ndarray
    infos: list | None = None


def run(agent: Agent, env, n_trials: int, seed: int | None = None, keep_infos: bool = False,
        progress: bool = False, on_trial: Callable[[int, Agent], None] | None = None) -> History:
    """Drive ``ask -> env.step -> tell`` for ``n_trials`` one-step episodes.

    Args:
        agent: any learner with ``ask``, ``tell`` and ``estimate``. A learner whose ``info_keys``
            is not empty (a model-based one) also gets ``observe({key: info[key] for key in
            info_keys})`` after each step, before ``tell``; the others see the rewards only.
        env: a Gymnasium environment with a Box action space (one learning iteration per step;
            multi-step episodes are reset whenever they end).
        n_trials: number of trials (env steps), an integer in [1, ``MAX_TRIALS``].
        seed: passed to the first ``env.reset``: None or an integer >= 0.
        keep_infos: keep each step's ``info`` dict in the history.
        progress: show a tqdm progress bar (needs tqdm).
        on_trial: called as ``on_trial(k, agent)`` after trial k (1-based) has been told, e.g. to
            record ``agent.credible_region()`` on the way; not counted in ``times``.
    """
    n_trials = check_int("n_trials", n_trials, 1, MAX_TRIALS)
    seed = check_seed(seed)
    d = int(np.prod(env.action_space.shape))
    actions, costs = np.empty((n_trials, d)), np.empty(n_trials)
    estimates, times = np.empty((n_trials, d)), np.empty(n_trials)
    infos = [] if keep_infos else None
    keys = tuple(getattr(agent, "info_keys", ()))
    env.reset(seed=None if seed is None else int(seed))
    steps = range(n_trials)
    if progress:
        from tqdm.auto import tqdm

        steps = tqdm(steps, desc=type(agent).__name__, leave=False)
    for k in steps:
        t0 = time.perf_counter()
        action = agent.ask()
        _, reward, terminated, truncated, info = env.step(action)
        if keys:
            missing = [key for key in keys if key not in info]
            if missing:
                raise ValueError(f"{type(agent).__name__} needs info{missing} from the environment, which its step "
                                 f"did not give (e.g. make the environment with record_trajectory=True or "
                                 f"adaptation=...)")
            agent.observe({key: info[key] for key in keys})
        agent.tell(action, reward)
        estimates[k] = agent.estimate
        times[k] = time.perf_counter() - t0
        actions[k] = np.asarray(action, dtype=np.float64).reshape(d)
        costs[k] = -float(reward)
        if keep_infos:
            infos.append(info)
        if on_trial is not None:
            on_trial(k + 1, agent)
        if terminated or truncated:
            env.reset()
    return History(actions=actions, costs=costs, estimates=estimates, times=times, infos=infos)
