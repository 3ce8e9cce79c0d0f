"""Closer to a real robot: sampled-data control, noise in the loop, torque limits, drifting truths, adaptation.

Three experiments on the paper's arm (TwoLinkISS-v0's defaults), each printed as a table and drawn:

1. **Control rate.** J and divergence against the rate of a sampled-data controller (zero-order
   hold; 200 Hz ... 20 kHz) for ``--n-estimates`` estimates (theta_hat = 0 and uniform draws in the
   box): exact sampling, measurement noise in the loop (``--loop-noise``, rad and rad/s), and
   torque limits (``--input-limit``, N m), against the continuous controller.
2. **Tracking a step change.** The truth jumps at trial ``--change-at`` to a point drawn per seed;
   trials after the change until a queried cost is within 1% of the new J(0), for MES, GP-UCB and
   QuadGP, the GP learners with and without a sliding window (``--window``).
3. **Episodic adaptation** (TwoLinkISSAdapt-v0, K = ``--episode-trials`` trials on a truth drawn
   at reset): PPO on a stack of the last 4 summaries and sb3-contrib's RecurrentPPO (LSTM) are
   trained for ``--timesteps`` trials each (8 envs) with learning curves, then compared per trial
   index with QuadGP and MES run from scratch on each of ``--eval-truths`` held-out truths.

    python benchmarks/realism.py                     # about 15 minutes on 2 cores
    python benchmarks/realism.py --quick             # a smoke run (seconds to a minute)
    python benchmarks/realism.py --backend dask --scheduler tcp://HOST:8786   # on a Dask cluster
    python benchmarks/realism.py --backend ray --scheduler auto              # on a Ray cluster

The runs of experiments 2 and 3 (learner x seed, each baseline's training, each learner's
episodes) go through the run queue (``runqueue.py``: local processes, or a Dask or Ray
cluster); experiment 1 runs each rate's estimates as one batch on all of this machine's cores.

Writes report.txt (Markdown), realism_rate.png and realism_adapt.png into ``--out``, and the
run's results page with them, ``--out``/index.md (``--page DIR`` copies it there, e.g.
docs/measured/realism).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import plots
from common import (
    CommonArgs,
    ResultsPage,
    arg,
    env_accepts,
    env_settings,
    first_trial,
    markdown_row,
    markdown_table,
    page_field,
    parse_args,
    seeds_arg,
)
from runqueue import Job, QueueArgs, run_jobs

import agents
import iac_gym  # noqa: F401
from iac_gym.envs.drift import StepChange

MAX_STEPS = 2_000_000
"""The step budget of the rate sweep's trials (a fast hold restarts the integrator often)."""


def before_the_end(change_at: int, args) -> None:
    """``--change-at``'s check: the truth must jump before the last trial."""
    if change_at >= args.trials:
        raise ValueError(f"must be below --trials ({args.trials}), got {change_at}")


@dataclasses.dataclass
class Args(CommonArgs, QueueArgs):
    out: str = arg("results/realism", "output folder (results/ is git-ignored)")
    rates: list = arg([200.0, 500.0, 1000.0, 1500.0, 2000.0, 5000.0, 10000.0, 20000.0], "control rates, Hz",
                      positive=True, check=env_accepts(lambda rate, args: dict(control_rate=rate, max_steps=MAX_STEPS),
                                                       "TwoLinkISS-v0"))
    n_estimates: int = arg(16, "estimates per rate: theta_hat = 0 and uniform draws in the box", low=1)
    loop_noise: float = arg(1e-3, "noise in the loop: standard deviation on q (rad) and q' (rad/s)", low=0)
    input_limit: list = arg([1000.0, 300.0], "torque limits of the two joints, N m (the unsaturated peak at "
                            "theta_hat = 0 is 1428, 366)", positive=True, nargs=2)
    seeds: list = seeds_arg(range(3))
    change_at: int = arg(30, "trial at which the truth jumps (before --trials)", low=1, check=before_the_end)
    trials: int = arg(90, "trials per tracking run", low=2)
    window: int = arg(15, "sliding window of the GP learners with forgetting", low=1)
    episode_trials: int = arg(10, "K, trials per episode of the adaptation task", low=1)
    timesteps: int = arg(30_000, "training trials of each SB3 baseline (8 envs)", low=1)
    curve_points: int = arg(10, "evaluations along training (learning curve)", low=1)
    eval_truths: int = arg(20, "held-out truths of the per-trial comparison", low=1)
    quick: bool = arg(False, "a smoke run: 3 rates, 2 seeds, short runs, 2048 training trials")
    page: str = page_field()

    QUICK = dict(rates=[1000.0, 2000.0, 20000.0], n_estimates=4, seeds=[0, 1], change_at=12, trials=30,
                 timesteps=2048, curve_points=2, eval_truths=3, episode_trials=6)


