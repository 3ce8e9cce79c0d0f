"""Off-the-shelf Bayesian optimisers as external reference rows, run with their own loops.

Each returns an ``agents.History`` so that the scripts treat them like the project's learners;
their estimate after trial k is the best point seen so far (what these libraries report).
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from agents import History

EXTERNAL = ("gp_minimize", "bayes_opt")


def _history(actions: list, costs: list, times: list) -> History:
    actions, costs = np.asarray(actions, dtype=np.float64), np.asarray(costs, dtype=np.float64)
    best = [int(np.argmin(costs[: k + 1])) for k in range(len(costs))]
    return History(actions=actions, costs=costs, estimates=actions[best], times=np.asarray(times))


def run_external(name: str, env, n_trials: int, seed: int) -> History:
    """scikit-optimize's ``gp_minimize`` or ``bayes_opt`` with default settings on ``env``'s box."""
    low, high = env.action_space.low.astype(float), env.action_space.high.astype(float)
    actions, costs, times = [], [], []
    clock = [time.perf_counter()]

    def cost_of(x) -> float:
        x = np.asarray(x, dtype=np.float64)
        cost = -float(env.step(x.astype(env.action_space.dtype))[1])
        actions.append(x)
        costs.append(cost)
        now = time.perf_counter()
        times.append(now - clock[0])
        clock[0] = now
        return cost

    env.reset(seed=int(seed))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if name == "gp_minimize":
            from skopt import gp_minimize

            # Defaults, but its 10 random initial points capped at the budget (it refuses fewer calls).
            gp_minimize(cost_of, list(zip(low, high)), n_calls=n_trials, n_initial_points=min(10, n_trials),
                        random_state=int(seed))
        elif name == "bayes_opt":
            from bayes_opt import BayesianOptimization

            keys = [f"x{i}" for i in range(len(low))]
            opt = BayesianOptimization(f=lambda **kw: -cost_of([kw[k] for k in keys]),
                                       pbounds={k: (lo, hi) for k, lo, hi in zip(keys, low, high)},
                                       random_state=int(seed), verbose=0)
            n_init = min(5, n_trials)
            opt.maximize(init_points=n_init, n_iter=n_trials - n_init)
        else:
            raise ValueError(f"unknown external optimiser {name!r}; known: {EXTERNAL}")
    return _history(actions, costs, times)
