"""How fast is one closed-loop trial? TwoLinkISS-v0 against scipy's LSODA on plain Python; the suite.

Times ``env.step`` (one ISS-controlled trial of the paper's arm, default settings) and, in the
same run, the same trial integrated by ``scipy.integrate.solve_ivp(method="LSODA", rtol=1e-6)``
on the plain-numpy right-hand side of ``iac_gym.paper_model`` (what a user would write instead).
Both costs are compared with a Radau solution at rtol 1e-10, atol 1e-12.

Then, for every registered id: d, J at theta = 0, ms per trial (env.step) and the vector env's
trials/s at N = 256, in the same run.

    python benchmarks/sim_speed.py            # about a minute
    python benchmarks/sim_speed.py --noise-std 0.01 --batch-sizes 1 256   # the noisy cost's price

The printed report also goes to ``--out``/report.txt. With ``--noise-std`` the environment
computes its cost from noisy measurements (the timings include that) and ``env err`` compares
its exact ``info["J_noiseless"]`` with Radau.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import scipy.integrate

import iac_gym  # noqa: F401
from common import (CommonArgs, arg, env_settings, machine_line, make_env, make_vec, median_seconds, parse_args,
                    tee_stdout)
from iac_gym.paper_model import closed_loop, radau_cost


@dataclasses.dataclass
class Args(CommonArgs):
    out: str = arg("results/sim_speed", "output folder for report.txt (results/ is git-ignored)")
    env_repeats: int = arg(200, "timed env.step calls per estimate")
    lsoda_repeats: int = arg(5, "timed LSODA trials per estimate")
    lsoda_rtol: float = arg(1e-6, "LSODA relative tolerance (the baseline)")
    lsoda_tight_rtol: float = arg(1e-8, "a tighter LSODA rtol (atol = rtol / 100), closer to the env's accuracy")
    estimates: list = arg(["0,0", "1,-1", "0.25,0.65", "0.3,0.6"], "estimates (D_hat1,D_hat2) to time, each as 'a,b'")
    batch_sizes: list = arg([1, 16, 256, 4096], "vector-env sizes N for the batched section")
    batch_repeats: int = arg(5, "timed vector steps per N")
    suite_repeats: int = arg(100, "timed env.step calls per id (suite)")
    suite_batch: int = arg(256, "vector-env size N for the suite's trials/s")
    adapt_repeats: int = arg(100, "timed env.step calls per estimate and mode in the adapting-trial section")
    sections: list = arg(["single", "batched", "suite", "adapting"], "sections to run")


def lsoda_cost(delta_hat, rtol: float, atol: float = 1e-6) -> float:
    """J by LSODA on the plain-numpy closed loop (solve_ivp's default atol is 1e-6)."""
    f = closed_loop(delta_hat)
    sol = scipy.integrate.solve_ivp(f, (0.0, 2.0), np.zeros(5), method="LSODA", rtol=rtol, atol=atol)
    return float(sol.y[4, -1])


def main(args: Args) -> None:
    with tee_stdout(Path(args.out) / "report.txt"):
        for name in args.sections:
            {"single": single, "batched": batched, "suite": suite, "adapting": adapting}[name](args)


def single(args: Args) -> None:
    """One trial's time and accuracy, the env against LSODA, per estimate."""
    env = make_env(args)
    env.reset(seed=0)
    t0 = time.perf_counter()
    env.step(np.zeros(2, dtype=np.float32))
    print(f"machine: {machine_line()}; noise_std = {args.noise_std}")
    print(f"first step (compiles the kernel, or loads it from the on-disk cache): {time.perf_counter() - t0:.2f} s\n")
    header = (f"{'estimate':>10} | {'J (Radau)':>9} | {'env [ms]':>8} | {'env err':>8} | {'LSODA [ms]':>10} | "
              f"{'speed-up':>8} | {'LSODA err':>9} | {'tight [ms]':>10} | {'speed-up':>8} | {'tight err':>9}")
    print("err: |J - J_Radau| / J_Radau (absolute where J_Radau < 1e-9); tight: LSODA at "
          f"rtol={args.lsoda_tight_rtol:g}, atol={args.lsoda_tight_rtol / 100:g}\n")
    print(header)
    print("-" * len(header))
    rows = []
    for text in args.estimates:
        d = np.array([float(v) for v in text.split(",")])
        J_ref = radau_cost(d)
        scale = J_ref if abs(J_ref) >= 1e-9 else 1.0
        err = lambda J: abs(J - J_ref) / scale  # noqa: E731
        info = env.step(d)[4]
        J_env = info.get("J_noiseless", info["J"])
        t_env = median_seconds(lambda: env.step(d), args.env_repeats)
        tight = (args.lsoda_tight_rtol, args.lsoda_tight_rtol / 100)
        J_ls, J_lt = lsoda_cost(d, args.lsoda_rtol), lsoda_cost(d, *tight)
        t_ls = median_seconds(lambda: lsoda_cost(d, args.lsoda_rtol), args.lsoda_repeats)
        t_lt = median_seconds(lambda: lsoda_cost(d, *tight), args.lsoda_repeats)
        rows.append((t_env, t_ls, t_lt))
        print(f"{text:>10} | {J_ref:9.3e} | {t_env * 1e3:8.3f} | {err(J_env):8.1e} | {t_ls * 1e3:10.1f} | "
              f"{t_ls / t_env:7.0f}x | {err(J_ls):9.1e} | {t_lt * 1e3:10.1f} | {t_lt / t_env:7.0f}x | {err(J_lt):9.1e}")
    t_env, t_ls, t_lt = np.median(np.array(rows), axis=0)
    print(f"\nmedian over estimates: env {t_env * 1e3:.3f} ms per trial; LSODA rtol={args.lsoda_rtol:g}: "
          f"{t_ls * 1e3:.1f} ms ({t_ls / t_env:.0f}x); LSODA rtol={args.lsoda_tight_rtol:g}: "
          f"{t_lt * 1e3:.1f} ms ({t_lt / t_env:.0f}x)")


def suite(args: Args) -> None:
    """Per registered id: d, J(theta = 0), ms per trial, and vector trials/s at N = suite_batch."""
    N = int(args.suite_batch)
    print(f"\nsuite: every registered id with its defaults; ms per trial: median env.step over {args.suite_repeats} "
          f"uniform random estimates; vector: one make_vec step of N = {N} such estimates (median of "
          f"{args.batch_repeats})")
    header = (f"{'id':>20} | {'system':>28} | {'d':>2} | {'J(theta = 0)':>12} | {'ms per trial':>12} | "
              f"{f'vector N={N} [trials/s]':>24}")
    print(header)
    print("-" * len(header))
    rng = np.random.default_rng(0)
    for env_id in iac_gym.ENV_IDS:
        env = gym.make(env_id, **env_settings(args))
        env.reset(seed=0)
        spec = env.unwrapped.iss_spec
        d = spec.n_parameters
        J0 = env.unwrapped.simulate(np.zeros(d))["J"]  # also compiles (or loads) the kernel
        space = env.action_space
        actions = rng.uniform(space.low, space.high, (max(N, args.suite_repeats), d)).astype(np.float32)
        times = []
        for a in actions[: args.suite_repeats]:
            t0 = time.perf_counter()
            env.step(a)
            times.append(time.perf_counter() - t0)
        vec = gym.make_vec(env_id, num_envs=N, **env_settings(args))
        vec.reset(seed=0)
        vec.step(actions[:N])
        t_vec = median_seconds(lambda: vec.step(actions[:N]), args.batch_repeats)
        print(f"{env_id:>20} | {spec.system_name[:28]:>28} | {d:2d} | {J0:12.4g} | {np.median(times) * 1e3:12.3f} | "
              f"{N / t_vec:24.0f}")


def batched(args: Args) -> None:
    """Trials per second of gym.make_vec steps against N sequential single-env steps, same actions."""
    import tracemalloc

    print("\nbatched: one gym.make_vec('TwoLinkISS-v0', num_envs=N) step vs N env.step calls "
          "(uniform random estimates in the box, the same for both)")
    header = f"{'N':>6} | {'vector [trials/s]':>17} | {'sequential [trials/s]':>21} | {'speed-up':>8} | {'peak memory of a step':>22}"
    print(header)
    print("-" * len(header))
    env = make_env(args)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for N in (int(n) for n in args.batch_sizes):
        vec = make_vec(args, N)
        vec.reset(seed=0)
        actions = rng.uniform(-1, 1, (N, 2)).astype(np.float32)
        vec.step(actions)  # compile
        t_vec = median_seconds(lambda: vec.step(actions), args.batch_repeats)
        n_seq = min(N, 256)  # sequential time per trial from up to 256 trials
        t_seq = median_seconds(lambda: [env.step(a) for a in actions[:n_seq]], max(1, args.batch_repeats // 2)) / n_seq
        tracemalloc.start()
        vec.step(actions)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        print(f"{N:6d} | {N / t_vec:17.0f} | {1 / t_seq:21.0f} | {t_seq * N / t_vec:7.2f}x | "
              f"{peak / 1024:15.0f} KiB ({peak / N:.0f} B/trial)")


def adapting(args: Args) -> None:
    """An adapting trial (X-swapping identifier, extra states of the trial) against a plain one.

    Per id and law: the median of ``env.step`` over the same estimates for the plain env and for
    the env with ``adaptation=XSwapping(law)``, timed alternately (one plain, one adapting) so
    that the machine's drift hits both alike; the ratio is adapting / plain.
    """
    from iac_gym.adaptation import XSwapping

    print(f"\nadapting trial: env.step with adaptation=XSwapping(law) against the plain env.step, median of "
          f"{args.adapt_repeats} alternated steps at uniform random estimates")
    header = f"{'id':>20} | {'law':>14} | {'plain [ms]':>10} | {'adapting [ms]':>13} | {'ratio':>6} | {'steps plain / adapting':>22}"
    print(header)
    print("-" * len(header))
    rng = np.random.default_rng(0)
    for env_id in ("TwoLinkISS-v0", "TwoLinkISSFull-v0"):
        plain = gym.make(env_id)
        plain.reset(seed=0)
        d = plain.action_space.shape[0]
        actions = rng.uniform(-1, 1, (args.adapt_repeats, d)).astype(np.float32)
        for law in ("filters", "gradient", "least_squares"):
            env = gym.make(env_id, adaptation=XSwapping(law=law))
            env.reset(seed=0)
            env.step(actions[0])  # compiles (or loads) the adapting kernel
            t_plain, t_adapt, s_plain, s_adapt = [], [], [], []
            for a in actions:
                env.reset(seed=0)  # every adapting trial from Gamma(0) (least squares), untimed
                t0 = time.perf_counter()
                s_plain.append(plain.step(a)[4]["n_steps"])
                t1 = time.perf_counter()
                s_adapt.append(env.step(a)[4]["n_steps"])
                t2 = time.perf_counter()
                t_plain.append(t1 - t0)
                t_adapt.append(t2 - t1)
            tp, ta = np.median(t_plain), np.median(t_adapt)
            print(f"{env_id:>20} | {law:>14} | {tp * 1e3:10.3f} | {ta * 1e3:13.3f} | {ta / tp:5.2f}x | "
                  f"{np.median(s_plain):10.0f} / {np.median(s_adapt):<9.0f}")


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
