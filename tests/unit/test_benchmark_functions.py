"""The benchmarks' own bookkeeping, unit by unit: the resume key, the trials-to-target count.

No trial runs: the learning runs and the environment fingerprint are replaced by stand-ins.
"""

from __future__ import annotations

import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import compare_agents  # noqa: E402
import learner_overhead  # noqa: E402
import learner_suite  # noqa: E402
import model_based_vs_model_free  # noqa: E402

# ---- learner_suite: a finished run is reused only while the learner's code is unchanged ----------

@pytest.fixture
def suite_in(tmp_path, monkeypatch):
    """learner_suite reading its learners' sources from a copy of agents/ under tmp_path, with a
    stand-in for the learning run (it counts its calls) and for the environment fingerprint."""
    shutil.copytree(ROOT / "agents", tmp_path / "agents", ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(learner_suite, "ROOT", tmp_path)
    monkeypatch.setattr(learner_suite, "env_fingerprint", lambda config: [1.0, 2.0])
    calls = []

    def run_once(config, learner, seed):
        calls.append((learner, seed))
        return {"error": [float(len(calls))]}

    monkeypatch.setattr(learner_suite, "run_once", run_once)
    return tmp_path, calls


def test_code_version_follows_every_file_of_agents(suite_in):
    root, _ = suite_in
    before = learner_suite.code_version("best")
    assert learner_suite.code_version("best") == before  # deterministic
    for path in sorted((root / "agents").glob("*.py"))[:3]:
        path.write_text(path.read_text() + "\n# edited\n")
        after = learner_suite.code_version("best")
        assert after != before, path.name
        before = after


def test_editing_agents_makes_a_finished_run_rerun(suite_in):
    root, calls = suite_in
    out = root / "out"
    args = learner_suite.Args(configs=["default"], learners=["best"], seeds=[0], n_jobs=1)
    run = lambda: learner_suite.run_all(args, out)[("default", "best")][0]  # noqa: E731
    first = run()
    assert run() == first  # resumed
    assert len(calls) == 1
    quadgp = root / "agents" / "quadgp.py"
    quadgp.write_text(quadgp.read_text().replace("MAX_STARTS = ", "MAX_STARTS = 0 + ", 1))
    again = run()
    assert len(calls) == 2 and again != first  # the stored result was stale: rerun
    assert run() == again
    assert len(calls) == 2


def test_the_bound_table_judges_the_median_against_twice_the_bound(monkeypatch, capsys):
    # A stand-in bound (1e-3 / sqrt(n)) and two seeds' errors: at 50 trials the median is 2.5x
    # the bound (not met), at 100 1.5x (met); below 50 trials no verdict.
    bound = [1e-3 / np.sqrt(n) for n in range(1, 101)]
    monkeypatch.setattr(learner_suite, "reference_bound", lambda name: {"sigma": 1e-3, "eigenvalues": [5.0, 7.0],
                                                                        "radius": 0.1, "median": bound})
    errors = np.full(100, 1.0)
    errors[49], errors[99] = 2.5 * bound[49], 1.5 * bound[99]
    runs = [{"error": errors.tolist()}, {"error": errors.tolist()}]
    args = learner_suite.Args(configs=["default", "noise-0.01"], learners=["best"], seeds=[0, 1])
    learner_suite.bounds(args, {("noise-0.01", "best"): runs, ("default", "best"): runs})
    printed = capsys.readouterr().out.splitlines()
    lines = {line.split(" | ")[4]: line for line in printed if line.startswith("| noise-0.01")}
    assert set(lines) == {"10", "15", "20", "50", "100"}  # the noisy configuration only, every budget
    assert lines["50"].endswith("| 2.5 | NOT MET |") and lines["100"].endswith("| 1.5 | met |")
    assert lines["20"].endswith(" |  |")


def test_the_targets_compare_medians_and_worst_seeds_at_every_budget(capsys):
    # best: worst seed 0.5 at 10 trials (the peer's worst 0.2: not met), 0.01 at 15 (0.1: met), 1e-3
    # at 20 (0.05: met); medians 0.255 (peer 0.15: not met), 5.5e-3 (0.075: met), 1e-3 (0.05: met)
    def runs(errors_by_trial):
        out = []
        for seed_errors in zip(*errors_by_trial):
            error = np.full(20, 1e-3)
            error[9], error[14] = seed_errors[0], seed_errors[1]
            out.append({"error": error.tolist(), "model_error": {str(k): None for k in (10, 15, 20)}})
        return out

    results = {("default", "best"): runs([(0.5, 0.01), (0.01, 0.001)]),
               ("default", "gp_minimize"): runs([(0.2, 0.1), (0.1, 0.05)])}
    for peer_run in results[("default", "gp_minimize")]:  # the peer at 20 trials: 0.05 on both seeds
        peer_run["error"][19] = 0.05
    args = learner_suite.Args(configs=["default"], learners=["best", "gp_minimize"], seeds=[0, 1])
    outcomes = learner_suite.targets(args, results)
    rows = {line.split(" | ")[1]: line.strip("| ").split(" | ") for line in capsys.readouterr().out.splitlines()
            if line.startswith("| default | ")}
    assert sorted(rows, key=int) == ["10", "15", "20"]
    assert rows["10"][2:] == ["2.6e-01 / 5.0e-01", "1.5e-01 (gp_minimize (best observed))", "NOT MET",
                              "2.0e-01 (gp_minimize (best observed))", "NOT MET"]
    assert rows["15"][4] == "met" and rows["15"][6] == "met" and rows["15"][5].startswith("1.0e-01")
    assert rows["20"][4] == "met" and rows["20"][6] == "met"
    assert [(kind, k, met) for kind, _, k, met in outcomes if kind in ("median", "worst")] == [
        ("median", 10, False), ("worst", 10, False), ("median", 15, True), ("worst", 15, True),
        ("median", 20, True), ("worst", 20, True)]


def test_long_budget_ratios_are_geometric_means_over_the_noisy_configurations_longer_budgets():
    """Two seeds at 50 and 100 trials: the ablated learner's median and worst over `best`'s, by hand."""
    def runs(at_50, at_100):
        out = []
        for a, b in zip(at_50, at_100):
            error = [1.0] * 100
            error[49], error[99] = a, b
            out.append({"error": error})
        return out

    results = {("noise-0.01", "best"): runs([1e-3, 4e-3], [1e-4, 2e-4]),
               ("noise-0.01", "best-no-centre"): runs([2e-3, 4e-3], [4e-4, 8e-4]),
               ("default", "best-no-centre"): runs([9.0, 9.0], [9.0, 9.0])}  # noiseless: no longer budgets
    median = math.sqrt((3e-3 / 2.5e-3) * (6e-4 / 1.5e-4))
    worst = math.sqrt((4e-3 / 4e-3) * (8e-4 / 2e-4))
    assert learner_suite.long_budget_ratios(results, "best-no-centre", ["noise-0.01", "default"]) == (
        f"{median:.2f} / {worst:.2f} (2 rows)")
    assert learner_suite.long_budget_ratios(results, "best-no-centre", ["default"]) == ""


# ---- model_based_vs_model_free: the number of trials until a target is reached -------------------

def trials_until(values, level):
    """Reference: walk the trials one by one, counting them, until a value is at most level."""
    count = 0
    for value in values:
        count += 1
        if value <= level:
            return count
    return None


def test_first_counts_the_trials_until_the_target():
    rng = np.random.default_rng(0)
    for _ in range(200):
        values = rng.uniform(0.0, 1.0, int(rng.integers(1, 12)))
        level = float(rng.uniform(0.0, 0.5))
        assert model_based_vs_model_free.first(values, level) == trials_until(values, level)
    assert model_based_vs_model_free.first(np.array([0.2]), 0.2) == 1  # reached on the first trial
    assert model_based_vs_model_free.first(np.array([0.3, 0.25]), 0.2) is None


def test_summary_reports_the_trials_to_the_targets():
    rng = np.random.default_rng(1)
    n = 8
    runs = [dict(scenario="s", method="m", error=rng.uniform(0.0, 0.2, n), J_eval=rng.uniform(0.0, 0.1, n),
                 J_eval0=1.0, estimates=np.zeros((n, 2)), seconds=1.0) for _ in range(3)]
    (row,) = model_based_vs_model_free.summarise(runs)
    err = np.median([r["error"] for r in runs], axis=0)
    J = np.median([r["J_eval"] for r in runs], axis=0)
    assert row["to_error_005"] == trials_until(err, 0.05)
    assert row["to_J_1pct"] == trials_until(J, 0.01)


@pytest.mark.parametrize("power", [1.0, 2.0, 3.0])
def test_the_growth_exponent_of_a_power_law_is_its_power(power):
    n = np.arange(1, 501, dtype=float)
    times = 1e-3 * n**power * (1 + 0.05 * np.sin(n))  # a little ripple, as refits make
    assert learner_overhead.growth_exponent(times) == pytest.approx(power, abs=0.05)


# ---- compare_agents: GP-UCB's final error on a grid through the truth is rounding, and says so ---

def test_the_page_says_when_the_truth_is_a_point_of_gp_ucbs_grid():
    from gymnasium import spaces

    box = spaces.Box(-1.0, 1.0, (2,), np.float32)  # the paper's arm: spacing 0.02, (0.3, 0.6) on the grid
    note = compare_agents.grid_note(["best", "gpucb"], box, [0.3, 0.6], 100)
    assert "the truth [0.3, 0.6] is one of them (1.24e-16 away" in note and "0.0141" in note, note
    assert compare_agents.grid_note(["best", "gpucb"], box, [0.301, 0.6], 100) == ""  # between grid points
    assert compare_agents.grid_note(["best", "mes"], box, [0.3, 0.6], 100) == ""  # no GP-UCB
