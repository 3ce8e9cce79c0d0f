"""Classical model-based adaptation against the model-free learners, with and without model error.

Scenarios: ``TwoLinkISS-v0`` (the paper's linearly dependent case: D1, D2 both in the first
joint's acceleration), ``TwoLinkISSFull-v0`` (all four entries of E), and ``TwoLinkISS-v0`` with
model error the controller's model lacks (viscous and Coulomb joint friction, a payload at the tip
of link 2) and measurement noise on the cost, over several seeds (the noise is the only
randomness). Methods: the X-swapping identifier inside each trial with the gradient and the
least-squares law (``adaptation=XSwapping(...)``, the estimate carried trial to trial by
``agents.OnlineIdentifier``), batch least squares on the swapping filters' regression
(``agents.BatchLeastSquares``, which sees the recorded trajectory), and the model-free MES, GP-UCB
and ``best`` (which see the rewards only).

Per trial it records the learner's estimate and the error to the nominal truth, the trial's cost
(what learning paid), and ``J_eval``: the cost of a plain trial (no adaptation, no noise, the
scenario's plant) at the learner's current estimate (what the estimate is worth). It measures
the persistence of excitation along the reference: the condition number of the Gram matrix
``int Omega Omega^T dt`` of the filtered regressor and of ``int phi phi^T dt`` of the raw
regressor ``phi_k = B_k Q`` over a trial at the truth (z = 0, so the arm is on the reference).
The (scenario, method, seed) runs go through the run queue (``runqueue.py``: local processes,
or a Dask or Ray cluster). Output in ``--out``: ``summary.md`` (table and claim-by-claim
summary), ``summary.json``, ``trials.csv`` and the figures.

    python benchmarks/model_based_vs_model_free.py                      # about 10 minutes on 2 cores
    python benchmarks/model_based_vs_model_free.py --trials 10 --seeds 0 --out results/mbmf_quick
    python benchmarks/model_based_vs_model_free.py --backend dask --scheduler tcp://HOST:8786   # on a Dask cluster
    python benchmarks/model_based_vs_model_free.py --backend ray --scheduler auto              # on a Ray cluster
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import plots
from common import (
    CommonArgs,
    ResultsPage,
    arg,
    claims_table,
    claims_verdict,
    env_accepts,
    machine_line,
    markdown_table,
    page_field,
    parse_args,
    seeds_arg,
)
from runqueue import Job, QueueArgs, run_jobs

import agents
import iac_gym  # noqa: F401
from iac_gym.adaptation import ModelError, XSwapping

METHODS = ("xswap-gradient", "xswap-ls", "batch-ls", "mes", "gpucb", "best")
MODEL_BASED = METHODS[:3]


def model_error_accepted(name: str):
    """The check of a model-error option: TwoLinkISS-v0 builds with ``ModelError(name=value)``."""
    return env_accepts(lambda value, args: {"model_error": ModelError(**{name: value})}, "TwoLinkISS-v0")


@dataclasses.dataclass
class Args(CommonArgs, QueueArgs):
    out: str = arg("results/model_based_vs_model_free", "output folder (results/ is git-ignored)")
    trials: int = arg(60, "trials (learning iterations) per run", low=1)
    seeds: list = seeds_arg([0, 1, 2])
    noise_std: float = arg(0.01, "measurement noise on the cost in the model-error scenario (rad, rad/s)", low=0)
    viscous: float = arg(2.0, "model error: viscous friction on each joint, N m s/rad", low=0,
                         check=model_error_accepted("viscous"))
    coulomb: float = arg(1.0, "model error: Coulomb friction on each joint, N m", low=0,
                         check=model_error_accepted("coulomb"))
    payload: float = arg(1.0, "model error: point mass at the tip of link 2, kg", low=0,
                         check=model_error_accepted("payload"))
    gradient_gain: float = arg(50.0, "X-swapping gradient law: Gamma = gain I", positive=True)
    ls_gain: float = arg(100.0, "X-swapping least squares: Gamma(0) = gain I", positive=True)
    methods: list = arg(list(METHODS), f"methods to run: {', '.join(METHODS)}", choices=METHODS,
                        distinct=True)
    floor_points: int = arg(41, "grid points per parameter for the J floor over the box (model-error scenario)",
                            low=2)
    page: str = page_field()


@dataclasses.dataclass(frozen=True)
class Scenario:
    name: str
    env_id: str
    kwargs: dict
    noisy: bool


def scenarios(args: Args) -> list[Scenario]:
    error = ModelError(viscous=args.viscous, coulomb=args.coulomb, payload=args.payload)
    return [Scenario("TwoLinkISS-v0", "TwoLinkISS-v0", {}, False),
            Scenario("TwoLinkISSFull-v0", "TwoLinkISSFull-v0", {}, False),
            Scenario("TwoLinkISS-v0 + model error + noise", "TwoLinkISS-v0",
                     {"model_error": error, "noise_std": args.noise_std}, True)]


def learner_and_env(method: str, sc: Scenario, args: Args, seed: int):
    """The learner and the environment it learns on (model-based ones get their identifier)."""
    kwargs = dict(sc.kwargs)
    if method == "xswap-gradient":
        env = gym.make(sc.env_id, adaptation=XSwapping(law="gradient", gain=args.gradient_gain), **kwargs)
        return agents.OnlineIdentifier(env.action_space), env
    if method == "xswap-ls":
        env = gym.make(sc.env_id, adaptation=XSwapping(law="least_squares", gain=args.ls_gain), **kwargs)
        return agents.OnlineIdentifier(env.action_space), env
    if method == "batch-ls":
        env = gym.make(sc.env_id, adaptation=XSwapping(law="filters"), record_trajectory=True, **kwargs)
        return agents.BatchLeastSquares(env.action_space), env
    env = gym.make(sc.env_id, **kwargs)
    return agents.make(method, env.action_space, seed=seed), env


def eval_costs(sc: Scenario, estimates: np.ndarray) -> np.ndarray:
    """J of a plain trial (fixed estimate, no noise, the scenario's plant) at each estimate."""
    kwargs = {k: v for k, v in sc.kwargs.items() if k != "noise_std"}
    env = gym.make(sc.env_id, **kwargs).unwrapped
    env.reset(seed=0)
    return np.array([env.simulate(e)["J"] for e in estimates])


def excitation(sc: Scenario) -> dict:
    """Condition numbers of the Gram matrices of the filtered and the raw regressor over one trial
    at the truth (on the reference, nominal plant) and at theta_hat = 0 (the scenario's plant)."""
    out = {}
    base = gym.make(sc.env_id).unwrapped
    truth = base.true_theta
    for label, theta, kwargs in (("reference", truth, {}),
                                 ("theta=0", np.zeros_like(truth), {k: v for k, v in sc.kwargs.items()
                                                                    if k == "model_error"})):
        env = gym.make(sc.env_id, adaptation=XSwapping(law="filters"), record_trajectory=True, **kwargs).unwrapped
        env.reset(seed=0)
        info = env.simulate(theta, record=True)
        traj = info["trajectory"]
        t = traj["t"]
        w = np.zeros(t.size)
        w[:-1] += 0.5 * np.diff(t)
        w[1:] += 0.5 * np.diff(t)
        reg = traj["filtered_regressor"]
        gram = np.einsum("t,tik,til->kl", w, reg, reg)
        xi = np.stack([traj["q"][:, 0], traj["q_dot"][:, 0], traj["q"][:, 1], traj["q_dot"][:, 1]], axis=1)
        Q = np.array([env.iss_spec.system.evaluate(x, tt)[2] for x, tt in zip(xi, t)])
        phi = np.einsum("kij,tj->tik", env.iss_spec.basis, Q)
        raw = np.einsum("t,tik,til->kl", w, phi, phi)
        for name, G in (("filtered", gram), ("raw", raw)):
            eig = np.linalg.eigvalsh(G)
            out[f"{name}_{label}"] = float(eig[-1] / eig[0])
            out[f"{name}_{label}_eig"] = eig.tolist()
    return out


def cost_floor(sc: Scenario, points: int) -> dict:
    """The smallest J_eval on a points x points grid of the box (2 parameters only): how low any
    fixed estimate can bring J on this plant."""
    env = gym.make(sc.env_id, **{k: v for k, v in sc.kwargs.items() if k != "noise_std"}).unwrapped
    if env.iss_spec.n_parameters != 2:
        return {}
    grid = np.linspace(-1.0, 1.0, points)
    best = min((env.simulate([a, b])["J"], a, b) for a in grid for b in grid)
    return {"J_floor": float(best[0]), "argmin": [float(best[1]), float(best[2])], "points": points}


def run_one(method: str, sc: Scenario, args: Args, seed: int) -> dict:
    learner, env = learner_and_env(method, sc, args, seed)
    truth = env.unwrapped.true_theta  # reporting only
    t0 = time.perf_counter()
    history = agents.run(learner, env, args.trials, seed=seed)
    seconds = time.perf_counter() - t0
    learner.close()
    J_eval = eval_costs(sc, history.estimates)
    return dict(method=method, scenario=sc.name, seed=seed, estimates=history.estimates,
                error=np.linalg.norm(history.estimates - truth, axis=1), cost=history.costs, J_eval=J_eval,
                J_eval0=float(eval_costs(sc, np.zeros((1, len(truth))))[0]), seconds=seconds, truth=truth)


def first(values: np.ndarray, level: float) -> int | None:
    """1-based number of trials after which values <= level first, or None."""
    hits = np.flatnonzero(values <= level)
    return int(hits[0]) + 1 if hits.size else None


def summarise(runs: list[dict]) -> list[dict]:
    """Per (scenario, method): medians over seeds."""
    rows = []
    for key in dict.fromkeys((r["scenario"], r["method"]) for r in runs):
        group = [r for r in runs if (r["scenario"], r["method"]) == key]
        err = np.median([r["error"] for r in group], axis=0)
        J = np.median([r["J_eval"] for r in group], axis=0)
        J0 = group[0]["J_eval0"]
        rows.append(dict(scenario=key[0], method=key[1], seeds=len(group), trials=len(err),
                         final_estimate=np.median([r["estimates"][-1] for r in group], axis=0).tolist(),
                         error_1=float(err[0]), error_final=float(err[-1]), J_eval0=J0,
                         J_eval_1=float(J[0]), J_eval_final=float(J[-1]), best_J_eval=float(J.min()),
                         to_error_005=first(err, 0.05), to_J_1pct=first(J, 0.01 * J0),
                         seconds=float(np.median([r["seconds"] for r in group]))))
    return rows


def row_of(rows: list[dict], scenario: str, method: str) -> dict | None:
    return next((r for r in rows if r["scenario"] == scenario and r["method"] == method), None)


def never(value) -> str:
    return "never" if value is None else str(value)


def claims(rows: list[dict], exc: dict, names: list[str], floor: dict) -> list[dict]:
    v0, full, err = names
    out = []
    for sc in (v0, full):
        ls, bls = row_of(rows, sc, "xswap-ls"), row_of(rows, sc, "batch-ls")
        if ls is None or bls is None:
            continue
        cond = exc[sc]["filtered_reference"]
        separated = ls["error_final"] <= 0.05 or bls["error_1"] <= 0.05
        gradient = row_of(rows, sc, "xswap-gradient")
        out.append(dict(
            claim=f"{sc}: X-swapping cannot separate the parameters acting on one output (paper, Remark 1 and "
                  "the two-link example)",
            holds=not separated,
            evidence=f"Gram matrix of the filtered regressor along the reference: condition number {cond:.3g} "
                     f"(raw regressor {exc[sc]['raw_reference']:.3g}): persistently exciting. Estimate error "
                     f"after 1 trial: batch LS {bls['error_1']:.2g}; after {ls['trials']}: X-swapping LS "
                     f"{ls['error_final']:.2g}, gradient "
                     f"{gradient['error_final'] if gradient else float('nan'):.2g}"))
    for sc in (v0, full):
        bls = row_of(rows, sc, "batch-ls")
        mf = [row_of(rows, sc, m) for m in ("mes", "gpucb", "best")]
        mf = [r for r in mf if r is not None]
        if bls is None or not mf:
            continue
        best_mf = min(mf, key=lambda r: r["to_J_1pct"] or 10**9)
        out.append(dict(
            claim=f"{sc}, exact model: model-based identification needs fewer trials than model-free learning",
            holds=(bls["to_J_1pct"] or 10**9) < (best_mf["to_J_1pct"] or 10**9),
            evidence=f"trials to J_eval <= 1% of J(0): batch LS {never(bls['to_J_1pct'])}, X-swapping LS "
                     f"{never(row_of(rows, sc, 'xswap-ls')['to_J_1pct'] if row_of(rows, sc, 'xswap-ls') else None)}, "
                     + ", ".join(f"{r['method']} {never(r['to_J_1pct'])}" for r in mf)))
    mb = [row_of(rows, err, m) for m in MODEL_BASED]
    mf = [row_of(rows, err, m) for m in ("mes", "gpucb", "best")]
    mb, mf = [r for r in mb if r is not None], [r for r in mf if r is not None]
    if mb and mf:
        best_mb = min(mb, key=lambda r: r["J_eval_final"])
        best_mf = min(mf, key=lambda r: r["J_eval_final"])
        out.append(dict(
            claim=f"{err}: with model error the model-free learners reach a lower J than the model-based estimates",
            holds=best_mf["J_eval_final"] < best_mb["J_eval_final"],
            evidence=f"final J_eval (median over seeds): best model-free {best_mf['method']} "
                     f"{best_mf['J_eval_final']:.3g}, best model-based {best_mb['method']} "
                     f"{best_mb['J_eval_final']:.3g} "
                     f"(ratio {best_mb['J_eval_final'] / max(best_mf['J_eval_final'], 1e-300):.3g}); J(0) = "
                     f"{best_mf['J_eval0']:.3g}; lowest J over a {floor.get('points')}^2 grid of the box "
                     f"{floor.get('J_floor', float('nan')):.3g} at "
                     f"({', '.join(f'{v:.2f}' for v in floor.get('argmin', []))}); "
                     "the model-based estimates: "
                     + ", ".join(f"{r['method']} ({', '.join(f'{v:.3f}' for v in r['final_estimate'])})" for r in mb)))
    return out


def markdown(rows: list[dict], claim_list: list[dict], exc: dict, args: Args, seconds: float,
             heading: bool = True, with_claims: bool = True) -> str:
    """The summary: the methods' table, the excitation table, then (``with_claims``) the claims."""
    lines = ["# Model-based against model-free", "", f"machine: {machine_line()}; run time {seconds:.0f} s", ""] \
        if heading else []
    lines.append(markdown_table(
        ["scenario", "method", "seeds", "final estimate", "error after 1", "error final", "J_eval final",
         "trials to error <= 0.05", "trials to J_eval <= 1% J(0)", "s per run"],
        [[r["scenario"], r["method"], r["seeds"], "(" + ", ".join(f"{v:.3f}" for v in r["final_estimate"]) + ")",
          f"{r['error_1']:.2g}", f"{r['error_final']:.2g}", f"{r['J_eval_final']:.3g}", never(r["to_error_005"]),
          never(r["to_J_1pct"]), f"{r['seconds']:.1f}"] for r in rows]))
    lines += ["", markdown_table(
        ["scenario", "cond. Gram filtered (reference)", "cond. Gram raw (reference)",
         "cond. Gram filtered (theta_hat = 0)"],
        [[name, f"{e['filtered_reference']:.3g}", f"{e['raw_reference']:.3g}", f"{e['filtered_theta=0']:.3g}"]
         for name, e in exc.items()])]
    if with_claims:
        lines += ["", claims_table(claim_list)]
    return "\n".join(lines) + "\n"


def figure(runs: list[dict], names: list[str], path: Path, page: ResultsPage | None = None) -> Path:
    """Row 1: theta_hat_1, theta_hat_2 over trials on TwoLinkISS-v0 (truth dashed); row 2: J_eval over trials,
    log scale, on TwoLinkISS-v0 and with model error (median over seeds)."""
    fig, axes = plots.new_figure(11.0, 7.0, rows=2, cols=2)
    v0, _, err = names
    for method in dict.fromkeys(r["method"] for r in runs):
        group = [r for r in runs if r["scenario"] == v0 and r["method"] == method]
        if group:
            est = group[0]["estimates"]
            k = np.arange(1, len(est) + 1)
            for i in range(2):
                axes[0, i].plot(k, est[:, i], lw=1.3, label=method)
        for col, sc in ((0, v0), (1, err)):
            group = [r for r in runs if r["scenario"] == sc and r["method"] == method]
            if group:
                J = np.median([r["J_eval"] for r in group], axis=0)
                axes[1, col].semilogy(np.arange(1, len(J) + 1), np.maximum(J, 1e-16), lw=1.3, label=method)
    truth = next(r["truth"] for r in runs if r["scenario"] == v0)
    for i in range(2):
        axes[0, i].axhline(truth[i], color="k", ls="--", lw=1.0, label=f"true D{i + 1}")
        axes[0, i].set_ylabel(plots.unit_label(f"theta_hat_{i + 1}", "1/(kg m^2)"))
        axes[0, i].set_title(f"{v0}: estimate theta_hat_{i + 1} after each trial")
    axes[1, 0].set_title(f"{v0}: J at the estimate (plain trial)")
    axes[1, 1].set_title("model error + noise: J at the estimate (median of seeds)")
    for ax in axes.ravel():
        ax.set_xlabel("trial")
        ax.grid(True, which="both", alpha=0.3)
    axes[1, 0].set_ylabel("J_eval [rad^2 s, weighted]")
    axes[0, 0].legend(fontsize=7)
    axes[1, 1].legend(fontsize=7)
    return plots.save(fig, path, page, "estimates and J at the estimate against trials, every method")


def write_csv(runs: list[dict], path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["scenario", "method", "seed", "trial", "cost", "J_eval", "error", "estimate"])
        for r in runs:
            for k in range(len(r["cost"])):
                w.writerow([r["scenario"], r["method"], r["seed"], k + 1, r["cost"][k], r["J_eval"][k], r["error"][k],
                            " ".join(f"{v:.6g}" for v in r["estimates"][k])])


def main(args: Args, argv: list[str] | None = None) -> None:
    page = ResultsPage("Model-based against model-free: measured", __file__, argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    unknown = sorted(set(args.methods) - set(METHODS))
    if unknown:
        raise SystemExit(f"unknown methods {unknown}; known: {list(METHODS)}")
    t0 = time.perf_counter()
    scs = scenarios(args)
    names = [s.name for s in scs]
    exc = {s.name: excitation(s) for s in scs}
    floor = cost_floor(scs[2], args.floor_points)
    jobs = [Job((sc.name, method, int(seed)), run_one, (method, sc, args, int(seed))) for sc in scs
            for method in args.methods for seed in (args.seeds if sc.noisy else args.seeds[:1])]  # seeded per run
    runs = list(run_jobs(jobs, args).values())
    rows = summarise(runs)
    claim_list = claims(rows, exc, names, floor)
    seconds = time.perf_counter() - t0
    text = markdown(rows, claim_list, exc, args, seconds)
    page.add(f"{args.trials} trials per run ({len(args.seeds)} seeds in the noisy scenario, "
             "where the cost noise is the "
             "only randomness). Errors are to the nominal truth; `J_eval` is the cost of a plain trial (no adaptation, "
             "no noise, the scenario's plant) at the learner's estimate after that trial; model error: "
             f"`ModelError(viscous={args.viscous:g}, coulomb={args.coulomb:g}, payload={args.payload:g})` "
             f"(N m s/rad, N m, kg) and `noise_std = {args.noise_std:g}`. The methods are described in "
             "[Model-based against model-free](../../guide/model-based.md).")
    page.add(markdown(rows, claim_list, exc, args, seconds, heading=False, with_claims=False))
    page.verdict(claims_verdict(claim_list))
    figure(runs, names, out / "model_based_vs_model_free.png", page)
    page.write(out, args.page)
    write_csv(runs, out / "trials.csv")
    (out / "summary.json").write_text(json.dumps(dict(rows=rows, claims=claim_list, excitation=exc, floor=floor,
                                                      args=dataclasses.asdict(args), seconds=seconds), indent=2))
    (out / "summary.md").write_text(text)
    print(text)
    print(f"summary, trials.csv, the figure and the results page (index.md, run {page.run_id}) in {out}/")


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