# ---- 1. control rate -------------------------------------------------------------------------

def estimates(n: int) -> np.ndarray:
    """theta_hat = 0 and n - 1 uniform draws in [-1, 1]^2 (seed 0), (n, 2)."""
    return np.vstack([np.zeros((1, 2)), np.random.default_rng(0).uniform(-1, 1, (n - 1, 2))])


def batch(thetas: np.ndarray, noise: float = 0.0, **kwargs):
    """The trials of every estimate under the env options ``kwargs`` (one compiled parallel pass)."""
    env = gym.make("TwoLinkISS-v0", max_steps=MAX_STEPS, **kwargs).unwrapped
    return env.core.simulator.run_batch(env.iss_spec.E(env.true_theta), env.iss_spec.E(thetas), noise_std=noise,
                                   noise_seeds=np.arange(len(thetas)))


def rate_sweep(args: Args) -> dict:
    thetas = estimates(args.n_estimates)
    cont = batch(thetas)
    tau = tuple(args.input_limit)
    rows = {"continuous": dict(exact=cont, noisy=None, limited=batch(thetas, input_limit=tau))}
    print("\n## 1. Control rate (zero-order hold), TwoLinkISS-v0 defaults\n")
    print(f"{len(thetas)} estimates (theta_hat = 0 and {len(thetas) - 1} uniform draws in the box); J(0) is the cost "
          f"at theta_hat = 0, 'diverged' counts estimates whose trial diverged; noise in the loop: sigma = "
          f"{args.loop_noise:g} rad, rad/s on the controller's samples (J is the exact cost); torque limits "
          f"input_limit = {tau} N m.\n")
    print(markdown_table(["control rate [Hz]", "J(0)", "J(0) rel. change vs continuous",
                          "median rel. change (ok trials)", "diverged", "J(0), noise in loop", "diverged, noise",
                          "J(0), input_limit", "saturated fraction at theta_hat = 0", "diverged, input_limit"]))
    n = len(thetas)

    def cells(exact, noisy, limited):
        ok = (exact.status == "ok") & (cont.status == "ok")
        rel = np.abs(exact.J - cont.J) / cont.J
        out = [f"{exact.J[0]:.5g}" if exact.status[0] == "ok" else "diverged",
               f"{rel[0]:.2e}" if exact.status[0] == "ok" else "-",
               f"{np.median(rel[ok]):.2e}" if ok.any() else "-", f"{np.sum(exact.status != 'ok')}/{n}"]
        if noisy is None:
            out += ["-", "-"]
        else:
            out += [f"{noisy.J[0]:.5g}" if noisy.status[0] == "ok" else "diverged",
                    f"{np.sum(noisy.status != 'ok')}/{n}"]
        sat = limited.saturated_fraction[0] if limited.saturated_fraction is not None else np.nan
        out += [f"{limited.J[0]:.5g}" if limited.status[0] == "ok" else "diverged", f"{sat:.3f}",
                f"{np.sum(limited.status != 'ok')}/{n}"]
        return out

    print(markdown_row(["continuous", *cells(cont, None, rows["continuous"]["limited"])]))
    for rate in args.rates:
        t0 = time.perf_counter()
        exact = batch(thetas, control_rate=rate)
        noisy = batch(thetas, args.loop_noise, control_rate=rate, noise_in_loop=True)
        limited = batch(thetas, control_rate=rate, input_limit=tau)
        rows[rate] = dict(exact=exact, noisy=noisy, limited=limited, seconds=time.perf_counter() - t0)
        print(markdown_row([f"{rate:g}", *cells(exact, noisy, limited)]))
    ok_rates = [r for r in args.rates if rows[r]["exact"].status[0] == "ok"]
    if len(ok_rates) >= 2:
        r_hi = ok_rates[-2:]
        e = [abs(rows[r]["exact"].J[0] - cont.J[0]) for r in r_hi]
        print(f"\nOrder of the hold's error in J(0) between {r_hi[0]:g} and {r_hi[1]:g} Hz: "
              f"{np.log(e[0] / e[1]) / np.log(r_hi[1] / r_hi[0]):.2f} (1 expected for a zero-order hold)")
    rows["cont"] = cont
    return rows


