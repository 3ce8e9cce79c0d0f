"""How many closed-loop trials does each learner need? The recommended learner against BO libraries.

Runs, on one registered environment (``--env``, default TwoLinkISS-v0) with its defaults and in
one process, the project's ``"best"`` learner
(QuadGP), the paper's GP-UCB and MES, random search, and two off-the-shelf Bayesian optimisers
with their default settings (scikit-optimize's ``gp_minimize`` and ``bayes_opt``, each given the
action box), for every seed; and prints, at 10, 15 and 20 trials, the median and the worst
estimate error ``|theta_hat - theta|`` (Euclidean) over the seeds, and the learner's own overhead (the
wall time of the whole run minus the time spent in the environment).

    python benchmarks/sample_efficiency.py                 # 10 seeds, about 3 minutes
    python benchmarks/sample_efficiency.py --seeds 0 1 2    # quicker
    python benchmarks/sample_efficiency.py --env TwoLinkISSFull-v0 --budgets 20 40 80

The printed report also goes to ``--out``/report.txt; ``--noise-std`` runs every learner on
the noisy-cost environment.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

import agents
import iac_gym  # noqa: F401
from common import EnvArgs, TimedEnv, arg, env_id_of, machine_line, make_env, make_vec, parse_args, seeds_arg, tee_stdout
from external import EXTERNAL, run_external



@dataclasses.dataclass
class Args(EnvArgs):
    out: str = arg("results/sample_efficiency", "output folder for report.txt (results/ is git-ignored)")
    seeds: list = seeds_arg(range(10))
    budgets: list = arg([10, 15, 20], "trial counts at which estimates are compared", low=1)
    learners: list = arg(["best", "gpucb", "mes", "random", "gp_minimize", "bayes_opt"],
                         f"learners: agents.make names or {', '.join(EXTERNAL)}",
                         choices=[*agents.names(), *EXTERNAL])
    gpucb_observations: int = arg(100, "observations before timing one GP-UCB iteration", low=0)


def run_agent(name: str, seed: int, n: int, args: Args) -> tuple[np.ndarray, float]:
    """Estimates after each trial (n, d) and the learner's overhead, s."""
    env = TimedEnv(make_env(args))
    t0 = time.perf_counter()
    if name in EXTERNAL:
        estimates = run_external(name, env, n, seed)[0].estimates
    else:
        agent = agents.make(name, env.action_space, seed=seed)
        estimates = agents.run(agent, env, n, seed=seed).estimates
        agent.close()
    return estimates, time.perf_counter() - t0 - env.step_time


def main(args: Args) -> None:
    with tee_stdout(Path(args.out) / "report.txt"):
        report(args)


def report(args: Args) -> None:
    budgets = sorted(int(b) for b in args.budgets)
    n = budgets[-1]
    env_id = env_id_of(args)
    base = make_env(args).unwrapped
    truth = base.true_parameters  # reporting only: the learners never see it
    base.simulate(np.zeros(truth.size))  # compile once, outside the timings
    print(f"machine: {machine_line()}; {env_id} defaults, noise_std = {args.noise_std}, true theta = "
          f"{truth.tolist()}, seeds {args.seeds}\n")
    errors = {name: np.empty((len(args.seeds), n)) for name in args.learners}
    overhead = {name: [] for name in args.learners}
    from tqdm.auto import tqdm

    runs = [(name, i, int(seed)) for name in args.learners for i, seed in enumerate(args.seeds)]
    for name, i, seed in tqdm(runs, desc="runs"):
        est, t = run_agent(name, seed, n, args)
        errors[name][i] = np.linalg.norm(est - truth, axis=1)
        overhead[name].append(t)
    cols = " | ".join(f"{f'{b} trials: median / worst':>26}" for b in budgets)
    header = f"{'learner':>12} | {cols} | {'overhead per run [s]':>20}"
    print(header)
    print("-" * len(header))
    for name in args.learners:
        cells = " | ".join(f"{np.median(errors[name][:, b - 1]):12.1e} / {errors[name][:, b - 1].max():9.1e}"
                           for b in budgets)
        print(f"{name:>12} | {cells} | {np.median(overhead[name]):20.2f}")
    print(f"\nerror = |theta_hat - theta| (Euclidean) of the learner's estimate after that many trials; "
          f"median and worst over {len(args.seeds)} seeds; overhead: median over seeds, all {n} trials")
    print("batch GP-UCB (GP-BUCB, paper settings) on gym.make_vec(num_envs=8), error after each batch of 8: "
          + ", ".join(f"{e:.3f}" for e in batch_gpucb_errors(6, 8, args, truth)))
    seconds, n_grid, kind = gpucb_iteration_seconds(args, truth)
    print(f"GP-UCB (paper settings, {n_grid} {kind} points) per iteration at {args.gpucb_observations} "
          f"observations: {seconds * 1e3:.1f} ms (median of 5)")


def batch_gpucb_errors(n_batches: int, size: int, args: Args, truth: np.ndarray) -> list[float]:
    """|theta_hat - theta| (Euclidean) of batch GP-UCB after each batch of ``size`` trials run together."""
    vec = make_vec(args, size)
    vec.reset(seed=0)
    agent = agents.GPUCB(vec.single_action_space)
    errors = []
    for _ in range(n_batches):
        batch = agent.ask(size)
        agent.tell(batch, vec.step(batch)[1])
        errors.append(float(np.linalg.norm(agent.estimate - truth)))
    return errors


def gpucb_iteration_seconds(args: Args, truth: np.ndarray) -> tuple[float, int, str]:
    """Median time of one ask() of the paper's GP-UCB after ``gpucb_observations`` tells (on a
    synthetic quadratic around the truth), |D'|, and whether D' is the grid or random."""
    agent = agents.GPUCB(make_env(args).action_space, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(args.gpucb_observations):
        a = agent.ask()
        agent.tell(a, -float(np.sum((a - truth) ** 2)) + 0.01 * rng.normal())
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        a = agent.ask()
        times.append(time.perf_counter() - t0)
        agent.tell(a, -float(np.sum((a - truth) ** 2)))
    return float(np.median(times)), len(agent.candidates_), agent.candidate_set_


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
