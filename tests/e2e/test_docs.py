"""The documentation builds without a warning, and every code block in it runs as printed.

- ``sphinx-build -W`` builds ``docs/`` (the user guide, the API reference from the docstrings,
  the results pages) into a temporary folder: any warning (a broken link or reference, a
  docstring autodoc cannot parse, a missing figure) fails the test.
- Every ```python block of README.md and of docs/**/*.md is run as a script in a fresh
  subprocess (from an empty folder); it must exit cleanly and print something, and a few blocks
  must print what their comments say.
- Every ```bash block of the docs is checked as test_readme.py checks the README's (blocks
  marked ``# long-running`` or ``# install`` are parsed, not run).
- The user-facing text tells no development history, and refers to nothing outside the
  repository.
- The generated results pages (docs/measured/*/index.md) carry, in each of their figures, the
  run id stamped in the page: a page's table and its figures come from one run.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from test_readme import FENCE, MARKERS, check_benchmark_command, check_marked_command, commands

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
PAGES = sorted(p for p in DOCS.rglob("*.md") if "_build" not in p.parts)
USER_TEXT = [ROOT / "README.md", *PAGES]
# What some blocks must print: a piece of the block -> a piece of its output.
PRINTS = {'sorted(trial["trajectory"])': "'cost'", "J at D_hat = 0": "J at D_hat = 0: 1.252",
          "its next step": "[nan nan]", "pendulum J": "pendulum J at E_hat = 0: 0.1049",
          "J(0) = {-reward:.4f}": "J(0) = 0.7762", "batch LS after one trial": "[0.3 0.6]",
          "dataclasses.replace(spec, t_final=-1.0)": "refused: t_final must be a positive finite number",
          "TrialSimulator(Typo()": "affine_terms of Typo (typo_terms): called at t = 0 s on the reference"}
HISTORY = re.compile(r"\b(previous (session|version|design|kernel)|this session|issues? #?\d+|was rerun|were rerun|"
                     r"rerun after|formerly|no longer|now|the earlier (kernel|design|version))\b", re.I)


def rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def blocks(lang: str) -> list:
    """pytest params (code, id) of every fenced block of that language in the user-facing text."""
    out = []
    for path in USER_TEXT:
        text = path.read_text()
        for m in FENCE.finditer(text):
            if m.group(1) == lang:
                out.append(pytest.param(m.group(2), id=f"{rel(path)}:{text[:m.start()].count(chr(10)) + 1}"))
    return out


def test_there_are_blocks_to_run():
    ids = [p.id for p in blocks("python")]
    assert any(i.startswith("README.md") for i in ids) and sum(i.startswith("docs/") for i in ids) >= 8, ids


@pytest.mark.e2e
@pytest.mark.parametrize("code", blocks("python"))
def test_python_block_runs_and_prints(code, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip(), "the block printed nothing"
    for piece, printed in PRINTS.items():
        if piece in code:
            assert printed in out.stdout, out.stdout


@pytest.mark.parametrize("code", [p for p in blocks("bash") if not p.id.startswith("README")])
def test_docs_bash_block_is_checked(code):
    assert code.startswith(MARKERS), "a docs bash block must be marked # long-running or # install"
    for command in commands(code):
        check_marked_command(command)


@pytest.mark.parametrize("command", sorted({c for p in PAGES for c in re.findall(r"`(python benchmarks/[^`]+)`",
                                                                                    p.read_text())}))
def test_inline_benchmark_command_in_the_docs_parses(command):
    check_benchmark_command(command)


@pytest.mark.parametrize("path", USER_TEXT, ids=rel)
def test_user_text_tells_no_history_and_stays_in_the_repository(path):
    text = path.read_text()
    found = [m.group(0) for m in HISTORY.finditer(text)]
    assert not found, f"development history in {rel(path)}: {found}"
    assert "shared/" not in text
    for target in re.findall(r"\]\(([^)#\s]+)", text):  # every relative link: a file of this repository
        if not target.startswith(("http://", "https://", "mailto:")):
            resolved = (path.parent / target).resolve()
            assert resolved.is_relative_to(ROOT) and resolved.exists(), f"{rel(path)} links to {target}"


def test_history_check_can_fail():
    assert HISTORY.search("the previous session measured 3 s") and HISTORY.search("see issue 17")
    assert HISTORY.search("the row was rerun") and not HISTORY.search("a rerun replays the finished runs")


TABLES_ONLY = {"speed", "compile-time"}
"""The generated pages of scripts that draw no figure (sim_speed.py, compile_time.py)."""


def generated_pages() -> list[Path]:
    return sorted(p for p in (DOCS / "measured").glob("*/index.md"))


def page_run_id(text: str) -> str:
    m = re.search(r"^\| `([\w.-]+-\d{8}T\d{6}Z-[0-9a-f]{6})` \|", text, re.M)
    assert m, "the page's header names no run id"
    return m.group(1)


def test_the_docs_ship_generated_pages():
    assert {p.parent.name for p in generated_pages()} >= {"compare", "paper", "model-based", "sample-efficiency",
                                                          "realism", "speed", "compile-time"}


@pytest.mark.parametrize("page", generated_pages(), ids=lambda p: p.parent.name)
def test_a_generated_page_and_its_figures_come_from_one_run(page):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        from common import read_run_id
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    text = page.read_text()
    run_id = page_run_id(text)
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", text)
    assert figures or page.parent.name in TABLES_ONLY, "a generated page shows its figures"
    for name in figures:
        assert read_run_id(page.parent / name) == run_id, name
    assert {p.name for p in page.parent.glob("*.png")} == set(figures), "figures of another run beside the page"


@pytest.mark.e2e
def test_the_site_builds_without_warnings(tmp_path):
    out = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS),
                          str(tmp_path / "html")], cwd=ROOT, capture_output=True, text=True, timeout=600,
                         env={**os.environ, "MPLBACKEND": "Agg"})
    assert out.returncode == 0, (out.stdout + out.stderr)[-5000:]
    api = (tmp_path / "html" / "api.html").read_text()
    for name in ("ISSBanditSpec", "TwoLinkISSEnv", "QuadGP", "TrialSimulator", "XSwapping"):
        assert f'id="{name}' in api or f".{name}\"" in api, f"{name} is missing from the API reference"
    for page in ("guide/learners.html", "measured/compare/index.html", "measured/paper/index.html"):
        assert (tmp_path / "html" / page).exists(), page
