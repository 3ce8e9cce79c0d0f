"""The README, the front page, holds what it promises and its commands work as printed.

- Its ```python blocks are run by test_docs.py, with the documentation's.
- It is at most 200 lines, and every number of its results-at-a-glance table is on the results
  page that row links to (the pages are written by the benchmark runs).
- Every ```bash block is run, except blocks marked long-running or install by an HTML comment on
  the line just before the fence (``<!-- long-running: why -->``, which no reader sees): for those
  each command is checked instead of run: ``make X`` with ``make -n X``
  (the recipe it would run), ``python benchmarks/S.py ARGS`` by parsing ARGS with the script's
  own parser, ``python -m agents.study ARGS`` with that script's parser, ``pip install``
  against pyproject.toml's extras and the Makefile's torch pin.
- Every inline ``python benchmarks/...`` command in the text is parsed the same way.
"""

from __future__ import annotations

import importlib
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()
FENCE = re.compile(r"^(?:<!-- ([\w-]+)(?::[^\n]*)? -->\n)?```(\w*)\n(.*?)^```", re.M | re.S)
MARKERS = ("long-running", "install")
"""The markers of a block whose commands are checked, not run: ``<!-- long-running: why -->``."""


def fences(text: str) -> list[tuple[int, str, str, str | None]]:
    """(line of the fence, language, code, marker or None) of each fenced block of a Markdown text."""
    out = []
    for m in FENCE.finditer(text):
        marker, lang, code = m.groups()
        assert marker is None or marker in MARKERS, f"unknown marker {marker!r}"
        assert not code.startswith(tuple(f"# {m}" for m in MARKERS)), "a marker inside a block: readers see it"
        out.append((text[:m.start(2) - 3].count("\n") + 1, lang, code, marker))
    return out


def blocks(lang: str) -> list:
    """pytest params (code, marker) of each fenced block of that language."""
    return [pytest.param(code, marker, id=f"line{line}") for line, kind, code, marker in fences(README) if kind == lang]


def test_the_readme_has_the_blocks_this_test_reads():
    assert len(blocks("python")) >= 3 and len(blocks("bash")) >= 1


def test_a_marker_is_read_and_stays_out_of_the_block():
    text = "<!-- long-running: checked, not run -->\n```bash\nmake demo\n```\n\n```bash\necho hi\n```\n"
    assert fences(text) == [(2, "bash", "make demo\n", "long-running"), (6, "bash", "echo hi\n", None)]
    with pytest.raises(AssertionError, match="unknown marker"):
        fences("<!-- longrunning -->\n```bash\nmake demo\n```\n")
    with pytest.raises(AssertionError, match="a marker inside a block"):
        fences("```bash\n# long-running: checked, not run\nmake demo\n```\n")


def commands(code: str) -> list[str]:
    """The command lines of a bash block, comments and blank lines dropped, ``&&`` split."""
    lines = [line.split(" #")[0].strip() for line in code.splitlines() if not line.lstrip().startswith("#")]
    return [c.strip() for line in lines if line for c in line.split("&&")]


def check_benchmark_command(command: str) -> None:
    """Parse ``python benchmarks/S.py ARGS`` with S's own parser (SystemExit on a bad argument)."""
    argv = shlex.split(command)
    assert argv[0] == "python" and argv[1].startswith("benchmarks/"), command
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        module = importlib.import_module(Path(argv[1]).stem)
        common = importlib.import_module("common")
        try:
            common.parse_args(module.Args, "", argv[2:])
        except SystemExit:
            pytest.fail(f"the README's command does not parse: {command}")
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))


