"""The benchmark scripts write their results page from one run: verdict, tables, figures, command, run id.

Tiny runs of the scripts (a few trials) with ``--page``: the page opens with its verdict, then the
run; the page's
run id is the one in every figure's PNG metadata, in ``--out`` and in the page folder; the page
holds the table the script printed; a second run replays or (``--fresh``) recomputes, says
which, and its page and figures carry the new run's id, with no figure of the old run left.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BENCH = ROOT / "benchmarks"
sys.path.insert(0, str(BENCH))
from common import RUN_ID_KEY, ResultsPage, page_run_id, read_run_id  # noqa: E402


def run(script: str, *args: str) -> str:
    out = subprocess.run([sys.executable, str(BENCH / script), *args], cwd=BENCH, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def run_id_of(page: Path) -> str:
    run_id = page_run_id(page.read_text())
    assert run_id, page.read_text()[:500]
    return run_id


def sections(text: str) -> list[str]:
    """The page's title and second-level headings, in order."""
    return re.findall(r"^#{1,2} .*$", text, re.M)


def figures_of(page: Path) -> list[str]:
    return re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", page.read_text())


def check_one_run(out: Path, page_dir: Path) -> str:
    page = out / "index.md"
    run_id = run_id_of(page)
    assert sections(page.read_text())[1:3] == ["## Verdict", "## The run"], sections(page.read_text())
    assert (page_dir / "index.md").read_text() == page.read_text()
    names = figures_of(page)
    assert names
    for name in names:
        assert read_run_id(out / name) == run_id and read_run_id(page_dir / name) == run_id, name
    assert {p.name for p in page_dir.glob("*.png")} == set(names)
    return run_id


@pytest.mark.e2e
def test_compare_agents_page_table_and_figure_are_one_run(tmp_path):
    out, page_dir = tmp_path / "out", tmp_path / "page"
    args = ["--out", str(out), "--agents", "best", "random", "--seeds", "0", "1", "--budget", "5", "--n-jobs", "1",
            "--page", str(page_dir)]
    first = run("compare_agents.py", *args)
    assert "REPLAYED" not in first
    first_id = check_one_run(out, page_dir)
    assert first_id in first
    text = (out / "index.md").read_text()
    assert re.search(r"## Verdict\n\nFewest trials to J <= 1% of J\(0\) \(median over 2 seeds, 5 trials each\): .*"
                     r"Lowest final error: `(best|random)` \d\.\d\de-\d\d, then `(best|random)`", text), text[:800]
    assert (out / "table.md").read_text().strip() in text and "all 4 runs computed in this run" in text
    assert "python benchmarks/compare_agents.py --out" in text and "wall time" in text
    second = run("compare_agents.py", *args)
    assert "REPLAYED: 4 saved runs" in second and "running 0" in second
    second_id = check_one_run(out, page_dir)
    assert second_id != first_id and "0 of 4 runs computed in this run, 4 replayed" in (out / "index.md").read_text()
    third = run("compare_agents.py", *args, "--fresh")
    assert "REPLAYED" not in third and "running 4" in third
    assert check_one_run(out, page_dir) not in (first_id, second_id)


@pytest.mark.e2e
def test_reproduce_paper_page_table_and_figures_are_one_run(tmp_path):
    out, page_dir = tmp_path / "out", tmp_path / "page"
    run("reproduce_paper.py", "--out", str(out), "--mes-iterations", "4", "--gpucb-iterations", "3",
        "--page", str(page_dir))
    check_one_run(out, page_dir)
    text = (out / "index.md").read_text()
    verdict = text.split("## Verdict", 1)[1].split("## The run", 1)[0]
    assert "| paper's finding | holds | evidence |" in verdict and "of the paper's findings hold" in verdict
    assert re.search(r"MES ends \d\.\d\de-\d\d from the truth after 4 iterations, GP-UCB .* after 3 iterations",
                     verdict), verdict
    assert len(figures_of(out / "index.md")) == 6
    assert text.index("| learner | iterations |") < text.index("![")  # the tables, then the figures


@pytest.mark.e2e
def test_model_based_vs_model_free_page_table_and_figure_are_one_run(tmp_path):
    out, page_dir = tmp_path / "out", tmp_path / "page"
    run("model_based_vs_model_free.py", "--out", str(out), "--trials", "3", "--seeds", "0", "--floor-points", "3",
        "--methods", "batch-ls", "best", "--page", str(page_dir))
    check_one_run(out, page_dir)
    text = (out / "index.md").read_text()
    verdict = text.split("## Verdict", 1)[1].split("## The run", 1)[0]
    assert "| claim | holds | evidence |" in verdict and " claims hold" in verdict
    assert "| TwoLinkISS-v0 | batch-ls |" in text.split("## Measured", 1)[1]


