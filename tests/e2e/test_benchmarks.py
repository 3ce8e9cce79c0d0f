"""The benchmark scripts end to end on tiny budgets: the files they promise, and resuming."""

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import agents
import iac_gym  # noqa: F401

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"
sys.path.insert(0, str(BENCH))
from common import read_run_id  # noqa: E402

TRUTH = np.array([0.3, 0.6])  # TwoLinkISS-v0's default true_theta


def script(name: str, *args: str) -> str:
    out = subprocess.run([sys.executable, str(BENCH / name), *args], capture_output=True, text=True, cwd=BENCH)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def assert_png(path: Path) -> None:
    import matplotlib.image

    img = matplotlib.image.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300 and img.std() > 0.01


def test_reproduce_paper(tmp_path):
    """With the paper's settings (MES 300 iterations, GP-UCB 60) every claim holds, and the
    numbers behind the claims agree with the environment and an independent MES run."""
    stdout = script("reproduce_paper.py", "--out", str(tmp_path))
    for name in ("mes", "gpucb"):
        for fig in ("cost", "estimates", "tracking"):
            assert_png(tmp_path / f"{name}_{fig}.png")
    summary = json.loads((tmp_path / "summary.json").read_text())
    results = summary["results"]
    assert set(results) == {"mes", "gpucb"}
    assert results["mes"]["iterations"] == 300 and results["gpucb"]["iterations"] == 60
    failed = [c for c in summary["claims"] if c["holds"] is not True]
    assert len(summary["claims"]) == 5 and not failed, failed
    env = gym.make("TwoLinkISS-v0").unwrapped
    before = env.simulate(np.zeros(2))
    for name, r in results.items():
        est = np.array(r["final_estimate"])
        after = env.simulate(est)
        assert r["estimate_error"] == pytest.approx(np.linalg.norm(est - TRUTH), rel=1e-12)
        assert r["J_before"] == pytest.approx(before["J"], rel=1e-12)
        assert r["J_after"] == pytest.approx(after["J"], rel=1e-12)
        assert r["max_abs_e1_after"] == pytest.approx(after["max_abs_e"][0], rel=1e-12)
        # The claim "tracking is recovered", by its definition: J down 100x, max |e1| down 10x.
        assert after["J"] <= 0.01 * before["J"] and after["max_abs_e"][0] <= 0.1 * before["max_abs_e"][0]
    assert results["gpucb"]["estimate_error"] <= 0.05
    mes = agents.run(agents.MES(env.action_space), gym.make("TwoLinkISS-v0"), 300, seed=0)
    np.testing.assert_allclose(mes.estimates[-1], results["mes"]["final_estimate"], rtol=1e-12)
    # 1-based: the first iteration (trial) whose estimate and all later ones are within 0.05
    settled = [int(np.flatnonzero(np.abs(mes.estimates[:, i] - TRUTH[i]) > 0.05)[-1]) + 2 for i in range(2)]
    assert results["mes"]["settling_iteration_within_0.05"] == settled and settled[0] < settled[1] < 300
    ptp = np.ptp(mes.actions[-50:], axis=0)
    np.testing.assert_allclose(results["mes"]["late_dither_peak_to_peak"], ptp, rtol=1e-6)
    assert np.all(ptp >= [0.1, 0.05])  # the dither amplitudes a: the oscillation is permanent
    md = (tmp_path / "summary.md").read_text()
    assert "| mes | 300 |" in md and "| gpucb | 60 |" in md and "| NO |" not in md and md in stdout


def table_cells(table: str) -> dict[str, list[str]]:
    """The comparison table's cells by learner."""
    rows = [line.split("|")[1:-1] for line in table.splitlines() if line.startswith("| ") and "---" not in line]
    return {r[0].strip(): [c.strip() for c in r[1:]] for r in rows[1:]}


def numbers(cell: str) -> list[float]:
    """median, q25, q75 of a cell ("never" is inf); the seed count of trial cells is dropped."""
    cell = re.sub(r"\(\d+/\d+\)", "", cell)
    values = [np.inf if v == "never" else float(v) for v in re.findall(r"never|[-+.\de]+", cell)]
    return values * 3 if len(values) == 1 else values  # "never (0/2)": all three never


