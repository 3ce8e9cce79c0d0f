"""Off-the-shelf Bayesian optimisers as external reference rows, each with its own default loop.

``run_external`` returns an ``agents.History`` whose estimate after trial k is the best point
seen so far (what these libraries report), and, for the trial counts asked in ``model_at``,
the minimiser of the library's own posterior mean of the cost fitted on the first k trials
(``None`` where it has no model yet, and for Optuna, whose ``GPSampler`` exposes none), found
for every library in the same way: L-BFGS-B from the best observed point and 10 random starts.

- ``gp_minimize``: scikit-optimize's defaults (GP with Matern 5/2 and fitted noise, ``gp_hedge``),
  its 10 random initial points capped at the budget.
- ``bayes_opt``: ``BayesianOptimization.maximize`` defaults (5 random points, UCB).
- ``optuna``: ``optuna.samplers.GPSampler`` defaults (10 start-up trials).
- ``botorch``: the standard BoTorch loop: ``SingleTaskGP`` (its default priors, fitted noise,
  outcomes standardised), ``fit_gpytorch_mll``, ``LogExpectedImprovement``, ``optimize_acqf``
  (10 restarts, 512 raw samples), after max(5, 2d) scrambled Sobol points (Ax's default count).
"""

from __future__ import annotations

import time
import warnings
from typing import Callable

import numpy as np
from scipy.optimize import minimize

from agents import History

EXTERNAL = ("gp_minimize", "bayes_opt", "optuna", "botorch")
NO_MODEL = ("optuna",)
"""Libraries whose fitted model is not public: their rows give the best observed point only."""


class _Recorder:
    """The cost function handed to a library: runs one trial per call and records it."""

    def __init__(self, env):
        self.env, self.actions, self.costs, self.times = env, [], [], []
        self.clock = time.perf_counter()

    def __call__(self, x) -> float:
        x = np.asarray(x, dtype=np.float64)
        cost = -float(self.env.step(x.astype(self.env.action_space.dtype))[1])
        self.actions.append(x)
        self.costs.append(cost)
        now = time.perf_counter()
        self.times.append(now - self.clock)
        self.clock = now
        return cost

    def history(self) -> History:
        actions, costs = np.asarray(self.actions), np.asarray(self.costs)
        best = [int(np.argmin(costs[: k + 1])) for k in range(len(costs))]
        return History(actions=actions, costs=costs, estimates=actions[best], times=np.asarray(self.times))


def minimise_mean(mean: Callable[[np.ndarray], np.ndarray], low: np.ndarray, high: np.ndarray, start: np.ndarray,
                  rng: np.random.Generator, n_random: int = 10) -> np.ndarray:
    """argmin over the box of a model's posterior mean (m, d) -> (m,): L-BFGS-B from ``start``
    and ``n_random`` uniform points (numerical gradients)."""
    starts = [np.asarray(start, dtype=np.float64), *rng.uniform(low, high, (n_random, low.size))]
    best_x, best_f = starts[0], np.inf
    for x0 in starts:
        res = minimize(lambda x: float(mean(x[None, :])[0]), x0, method="L-BFGS-B", bounds=list(zip(low, high)))
        if res.fun < best_f:
            best_x, best_f = res.x, res.fun
    return best_x


def run_external(name: str, env, n_trials: int, seed: int, model_at=()) -> tuple[History, dict]:
    """Run library ``name`` for ``n_trials`` on ``env``; the history and {k: posterior-mean minimiser}."""
    if name not in EXTERNAL:
        raise ValueError(f"unknown external optimiser {name!r}; known: {EXTERNAL}")
    low, high = env.action_space.low.astype(float), env.action_space.high.astype(float)
    record = _Recorder(env)
    env.reset(seed=int(seed))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        means = RUNNERS[name](record, low, high, int(n_trials), int(seed))
        history = record.history()
        rng = np.random.default_rng(seed)
        model_estimates = {}
        for k in model_at:
            mean = means(k) if means is not None else None
            model_estimates[k] = (None if mean is None else minimise_mean(
                mean, low, high, history.actions[int(np.argmin(history.costs[:k]))], rng))
    return history, model_estimates


