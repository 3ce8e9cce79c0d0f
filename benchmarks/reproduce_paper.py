"""Reproduce the paper's two experiments on TwoLinkISS-v0: MES and GP-UCB with the paper's settings.

For each learner it writes, into ``--out``, the paper's figures as PNG files (cost over learning
iterations; theta_hat_1 and theta_hat_2 over iterations with the true values marked; q1 against q1_ref and
q1_dot against q1_dot_ref before learning, theta_hat = 0, and with the learned estimate), and a
summary (``summary.md``, ``summary.json``): final estimates and errors, J before and after,
iterations to reach 5% and 1% of the initial cost, and, claim by claim, whether the paper's
qualitative findings hold; and the run's results page (``index.md``: the summary and the
figures, with the command, date, machine and run id; ``--page DIR`` copies it there).

    python benchmarks/reproduce_paper.py --out results/paper        # about 15 s
    python benchmarks/reproduce_paper.py --page docs/measured/paper  # and update the documentation's page
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import plots
from common import (
    CommonArgs,
    ResultsPage,
    arg,
    claims_table,
    claims_verdict,
    machine_line,
    make_env,
    page_field,
    parse_args,
    seed_arg,
)

import agents
import iac_gym  # noqa: F401


@dataclasses.dataclass
class Args(CommonArgs):
    out: str = arg("results/paper", "output folder (results/ is git-ignored)")
    mes_iterations: int = arg(300, "MES learning iterations", low=1)
    gpucb_iterations: int = arg(60, "GP-UCB learning iterations", low=1)
    seed: int = seed_arg("seed of env.reset (the measurement noise; both learners are deterministic)")
    page: str = page_field()


def first_at_or_below(values: np.ndarray, level: float) -> int | None:
    """The first iteration (1-based: iteration k is the k-th trial) with value <= level, or None."""
    hits = np.flatnonzero(values <= level)
    return int(hits[0]) + 1 if hits.size else None


def settling_iteration(series: np.ndarray, target: float, tol: float) -> int | None:
    """The first iteration k (1-based) from which |series - target| <= tol for good, or None;
    ``series[k - 1]`` is the value after the k-th trial."""
    outside = np.flatnonzero(np.abs(series - target) > tol)
    if outside.size == 0:
        return 1
    k = int(outside[-1]) + 2
    return k if k <= len(series) else None


def run_learner(name: str, agent, env, n: int, seed: int, truth: np.ndarray, out: Path,
                page: ResultsPage | None = None) -> dict:
    history = agents.run(agent, env, n, seed=seed, progress=True)
    base = env.unwrapped
    before = base.simulate(np.zeros(2), record=True)
    after = base.simulate(history.estimates[-1], record=True)
    J0 = before.get("J_noiseless", before["J"])
    J1 = after.get("J_noiseless", after["J"])
    label = {"mes": "MES", "gpucb": "GP-UCB"}[name]
    files = [
        plots.cost_curve(history.costs, f"{label}: cost over learning iterations", out / f"{name}_cost.png",
                         page=page),
        plots.estimate_curves(history.estimates, truth, f"{label}: estimates over learning iterations",
                              out / f"{name}_estimates.png", actions=history.actions if name == "mes" else None,
                              page=page),
        plots.tracking(before["trajectory"], after["trajectory"],
                       ("before learning (theta_hat = 0)",
                        f"after learning (theta_hat = {np.round(history.estimates[-1], 3)})"),
                       f"{label}: first joint before and after learning", out / f"{name}_tracking.png", page=page),
    ]
    return {
        "iterations": n,
        "final_estimate": history.estimates[-1].tolist(),
        "estimate_error": float(np.linalg.norm(history.estimates[-1] - truth)),
        "estimate_error_per_parameter": np.abs(history.estimates[-1] - truth).tolist(),
        "J_before": J0,
        "J_after": J1,
        "iterations_to_5pct": first_at_or_below(history.costs, 0.05 * history.costs[0]),
        "iterations_to_1pct": first_at_or_below(history.costs, 0.01 * history.costs[0]),
        "max_abs_e1_before": float(before["max_abs_e"][0]),
        "max_abs_e1_after": float(after["max_abs_e"][0]),
        "settling_iteration_within_0.05": [settling_iteration(history.estimates[:, i], truth[i], 0.05)
                                           for i in range(2)],
        "late_dither_peak_to_peak": np.ptp(history.actions[-50:], axis=0).tolist(),
        "figures": [f.name for f in files],
        "_history": history,
    }


def claims(results: dict, mes_a: np.ndarray) -> list[dict]:
    mes, gp = results["mes"], results["gpucb"]
    s1, s2 = mes["settling_iteration_within_0.05"]
    out = [
        dict(claim="MES: theta_hat_1 converges faster than theta_hat_2",
             holds=s1 is not None and (s2 is None or s1 < s2),
             evidence=f"settles within 0.05 of the truth at iteration {never(s1)} (theta_hat_1) and {never(s2)} "
                      "(theta_hat_2)"),
        dict(claim="MES keeps a permanent dither oscillation",
             holds=bool(np.all(np.array(mes["late_dither_peak_to_peak"]) >= mes_a)),
             evidence=f"peak-to-peak of the applied estimates over the last 50 iterations "
                      f"{np.round(mes['late_dither_peak_to_peak'], 3).tolist()} "
                      f"(dither amplitudes a = {mes_a.tolist()})"),
        dict(claim="GP-UCB estimates the uncertainties well (no permanent dither)",
             holds=gp["estimate_error"] <= 0.05,
             evidence=f"final error {gp['estimate_error']:.3g} vs MES {mes['estimate_error']:.3g}; "
                      f"GP-UCB's estimate is its posterior-mean minimiser, without dither"),
    ]
    for name, r in results.items():
        out.append(dict(claim=f"{name.upper()}: tracking is recovered after learning",
                        holds=(r["J_after"] <= 0.01 * r["J_before"]
                               and r["max_abs_e1_after"] <= 0.1 * r["max_abs_e1_before"]),
                        evidence=f"J {r['J_before']:.3g} -> {r['J_after']:.3g}; max |e1| "
                                 f"{r['max_abs_e1_before']:.3g} -> {r['max_abs_e1_after']:.3g} rad"))
    return out


def never(value: int | None) -> str:
    """An iteration count for the summary table: ``never`` where it was not reached (None)."""
    return "never" if value is None else str(value)


def markdown(results: dict, claim_list: list[dict], args: Args, heading: bool = True, with_claims: bool = True) -> str:
    """The summary: the learners' table, then (``with_claims``) the paper's findings."""
    lines = [f"# Paper reproduction (TwoLinkISS-v0, noise_std = {args.noise_std})", "",
             f"machine: {machine_line()}", ""] if heading else []
    lines += ["| learner | iterations | final estimate | error | J before | J after | to 5% of J(0) | to 1% of J(0) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, r in results.items():
        est = ", ".join(f"{v:.4f}" for v in r["final_estimate"])
        lines.append(f"| {name} | {r['iterations']} | ({est}) | {r['estimate_error']:.2e} | {r['J_before']:.3g} | "
                     f"{r['J_after']:.3g} | {never(r['iterations_to_5pct'])} | {never(r['iterations_to_1pct'])} |")
    if with_claims:
        lines += ["", claims_table(claim_list, FINDING)]
    return "\n".join(lines) + "\n"


FINDING = "paper's finding"


def verdict(results: dict, claim_list: list[dict]) -> str:
    """The findings that hold, the learners' final errors, then the findings' table."""
    head, table = claims_verdict(claim_list, "of the paper's findings", FINDING).split("\n\n", 1)
    errors = ", ".join(f"{name.upper().replace('GPUCB', 'GP-UCB')} ends {r['estimate_error']:.2e} from the truth "
                       f"after {r['iterations']} iterations" for name, r in results.items())
    return f"{head} {errors[0].upper()}{errors[1:]}.\n\n{table}"


def main(args: Args, argv: list[str] | None = None) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    page = ResultsPage(f"The paper's experiment (TwoLinkISS-v0, noise_std = {args.noise_std})", __file__, argv)
    env = make_env(args)
    truth = np.array(env.unwrapped.true_theta)  # reporting only
    mes = agents.MES(env.action_space)  # the paper's a, omega, t_f, x(0) = 0
    page.add(f"MES ({args.mes_iterations} iterations) and GP-UCB ({args.gpucb_iterations} iterations) with the "
             "paper's settings on `TwoLinkISS-v0`, true (D1, D2) = (0.3, 0.6), starting from theta_hat = 0. "
             "J(0) is the cost of the first trial; an iteration is one closed-loop trial, counted from 1, in the "
             "tables as in the figures.")
    tables_at = len(page.parts)  # the tables go before the figures, which the runs add
    results = {"mes": run_learner("mes", mes, env, args.mes_iterations, args.seed, truth, out, page),
               "gpucb": run_learner("gpucb", agents.GPUCB(env.action_space), env, args.gpucb_iterations,
                                    args.seed, truth, out, page)}
    claim_list = claims(results, np.asarray(mes.a_, dtype=float))
    for r in results.values():
        r.pop("_history")
    (out / "summary.json").write_text(json.dumps(dict(results=results, claims=claim_list,
                                                      args=dataclasses.asdict(args)), indent=2))
    text = markdown(results, claim_list, args)
    (out / "summary.md").write_text(text)
    page.add(markdown(results, claim_list, args, heading=False, with_claims=False), at=tables_at)
    page.verdict(verdict(results, claim_list))
    page.write(out, args.page)
    print(text)
    print(f"figures, summary and results page (index.md, run {page.run_id}) in {out}/")


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