@pytest.mark.e2e
def test_sample_efficiency_page_table_and_figure_are_one_run(tmp_path):
    out, page_dir = tmp_path / "out", tmp_path / "page"
    stdout = run("sample_efficiency.py", "--out", str(out), "--seeds", "0", "--budgets", "3", "6", "--learners",
                 "best", "gp_minimize", "bayes_opt", "--gpucb-observations", "10", "--page", str(page_dir))
    check_one_run(out, page_dir)
    text = (out / "index.md").read_text()
    assert "| learner | 3 trials | 6 trials | overhead per run [s] |" in text
    for name in ("best", "gp_minimize", "bayes_opt"):
        assert f"| `{name}` | " in text
    assert "GP-UCB (paper settings, 10201 grid points)" in text
    assert re.search(r"## Verdict\n\nLowest median estimate error: after 3 trials `\w+` \(.*\); after 6 trials", text)
    assert (out / "report.txt").read_text() in stdout  # the printed report is the page's text
    assert text.index("| learner |") < text.index("![")


@pytest.mark.e2e
def test_learner_overhead_page_table_and_figure_are_one_run(tmp_path):
    out, page_dir = tmp_path / "out", tmp_path / "page"
    stdout = run("learner_overhead.py", "--out", str(out), "--runs", "2:30", "--seeds", "0", "1",
                 "--page", str(page_dir))
    check_one_run(out, page_dir)
    text = (out / "index.md").read_text()
    columns = "| learner | d | trials | per trial, median [ms] | per trial, largest [ms] | cumulative [s] | error |"
    assert columns in text
    for learner in ("best", "optuna"):
        assert re.search(rf"^\| {learner} \| 2 \| 25 \| [\d.]+ \| \d+ \| [\d.]+ \| \d\.\de[-+]\d\d \|$", text, re.M)
    assert re.search(r"^\| 2 \| 30 \| \d+\.\d\d \| (met|NOT MET) \|$", text, re.M)  # best over Optuna
    assert "growth of `best`'s mean time" not in text  # too short
    assert re.search(r"## Verdict\n\nA median of [\d.]+ to [\d.]+ ms per trial at d = 2 up to 30 trials\. Against "
                     r"Optuna's GPSampler: at most [\d.]+ times its median time per trial \(d = 2, \d+ trials\); the "
                     r"target of at most 1 at every d is (met|NOT MET)\. At d = 2 up to 100 trials at most [\d.]+ ms: ",
                     text)
    assert (out / "report.txt").read_text() in stdout


@pytest.mark.e2e
def test_sim_speed_writes_its_tables_as_a_page(tmp_path):
    out, page_dir = tmp_path / "out", tmp_path / "page"
    stdout = run("sim_speed.py", "--out", str(out), "--sections", "single", "batched", "--env-repeats", "2",
                 "--lsoda-repeats", "1", "--estimates", "0,0", "--batch-sizes", "2", "--batch-repeats", "1",
                 "--page", str(page_dir))
    text = (out / "index.md").read_text()
    assert run_id_of(out / "index.md") and (page_dir / "index.md").read_text() == text
    assert sections(text)[1:5] == ["## Verdict", "## The run", "## Measured", "## One trial against scipy"]
    assert "One-trial times: CPU time of the timing thread; batches: wall time." in text  # --clock thread
    assert re.search(r"## Verdict\n\n- One trial takes [\d.]+ ms .*\n- A `make_vec` step of N trials against N "
                     r"single steps: [\d.]+x as fast at N = 2\.\n", text), text[:1000]
    assert (out / "report.txt").read_text() in stdout and (out / "report.txt").read_text().strip() in text
    for heading, columns in (("## One trial against scipy", "| estimate | J (Radau) | env [ms] |"),
                             ("## Batched trials", "| N | vector [trials/s] |")):
        assert heading in text and columns in text
    assert re.search(r"^\| 0,0 \| 1\.25\de\+00 \|", text, re.M) and re.search(r"^\| 2 \| \d+ \|", text, re.M)


def test_a_page_opens_with_its_verdict_and_needs_one(tmp_path):
    page = ResultsPage("A title", "x.py", ["--out", "o"])
    page.add("| a | b |\n| --- | --- |\n| 1 | 2 |")
    with pytest.raises(ValueError, match="no verdict"):
        page.write(tmp_path)
    with pytest.raises(ValueError, match="verdict must say"):
        page.verdict(" \n")
    page.verdict("It works.")
    text = page.write(tmp_path).read_text()
    assert sections(text) == ["# A title", "## Verdict", "## The run", "## Measured"]
    assert text.index("It works.") < text.index("- run `") < text.index("| a | b |")
    assert run_id_of(tmp_path / "index.md") == page.run_id and "- command: `python benchmarks/x.py --out o`" in text


def test_a_figure_saved_by_another_run_is_told_apart(tmp_path):
    import plots

    a, b = ResultsPage("a", "x.py", []), ResultsPage("b", "x.py", [])
    assert a.run_id != b.run_id
    fig, _ = plots.new_figure()
    plots.save(fig, tmp_path / "f.png", a)
    assert read_run_id(tmp_path / "f.png") == a.run_id != b.run_id
    fig, _ = plots.new_figure()
    plots.save(fig, tmp_path / "g.png")  # without a page: no run id
    assert read_run_id(tmp_path / "g.png") is None
    assert RUN_ID_KEY in __import__("PIL.Image", fromlist=["Image"]).open(tmp_path / "f.png").text