def check_table_against_trials(table: str, rows: list[dict], J0: float) -> None:
    """Every cell of the table recomputed from the per-trial CSV (and the CSV's errors from its estimates)."""
    cells = table_cells(table)
    for agent in {r["agent"] for r in rows}:
        per_seed = {}
        for r in rows:
            if r["agent"] == agent:
                per_seed.setdefault(r["seed"], []).append(r)
        metrics = {k: [] for k in ("to_1pct", "to_005", "final", "best", "regret", "seconds")}
        for seed_rows in per_seed.values():
            seed_rows.sort(key=lambda r: int(r["trial"]))
            cost = np.array([float(r["cost"]) for r in seed_rows])
            est = np.array([[float(r["estimate_1"]), float(r["estimate_2"])] for r in seed_rows])
            err = np.linalg.norm(est - TRUTH, axis=1)
            np.testing.assert_allclose([float(r["estimate_error"]) for r in seed_rows], err, rtol=1e-12)
            first = lambda hits: next((k + 1 for k, h in enumerate(hits) if h), np.inf)  # noqa: E731
            metrics["to_1pct"].append(first(cost <= 0.01 * J0))
            metrics["to_005"].append(first(err <= 0.05))
            metrics["final"].append(err[-1])
            metrics["best"].append(cost.min())
            metrics["regret"].append(cost.sum())
            metrics["seconds"].append(sum(float(r["trial_seconds"]) for r in seed_rows))
        got = [numbers(c) for c in cells[agent]]
        for key, printed in zip(("to_1pct", "to_005"), got[:2]):
            ordered = sorted(metrics[key])
            # observed order statistics (inverted CDF): the ceil(p n)-th smallest
            expected = [ordered[int(np.ceil(p * len(ordered))) - 1] for p in (0.5, 0.25, 0.75)]
            assert printed == expected, (agent, key, printed, expected)
        # printed with 3 significant digits (rounding: at most 5e-3 relative), seconds with 2 decimals
        for key, printed in zip(("final", "best", "regret", "seconds"), got[2:]):
            expected = np.percentile(metrics[key], [50, 25, 75])
            rtol, atol = (0.0, 5.1e-3) if key == "seconds" else (5.1e-3, 0.0)
            np.testing.assert_allclose(printed, expected, rtol=rtol, atol=atol, err_msg=f"{agent} {key}")


