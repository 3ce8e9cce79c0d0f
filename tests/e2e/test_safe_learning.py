"""``benchmarks/safe_learning.py`` at a tiny size: its page's table has a row per learner, and the
page, its table and its figure come from one run (the run id in the figure's metadata)."""

from __future__ import annotations

import re

import pytest
from test_results_pages import check_one_run, run

LEARNERS = ["best", "best-safe", "gpucb-safe", "safeopt"]


@pytest.mark.e2e
def test_safe_learning_page_has_every_learner_and_its_figure_is_the_run(tmp_path):
    out, page_dir = tmp_path / "out", tmp_path / "page"
    stdout = run("safe_learning.py", "--out", str(out), "--envs", "TwoLinkISS-v0", "--seeds", "0",
                 "--trials-per-parameter", "3", "--limit-factors", "1.5", "--noise", "0", "--n-jobs", "1",
                 "--page", str(page_dir))
    run_id = check_one_run(out, page_dir)
    assert run_id in stdout
    text = (out / "index.md").read_text()
    assert (out / "table.md").read_text().strip() in text
    rows = re.findall(r"^\| TwoLinkISS-v0 \| [\d.]+ \(1.5x\) \| 0 \| ([\w-]+) \| (\d+) \|", text, re.M)
    assert [name for name, _ in rows] == LEARNERS
    assert "max_abs_e.png" in text and "python benchmarks/safe_learning.py --out" in text
