"""The benchmark scripts end to end on tiny budgets: the files they promise, and resuming."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def script(name: str, *args: str) -> str:
    out = subprocess.run([sys.executable, str(BENCH / name), *args], capture_output=True, text=True, cwd=BENCH)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def assert_png(path: Path) -> None:
    import matplotlib.image

    img = matplotlib.image.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300 and img.std() > 0.01


def test_reproduce_paper(tmp_path):
    stdout = script("reproduce_paper.py", "--out", str(tmp_path), "--mes-iterations", "30", "--gpucb-iterations", "8")
    for name in ("mes", "gpucb"):
        for fig in ("cost", "estimates", "tracking"):
            assert_png(tmp_path / f"{name}_{fig}.png")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["results"]) == {"mes", "gpucb"}
    mes = summary["results"]["mes"]
    assert mes["iterations"] == 30 and len(mes["final_estimate"]) == 2
    assert mes["J_before"] == pytest.approx(1.252035, rel=1e-5) and mes["J_after"] < mes["J_before"]
    claims = {c["claim"]: c["holds"] for c in summary["claims"]}
    assert "MES: D_hat1 converges faster than D_hat2" in claims and len(claims) == 5
    md = (tmp_path / "summary.md").read_text()
    assert "| mes | 30 |" in md and "| gpucb | 8 |" in md and md in stdout


def test_compare_agents_writes_everything_and_resumes(tmp_path):
    agents = ["best", "random", "mes", "a2c", "gp_minimize"]
    args = ["--out", str(tmp_path), "--agents", *agents, "--seeds", "0", "1", "--budget", "6", "--n-jobs", "2"]
    first = script("compare_agents.py", *args)
    assert "0 of 10 runs already" in first and "running 10" in first
    runs = sorted((tmp_path / "runs").glob("*.csv"))
    assert len(runs) == 10
    with open(tmp_path / "trials.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5 * 2 * 6 and {r["agent"] for r in rows} == set(agents)
    costs = np.array([float(r["cost"]) for r in rows])
    assert np.all(np.isfinite(costs)) and np.all(costs >= 0)
    table = (tmp_path / "table.md").read_text()
    for a in agents:
        assert f"| {a} |" in table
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
    out = subprocess.run([sys.executable, str(BENCH / "compare_agents.py"), "--out", str(tmp_path), "--agents", "random",
                          "--seeds", "0", "--budget", "7"], capture_output=True, text=True, cwd=BENCH)
    assert out.returncode != 0 and "holds runs of another configuration" in out.stderr


def test_sample_efficiency_prints_the_comparison():
    stdout = script("sample_efficiency.py", "--seeds", "0", "--budgets", "3", "6", "--learners", "best",
                    "gp_minimize", "bayes_opt", "--gpucb-observations", "10")
    for name in ("best", "gp_minimize", "bayes_opt"):
        assert f"{name:>12} |" in stdout
    assert "6 trials: median / worst" in stdout and "GP-UCB (paper settings, 10201 grid points)" in stdout