def test_compare_agents_writes_everything_and_resumes(tmp_path):
    learners = ["best", "random", "mes", "a2c", "gp_minimize"]
    args = ["--out", str(tmp_path), "--agents", *learners, "--seeds", "0", "1", "--budget", "6", "--n-jobs", "2"]
    first = script("compare_agents.py", *args)
    assert "0 of 10 runs already" in first and "running 10" in first
    runs = sorted((tmp_path / "runs").glob("*.csv"))
    assert len(runs) == 10
    with open(tmp_path / "trials.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5 * 2 * 6 and {r["agent"] for r in rows} == set(learners)
    costs = np.array([float(r["cost"]) for r in rows])
    assert np.all(np.isfinite(costs)) and np.all(costs >= 0)
    env = gym.make("TwoLinkISS-v0").unwrapped
    for r in rows[::7]:  # the CSV's costs are the environment's J at its actions
        action = np.float32([float(r["action_1"]), float(r["action_2"])])
        assert float(r["cost"]) == pytest.approx(env.simulate(action)["J"], rel=1e-12), r
    table = (tmp_path / "table.md").read_text()
    assert set(table_cells(table)) == set(learners)
    check_table_against_trials(table, rows, env.simulate(np.zeros(2))["J"])
    assert table in first
    assert_png(tmp_path / "learning_curves.png")
    stamps = {p: p.stat().st_mtime_ns for p in runs}
    second = script("compare_agents.py", *args)
    assert "10 of 10 runs already" in second and "running 0" in second
    assert {p: p.stat().st_mtime_ns for p in runs} == stamps  # no new trials
    assert (tmp_path / "table.md").read_text() == table
    # An interrupted run (a missing file) is redone alone.
    runs[0].unlink()
    third = script("compare_agents.py", *args)
    assert "9 of 10 runs already" in third and "running 1" in third
    # Another configuration in the same folder is refused, not mixed in.
    out = subprocess.run([sys.executable, str(BENCH / "compare_agents.py"), "--out", str(tmp_path), "--agents",
                          "random", "--seeds", "0", "--budget", "7"], capture_output=True, text=True, cwd=BENCH)
    assert out.returncode != 0 and "holds runs of another configuration" in out.stderr


SCRIPTS = ["compare_agents.py", "reproduce_paper.py", "sample_efficiency.py", "sim_speed.py", "demo.py"]


@pytest.fixture
def bench(monkeypatch):
    """Import a benchmark script as a module (they import their siblings by name)."""
    import importlib

    monkeypatch.syspath_prepend(str(BENCH))
    return importlib.import_module


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_script_takes_the_shared_arguments(name):
    text = script(name, "--help")
    assert "--out" in text and "--noise-std" in text
    if name in ("compare_agents.py", "sample_efficiency.py"):
        assert "--seeds" in text


def test_demo_help_does_not_call_itself_the_main_job():
    text = " ".join(script("demo.py", "--help").split())
    assert "main job" not in text and "first look at the environment" in text


def test_demo_writes_its_report_into_out_with_noise(tmp_path):
    quiet = script("demo.py", "--out", str(tmp_path / "a"), "--estimates", "0,0")
    noisy = script("demo.py", "--out", str(tmp_path / "b"), "--estimates", "0,0", "--noise-std", "0.05")
    assert (tmp_path / "a" / "report.txt").read_text() == quiet
    J = lambda text: float(text.strip().splitlines()[-1].split("|")[1])  # noqa: E731
    assert J(quiet) == pytest.approx(1.252, abs=5e-4) and J(noisy) != pytest.approx(J(quiet), rel=1e-3)


def test_quick_never_overrides_explicit_flags(bench):
    compare = bench("compare_agents")
    parse = lambda *argv: compare.parse_args(compare.Args, "", list(argv))  # noqa: E731
    quick = parse("--quick")
    assert quick.seeds == [0, 1, 2] and quick.budget == 50
    explicit = parse("--quick", "--budget", "7", "--seeds", "4")
    assert explicit.budget == 7 and explicit.seeds == [4]
    assert parse("--budget", "50", "--quick", "--seeds", "0", "1", "2", "3", "4").seeds == [0, 1, 2, 3, 4]
    assert parse().seeds == list(range(10)) and parse().budget == 100


def test_sac_td3_warmup_is_capped_below_the_budget(bench):
    compare = bench("compare_agents")
    for budget in (5, 10, 50, 100, 1000):
        w = compare.warmup_trials(budget)
        assert 0 <= w <= budget // 5
    assert compare.warmup_trials(1000) == 50  # SB3Agent's default when the budget allows
    assert compare.agent_settings("sac", 50) == {"hyperparameters": {"learning_starts": 10}}
    assert compare.agent_settings("best", 50) == {}


def test_sac_learns_within_a_short_budget_unlike_random_search(tmp_path):
    # With its 50-trial warm-up a 10-trial SAC run was random search's run, trial for trial.
    script("compare_agents.py", "--out", str(tmp_path), "--agents", "random", "sac", "--seeds", "0",
           "--budget", "10", "--n-jobs", "1")
    costs = {}
    with open(tmp_path / "trials.csv") as fh:
        for r in csv.DictReader(fh):
            costs.setdefault(r["agent"], []).append(float(r["cost"]))
    assert len(costs["sac"]) == 10 and costs["sac"] != costs["random"]
    assert "sac: 2 random warm-up trials" in (tmp_path / "table.md").read_text()
    assert json.loads((tmp_path / "config.json").read_text())["sac_td3_warmup"] == 2


def test_twins_names_identical_curves(bench):
    twins = bench("compare_agents").twins
    a, b = np.array([1.0, 0.5]), np.array([1.0, 0.4])
    assert twins({"random": a, "sac": a.copy(), "td3": b, "ppo": a.copy()}) == {"sac": "random", "ppo": "random"}
    assert twins({"x": a, "y": b}) == {}


def test_learning_curve_legend_leaves_the_axes_free_and_names_twins(bench):
    compare = bench("compare_agents")
    run = lambda c, e: dict(cost=np.array(c), error=np.array(e))  # noqa: E731
    runs = {"best": {0: run([1.0, 1e-3, 1e-6], [0.5, 0.01, 1e-4])},
            "random": {0: run([1.0, 0.5, 0.4], [0.5, 0.3, 0.2])},
            "sac": {0: run([1.0, 0.5, 0.4], [0.5, 0.3, 0.2])}}
    fig = compare.learning_curves_figure(runs, "t")
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legends = [lg for ax in fig.axes for lg in ([ax.get_legend()] if ax.get_legend() else [])]
    assert len(legends) == 1
    box = legends[0].get_window_extent(renderer)
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent(renderer))
    labels = [t.get_text() for t in legends[0].get_texts()]
    assert labels == ["best", "random", "sac (= random: same curves)"]