def plot_rates(rows: dict, args: Args, path: Path, page: ResultsPage | None = None) -> Path:
    rates = np.array(args.rates)
    cont = rows["cont"]
    fig, axes = plots.new_figure(10.0, 3.8, rows=1, cols=2)
    ax1, ax2 = axes[0]
    # Each condition against its continuous counterpart (the limited loop against the limited one).
    refs = {"exact": cont.J[0], "noisy": cont.J[0], "limited": rows["continuous"]["limited"].J[0]}
    for key, label, style in (("exact", "sampled, exact state", "o-"), ("noisy", "noise in the loop", "s--"),
                              ("limited", f"input_limit = {tuple(args.input_limit)} N m", "^:")):
        J = np.array([rows[r][key].J[0] if rows[r][key].status[0] == "ok" else np.nan for r in rates])
        div = np.array([np.mean(rows[r][key].status != "ok") for r in rates])
        ax1.plot(rates, np.abs(J - refs[key]) / refs[key], style, label=label)
        ax2.plot(rates, div, style, label=label)
    ax1.plot(rates, 2.0 / rates, color="grey", lw=0.8, label="slope -1")
    ax1.set(xscale="log", yscale="log", xlabel="control rate [Hz]",
            ylabel="|J - J_cont| / J_cont at theta_hat = 0 [-]", title="diverged: not drawn")
    ax2.set(xscale="log", xlabel="control rate [Hz]", ylabel="fraction of estimates diverged [-]",
            title=f"{args.n_estimates} estimates in the box")
    ax1.legend(fontsize=7)
    ax2.legend(fontsize=7)
    return plots.save(fig, path, page, "J's change against the control rate, and the estimates that diverged")


# ---- 2. tracking a step change -----------------------------------------------------------------

TRACKERS = {"mes": ("mes", {}), "gpucb": ("gpucb", {}), "gpucb, window": ("gpucb", {"window": None}),
            "quadgp": ("best", {}), "quadgp, window": ("best", {"window": None})}


def new_truth(seed: int) -> np.ndarray:
    """The truth after the change of seed ``seed``: uniform in [-0.8, 0.8]^2."""
    return np.random.default_rng(1000 + seed).uniform(-0.8, 0.8, 2)


def track_one(name: str, kwargs: dict, seed: int, args: Args) -> dict:
    """One run of learner ``name`` through the step change of seed ``seed``: trials to 1% of J(0)
    before and after it, the final estimate error, J / J(0) of the current truth per trial (trials,)
    and the wall time, s."""
    truth = new_truth(seed)
    env = gym.make("TwoLinkISS-v0", truth_schedule=StepChange(args.change_at, truth), **env_settings(args))
    J0_old = gym.make("TwoLinkISS-v0").unwrapped.simulate(np.zeros(2))["J"]
    J0_new = gym.make("TwoLinkISS-v0", true_theta=truth).unwrapped.simulate(np.zeros(2))["J"]
    t0 = time.perf_counter()
    hist = agents.run(agents.make(name, env.action_space, seed=seed, **kwargs), env, args.trials, seed=seed)
    seconds = time.perf_counter() - t0
    c = hist.costs
    return dict(before=first_trial(c[:args.change_at] <= 0.01 * J0_old),
                after=first_trial(c[args.change_at:] <= 0.01 * J0_new),
                error=np.linalg.norm(hist.estimates[-1] - truth), seconds=seconds,
                cost=c / np.where(np.arange(args.trials) < args.change_at, J0_old, J0_new))