def _gp_minimize(record, low, high, n_trials, seed):
    from skopt import gp_minimize

    n_init = min(10, n_trials)  # its default 10 random points, capped (it refuses fewer calls)
    res = gp_minimize(record, list(zip(low, high)), n_calls=n_trials, n_initial_points=n_init, random_state=seed)

    def means(k):  # res.models[j] was fitted on the first n_init + j points
        if k < n_init:
            return None
        model = res.models[k - n_init]
        return lambda X: model.predict(np.asarray(res.space.transform(X.tolist())))
    return means


def _bayes_opt(record, low, high, n_trials, seed):
    from bayes_opt import BayesianOptimization
    from sklearn.base import clone

    keys = [f"x{i}" for i in range(len(low))]
    opt = BayesianOptimization(f=lambda **kw: -record([kw[k] for k in keys]),
                               pbounds={k: (lo, hi) for k, lo, hi in zip(keys, low, high)},
                               random_state=seed, verbose=0)
    n_init = min(5, n_trials)
    opt.maximize(init_points=n_init, n_iter=n_trials - n_init)
    X, target = np.asarray(record.actions), -np.asarray(record.costs)

    def means(k):  # its GP (same settings) refitted on the first k points, as its suggest() does
        gp = clone(opt._gp).fit(X[:k], target[:k])
        return lambda Y: -gp.predict(Y)
    return means


def _optuna(record, low, high, n_trials, seed):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(sampler=optuna.samplers.GPSampler(seed=seed))
    bounds = list(enumerate(zip(low, high)))
    study.optimize(lambda trial: record([trial.suggest_float(f"x{i}", lo, hi) for i, (lo, hi) in bounds]),
                   n_trials=n_trials)
    return None


def _botorch(record, low, high, n_trials, seed):
    import torch
    from botorch.acquisition import LogExpectedImprovement
    from botorch.fit import fit_gpytorch_mll
    from botorch.models import SingleTaskGP
    from botorch.models.transforms import Normalize, Standardize
    from botorch.optim import optimize_acqf
    from gpytorch.mlls import ExactMarginalLogLikelihood

    torch.manual_seed(seed)
    d = len(low)
    bounds = torch.tensor(np.array([low, high]), dtype=torch.float64)
    n_init = min(max(5, 2 * d), n_trials)
    sobol = torch.quasirandom.SobolEngine(d, scramble=True, seed=seed).draw(n_init, dtype=torch.float64)
    X = list(bounds[0] + (bounds[1] - bounds[0]) * sobol)
    for x in X:
        record(x.numpy())
    models = {}

    def fitted(k):
        train_x = torch.stack(X[:k])
        train_y = -torch.tensor(record.costs[:k], dtype=torch.float64)[:, None]  # BoTorch maximises
        model = SingleTaskGP(train_x, train_y, input_transform=Normalize(d, bounds=bounds),
                             outcome_transform=Standardize(1))
        fit_gpytorch_mll(ExactMarginalLogLikelihood(model.likelihood, model))
        return model

    while len(X) < n_trials:
        model = models[len(X)] = fitted(len(X))
        acq = LogExpectedImprovement(model, best_f=-min(record.costs))
        x, _ = optimize_acqf(acq, bounds=bounds, q=1, num_restarts=10, raw_samples=512)
        X.append(x[0].detach())
        record(X[-1].numpy())

    def means(k):
        model = models.get(k) or fitted(k)
        def mean(Y):
            with torch.no_grad():
                return -model.posterior(torch.as_tensor(Y, dtype=torch.float64)).mean.numpy().ravel()
        return mean
    return means


RUNNERS = {"gp_minimize": _gp_minimize, "bayes_opt": _bayes_opt, "optuna": _optuna, "botorch": _botorch}