def make_dry_run(*args: str) -> str:
    """What ``make -n ARGS`` would run, one recipe line each (also when the tests run under make)."""
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    out = subprocess.run(["make", "-n", "--no-print-directory", *args], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout


def check_make(target: str, expected: str) -> None:
    out = make_dry_run(target)
    assert expected in out, out


def check_pip(command: str) -> None:
    argv = shlex.split(command)
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    makefile = (ROOT / "Makefile").read_text()
    for spec in argv[2:]:
        if spec.startswith("torch=="):
            assert f"TORCH := {spec}" in makefile, spec
        elif spec.startswith(".["):
            for extra in spec[2:-1].split(","):
                assert extra in extras, spec
        elif spec != "-e":
            pytest.fail(f"unchecked pip argument {spec!r} in the README")


def check_marked_command(command: str) -> None:
    if command.startswith("make "):
        target = command.split()[1]
        check_make(target, {"demo": "benchmarks/compare_agents.py --quick", "test": "-m pytest -q",
                            "docs": "-m sphinx -W"}[target])
    elif command.startswith("python benchmarks/"):
        check_benchmark_command(command)
    elif command.startswith("python -m agents.study "):
        from agents.study import parser

        try:
            parser().parse_args(shlex.split(command)[3:])
        except SystemExit:
            pytest.fail(f"the command does not parse: {command}")
    elif command.startswith("pip install"):
        check_pip(command)
    elif command in ("python -m venv .venv", ". .venv/bin/activate", "python -m pytest -q"):
        pass  # what `make` does itself (checked by make -n below), and the test suite running this test
    else:
        pytest.fail(f"the README's command {command!r} is neither run nor checked by this test")


@pytest.mark.parametrize(("code", "marker"), blocks("bash"))
def test_bash_block(code, marker, tmp_path):
    if marker:
        for command in commands(code):
            check_marked_command(command)
    else:
        out = subprocess.run(["bash", "-euo", "pipefail", "-c", code], cwd=ROOT, capture_output=True, text=True,
                             timeout=120)
        assert out.returncode == 0 and out.stdout.strip(), out.stderr[-3000:]


def test_make_sets_itself_up_and_ci_calls_the_same_entry_point():
    out = make_dry_run("test", "VENV=/nonexistent/venv")
    steps = [line for line in out.splitlines() if line.strip()]
    assert "-m venv /nonexistent/venv" in steps[0]
    assert "pip install --quiet torch==2.13.0" in steps[1] and '-e ".[all]"' in steps[2]
    assert "-m pytest -q" in steps[-1]
    assert any(step.endswith("/bin/ruff check .") for step in steps[3:-1])  # the lint, before the tests
    ci = (ROOT / ".ci" / "run").read_text()
    assert "set -euo pipefail" in ci and "\nmake test\n" in ci


@pytest.mark.parametrize("command", sorted(set(re.findall(r"`(python benchmarks/[^`]+)`", README))))
def test_inline_benchmark_command_parses(command):
    check_benchmark_command(command)


def test_readme_refers_to_nothing_outside_the_repository():
    assert "shared/" not in README
    for target in re.findall(r"\]\(([^)#]+)\)", README):
        if not target.startswith("http"):
            assert (ROOT / target).exists(), target


def test_the_front_page_is_short():
    assert README.count("\n") <= 200


def glance_rows() -> list[tuple[str, str]]:
    """(row, linked page) of each row of the results-at-a-glance table."""
    section = README.split("## Results at a glance", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and "---" not in line][1:]
    out = []
    for row in rows:
        links = re.findall(r"\]\((docs/measured/[^)#]+)\)", row)
        assert len(links) == 1, f"a row of the table links to one results page: {row}"
        out.append((row, links[0]))
    return out


NUMBER = re.compile(r"(?<![\w.])\d+(?:\.\d+)?(?:e[-+]?\d+)?(?:/\d+)?(?![\d.])")


def test_every_number_at_a_glance_is_on_its_results_page():
    rows = glance_rows()
    assert len(rows) >= 4
    for row, link in rows:
        page = (ROOT / link).read_text()
        cells = row.split("|")[2:-2]  # the result cells (not the question, not the link)
        numbers = [n for cell in cells for n in NUMBER.findall(cell.split("](")[0])]
        assert numbers, row
        for n in numbers:
            assert re.search(rf"(?<![\w.]){re.escape(n)}(?![\d])", page), f"{n} of {row!r} is not on {link}"


def test_the_glance_check_can_fail():
    assert NUMBER.findall("10 trials, 2.43e-05, 6/10, 27x") == ["10", "2.43e-05", "6/10", "27"]