def tracking(args: Args) -> tuple[dict, dict]:
    """Section 2: ({label: costs (seeds, trials)}, {label: (median trials after the change to 1% of the
    new J(0), inf for never; how many seeds got there; of how many)})."""
    print(f"\n## 2. Tracking a step change at trial {args.change_at} (of {args.trials})\n")
    print(f"The truth jumps from (0.3, 0.6) to a point uniform in [-0.8, 0.8]^2 drawn per seed; 'trials to 1%' "
          f"counts trials after the change until a queried cost is <= 1% of the new J(0) (over {len(args.seeds)} "
          f"seeds: median [min, max], with how many seeds got there); window = the last {args.window} "
          f"observations.\n")
    print(markdown_table(["learner", "trials to 1% J(0) before the change", "trials to 1% new J(0) after it",
                          "estimate error at the end", "wall time per run [s]"]))
    seeds = [int(seed) for seed in args.seeds]
    jobs = [Job((label, seed), track_one, (name, {k: (args.window if v is None else v) for k, v in extra.items()},
                                          seed, args)) for label, (name, extra) in TRACKERS.items() for seed in seeds]
    done = run_jobs(jobs, args, desc="tracking runs")  # seeded per run
    curves, after = {}, {}
    for label in TRACKERS:
        runs = [done[label, seed] for seed in seeds]
        errors = [r["error"] for r in runs]
        curves[label] = np.array([r["cost"] for r in runs])
        reached = np.isfinite(np.asarray([r["after"] for r in runs], dtype=float))
        after[label] = (float(np.median([r["after"] for r in runs])), int(reached.sum()), len(runs))
        print(markdown_row([label, spread([r["before"] for r in runs]), spread([r["after"] for r in runs]),
                            f"{np.median(errors):.2e} [{np.min(errors):.1e}, {np.max(errors):.1e}]",
                            f"{np.median([r['seconds'] for r in runs]):.2f}"]))
    return curves, after


def spread(values) -> str:
    v = np.asarray(values, dtype=float)
    fmt = lambda x: "never" if not np.isfinite(x) else f"{x:g}"  # noqa: E731
    return f"{fmt(np.median(v))} [{fmt(v.min())}, {fmt(v.max())}] ({np.sum(np.isfinite(v))}/{v.size})"


# ---- 3. episodic adaptation --------------------------------------------------------------------

def eval_truths(n: int) -> np.ndarray:
    """Held-out truths uniform in the box (seed 12345), (n, 2)."""
    return np.random.default_rng(12345).uniform(-1, 1, (n, 2))


def rollout_policy(model, truths, K: int, stack: int | None, settings: dict) -> tuple[np.ndarray, np.ndarray]:
    """J and estimate error (len(truths), K) of a trained SB3 model's deterministic actions."""
    from iac_gym.envs import TwoLinkISSAdaptEnv

    J, err = np.empty((len(truths), K)), np.empty((len(truths), K))
    for i, truth in enumerate(truths):
        env = TwoLinkISSAdaptEnv(n_trials=K, **settings)
        obs, _ = env.reset(seed=i, options={"true_theta": truth})
        history = [obs] * (stack or 1)
        state, start = None, np.ones((1,), dtype=bool)
        for k in range(K):
            x = np.concatenate(history[-stack:]) if stack else obs
            action, state = model.predict(x[None, :], state=state, episode_start=start, deterministic=True)
            start = np.zeros((1,), dtype=bool)
            obs, reward, *_ = env.step(action[0])
            history.append(obs)
            J[i, k], err[i, k] = -reward, np.linalg.norm(np.clip(action[0], -1, 1) - truth)
    return J, err


def rollout_learner(name: str, truths, K: int, settings: dict) -> tuple[np.ndarray, np.ndarray]:
    """J and estimate error (len(truths), K) of a learner started from scratch on each truth."""
    J, err = np.empty((len(truths), K)), np.empty((len(truths), K))
    for i, truth in enumerate(truths):
        env = gym.make("TwoLinkISS-v0", true_theta=truth, **settings)
        hist = agents.run(agents.make(name, env.action_space, seed=i), env, K, seed=i)
        J[i], err[i] = hist.costs, np.linalg.norm(hist.actions - truth, axis=1)
    return J, err


POLICIES = {"PPO, 4 stacked summaries": 4, "RecurrentPPO (LSTM)": None}
"""The SB3 baselines of experiment 3: label -> how many summaries the policy sees stacked (None: an LSTM)."""
LEARNERS = {"QuadGP (best)": "best", "MES": "mes"}
"""The learners of experiment 3, started from scratch on each truth: label -> agents.make name."""