def test_summary_table_escapes_pipes_and_says_never(bench):
    paper = bench("reproduce_paper")
    r = dict(iterations=8, final_estimate=[0.1, 0.2], estimate_error=0.5, J_before=1.25, J_after=0.5,
             iterations_to_5pct=None, iterations_to_1pct=None)
    claim = dict(claim="tracking", holds=False, evidence="max |e1| 0.05 -> 0.01 rad")
    md = paper.markdown({"gpucb": r}, [claim], paper.Args())
    rows = [line for line in md.splitlines() if line.startswith("|")]
    cells = lambda line: len(line.replace("\\|", "").split("|"))  # noqa: E731
    assert len({cells(line) for line in rows[:3]}) == 1 and len({cells(line) for line in rows[3:]}) == 1
    assert "None" not in md and "| never | never |" in md and "max \\|e1\\|" in md


def test_learner_suite_reports_targets_and_reuses_finished_runs(tmp_path):
    args = ("--configs", "default", "--seeds", "0", "--learners", "best", "optuna", "botorch", "--n-jobs", "1",
            "--out", str(tmp_path))
    first = script("learner_suite.py", *args)
    assert "| best | posterior mean |" in first and "| botorch | posterior mean |" in first
    assert "| optuna | best observed |" in first and "| optuna | posterior mean |" not in first  # no public model
    assert re.search(r"\| default \| 20 \| .* \| (met|NOT MET) \|", first)
    assert "credible regions, noiseless configurations (3 runs x budgets)" in first  # 1 seed, 3 budgets
    runs = sorted((tmp_path / "runs" / "default").glob("*.json"))
    assert [p.name for p in runs] == ["best-seed0.json", "botorch-seed0.json", "optuna-seed0.json"]
    stamps = {p: p.stat().st_mtime_ns for p in runs}
    second = script("learner_suite.py", *args)
    assert {p: p.stat().st_mtime_ns for p in runs} == stamps  # reused, not rerun
    first_id = re.search(r"Finished runs reused: True \((learner_suite-[\w-]+)\)", first).group(1)
    assert "All 3 runs computed in this run." in first
    assert f"0 of 3 runs computed in this run; 3 reused from `{tmp_path}/runs`" in second
    assert f"computed: 3 by `{first_id}`." in second  # each stored run names the run that computed it
    strip = lambda text: [l for l in text.splitlines()  # noqa: E731
                          if not l.startswith(("Finished runs", "- default", "All ", "0 of "))]
    assert strip(second) == strip(first)
    # --no-compute: the stored runs only, the others listed as left out (and not computed)
    third = script("learner_suite.py", *args[:7], "gp_minimize", *args[8:], "--no-compute")
    assert "Not computed (left out of every table, `--no-compute`, for the machine's time): 1 runs: default " \
           "gp_minimize (seeds 0)." in third
    assert "| optuna | best observed | 1 |" in third and "| gp_minimize |" not in third
    assert not (tmp_path / "runs" / "default" / "gp_minimize-seed0.json").exists()
    assert_png(tmp_path / "suite.png")
    page = (tmp_path / "index.md").read_text()
    assert (tmp_path / "report.txt").read_text().strip() in page and "![" in page
    assert read_run_id(tmp_path / "suite.png") in page  # the page and its figure: one run


def test_sim_speed_times_the_robots_and_counts_their_evaluations(tmp_path):
    """sim_speed.py's robots section: a row per robot id, the evaluations a trial makes counted
    (every step's Jacobian differences the 2n states and t, and evaluates at least one stage), the
    page titled for the robots."""
    stdout = script("sim_speed.py", "--sections", "robots", "--robot-repeats", "2", "--robot-chunks", "2",
                    "--out", str(tmp_path))
    rows = [line.split("|")[1:-1] for line in stdout.splitlines() if line.startswith("| `")]
    assert [r[0].strip() for r in rows] == ["`PandaISS-v0`", "`PandaISSFull-v0`", "`UR5ISS-v0`"]
    for r in rows:
        n, steps, evaluations = int(r[1]), float(r[4]), float(r[5])
        assert evaluations >= steps * (2 * n + 2) and float(r[7]) > 0
    assert "Speed of the robots' trials" in (tmp_path / "index.md").read_text()