def train_policy(stack: int | None, truths: np.ndarray, args: Args) -> dict:
    """Train one SB3 baseline (seed 0, 8 envs) for ``--timesteps`` trials, evaluated on ``truths``
    along the way: its J and estimate error (len(truths), K) at the end, the learning curve
    (points, 2: trials trained, median episode-mean J), the trials trained and the wall time, s."""
    import torch
    from sb3_contrib import RecurrentPPO
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecFrameStack

    from iac_gym.envs import TwoLinkISSAdaptEnv

    torch.set_num_threads(1)
    K, settings = args.episode_trials, env_settings(args)
    n_steps = 64
    chunk = max(args.timesteps // args.curve_points, n_steps * 8)
    venv = make_vec_env(TwoLinkISSAdaptEnv, n_envs=8, seed=0, env_kwargs={"n_trials": K, **settings})
    if stack:
        model = PPO("MlpPolicy", VecFrameStack(venv, stack), n_steps=n_steps, batch_size=128, seed=0, device="cpu")
    else:
        model = RecurrentPPO("MlpLstmPolicy", venv, n_steps=n_steps, batch_size=128, seed=0, device="cpu")
    t0, points = time.perf_counter(), []
    while model.num_timesteps < args.timesteps:
        model.learn(chunk, reset_num_timesteps=False)
        J, _ = rollout_policy(model, truths, K, stack, settings)
        points.append((model.num_timesteps, float(np.median(J.mean(axis=1)))))
    J, err = rollout_policy(model, truths, K, stack, settings)
    return dict(J=J, err=err, curve=np.array(points), trained=model.num_timesteps, seconds=time.perf_counter() - t0)


def learner_episodes(name: str, truths: np.ndarray, args: Args) -> dict:
    """``rollout_learner`` on every truth: J and estimate error (len(truths), K) and the wall time, s."""
    t0 = time.perf_counter()
    J, err = rollout_learner(name, truths, args.episode_trials, env_settings(args))
    return dict(J=J, err=err, seconds=time.perf_counter() - t0)


def adaptation(args: Args) -> dict:
    K = args.episode_trials
    truths = eval_truths(args.eval_truths)
    print(f"\n## 3. Episodic adaptation: TwoLinkISSAdapt-v0, K = {K} trials per episode\n")
    print(f"Training: {args.timesteps} trials (= {args.timesteps // K} episodes) per baseline on 8 envs, seed 0; "
          f"evaluation on {len(truths)} held-out truths uniform in the box (deterministic actions). QuadGP and "
          f"MES start from scratch on each truth (K trials of TwoLinkISS-v0 with that truth).\n")
    jobs = ([Job(label, train_policy, (stack, truths, args)) for label, stack in POLICIES.items()]
            + [Job(label, learner_episodes, (name, truths, args)) for label, name in LEARNERS.items()])
    done = run_jobs(jobs, args, desc="adaptation runs")  # seeded in the jobs: 0 per baseline, i per truth
    for label in POLICIES:
        print(f"- {label}: trained {done[label]['trained']} trials in {done[label]['seconds']:.0f} s; median over "
              f"truths of the episode's mean J along training: "
              + ", ".join(f"{int(n)}: {j:.3g}" for n, j in done[label]["curve"]))
    for label in LEARNERS:
        print(f"- {label}: {len(truths)} episodes in {done[label]['seconds']:.0f} s")
    results = {label: (r["J"], r["err"]) for label, r in done.items()}
    zero = np.array([gym.make("TwoLinkISS-v0", true_theta=t).unwrapped.simulate(np.zeros(2))["J"] for t in truths])
    print(f"\nMedian over the {len(truths)} truths of J at trial k (and of |theta_hat - theta|); "
          f"J at theta_hat = 0 has median {np.median(zero):.3g}.\n")
    print(markdown_table(["trial k", *results]))
    for k in range(K):
        print(markdown_row([k + 1, *(f"{np.median(J[:, k]):.3g} ({np.median(e[:, k]):.2f})"
                                     for J, e in results.values())]))
    return dict(results=results, curves={label: done[label]["curve"] for label in POLICIES}, zero=zero)


def plot_adaptation(curves: dict, adapt: dict, args: Args, path: Path, page: ResultsPage | None = None) -> Path:
    fig, axes = plots.new_figure(14.0, 3.8, rows=1, cols=3)
    axes = axes[0]
    t = np.arange(1, args.trials + 1)
    for label, c in curves.items():
        axes[0].plot(t, np.median(c, axis=0), label=label, **style(label))
    axes[0].axvline(args.change_at + 0.5, color="k", lw=0.8)
    axes[0].axhline(0.01, color="grey", lw=0.8, ls=":", label="threshold: 1% of J(0)")
    axes[0].set(yscale="log", xlabel="trial", ylabel="J / J(0) of the current truth [-]",
                title=f"step change at trial {args.change_at} (median over seeds)")
    axes[0].legend(fontsize=7)
    for label, pts in adapt["curves"].items():
        axes[1].plot(pts[:, 0], pts[:, 1], "o-", label=label, **style(label))
    axes[1].axhline(np.median(adapt["zero"]), color="grey", lw=0.8, ls=":", label="theta_hat = 0")
    axes[1].set(yscale="log", xlabel="training trials", ylabel="episode-mean J [rad^2 s, weighted]",
                title="SB3 learning curves (median, held-out truths)")
    axes[1].legend(fontsize=7)
    k = np.arange(1, args.episode_trials + 1)
    for label, (J, _) in adapt["results"].items():
        axes[2].plot(k, np.median(J, axis=0), "o-", label=label, **style(label))
    axes[2].set(yscale="log", xlabel="trial k within the episode", ylabel="J [rad^2 s, weighted]",
                title="per-trial comparison (median, held-out truths)")
    axes[2].legend(fontsize=7)
    return plots.save(fig, path, page, "tracking a step change of the truth, and episodic adaptation")


def style(label: str) -> dict:
    """The comparison figures' style: the recommended learner and the paper's MES and GP-UCB bold in
    their colours, a sliding-window variant dashed."""
    key = label.replace(",", " ").split()[0].lower()
    if key in plots.HIGHLIGHT:
        kw = {"color": plots.HIGHLIGHT[key], "lw": 2.2}
    else:  # a muted colour of its own, never one of the highlighted ones
        kw = {"color": plots.MUTED[sum(map(ord, key)) % len(plots.MUTED)], "lw": 1.0}
    return {**kw, "ls": "--"} if "window" in label else kw


def verdict(diverged: dict[float, tuple[int, int]], after: dict[str, tuple[float, int, int]],
            final: dict[str, float], J_zero: float) -> str:
    """One line per section: the control rates at which trials diverge, who tracks the step change
    (median trials after it to 1% of the new J(0), with how many seeds got there), and the episode's
    last-trial J per learner or policy (medians over the truths)."""
    bad = [r for r, (k, _) in diverged.items() if k]
    good = [r for r, (k, _) in diverged.items() if not k]
    n = next(iter(diverged.values()))[1] if diverged else 0
    if good and bad and max(bad) < min(good):
        rates = f"diverges at {max(bad):g} Hz and below, at {min(good):g} Hz and above none of {n} estimates does"
    else:
        rates = "; ".join(f"{r:g} Hz: {k}/{m} estimates diverge" for r, (k, m) in diverged.items()) or "not run"
    back = [f"`{label}` in {median:g} trials ({k}/{m} seeds)" for label, (median, k, m) in after.items()
            if np.isfinite(median)]
    episodic = "; ".join(f"{label} {J:.3g}" for label, J in sorted(final.items(), key=lambda item: item[1]))
    return (f"- Control rate: a zero-order hold {rates}.\n"
            f"- A step change of the truth: back to 1% of the new J(0) (median seed): "
            f"{', '.join(back) or 'no learner'}.\n"
            f"- Episodic adaptation, J at the episode's last trial (median over the truths; {J_zero:.3g} at "
            f"theta_hat = 0): {episodic}.")


def main(argv=None) -> None:
    args = parse_args(Args, __doc__.split("\n")[0], argv)
    out = Path(args.out)
    page = ResultsPage("Closer to a real robot: measured", __file__, argv)
    with page.report(out / "report.txt"):
        rows = rate_sweep(args)
        plot_rates(rows, args, out / "realism_rate.png", page)
        curves, after = tracking(args)
        adapt = adaptation(args)
        plot_adaptation(curves, adapt, args, out / "realism_adapt.png", page)
    diverged = {rate: (int(np.sum(rows[rate]["exact"].status != "ok")), len(rows[rate]["exact"].status))
                for rate in args.rates}
    final = {label: float(np.median(J[:, -1])) for label, (J, _) in adapt["results"].items()}
    page.verdict(verdict(diverged, after, final, float(np.median(adapt["zero"]))))
    page.write(out, args.page)
    print(f"results in {out} (page: {out}/index.md, run {page.run_id})")


if __name__ == "__main__":
    main()
