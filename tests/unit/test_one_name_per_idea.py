"""One name per idea: the old spellings appear only in the deprecation shim, its tests and the
paper notes (which map the paper's symbols to the package's names).

The shim (``iac_gym/deprecations.py``) keeps every old spelling working for one release; nothing
else in the package, the learners, the benchmarks, the docs or the README may use one, so that a
reader meets one name for each idea. The results pages under ``docs/measured`` are written by
their scripts (which use the new names) and are checked the same way.
"""

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
OLD_NAMES = ("true_delta", "theta_true", "true_parameters", "E_true", "delta_hat", "D_hat", "theta_low",
             "theta_high", "truth_low", "truth_high", "max_abs_error", "tau_max", "q_final")
ALLOWED = {
    "iac_gym/deprecations.py",  # the shim
    "tests/integration/test_vocabulary.py",  # its tests
    "tests/unit/test_one_name_per_idea.py",  # this test
    "docs/paper-notes.md",  # the paper's symbols and their names here
    "benchmarks/sim_speed.py",  # the CVODE peer's right-hand side, written in the paper's notation on purpose
    "iac_gym/paper_model.py",  # the independent reference model, in the paper's notation
}
STALE_PAGES: set[str] = set()
"""Results pages written before the rename and not yet rerun by their scripts (each reruns for hours)."""


def tracked(*folders: str) -> list[str]:
    out = subprocess.run(["git", "ls-files", "--", *folders], cwd=ROOT, capture_output=True, text=True, check=True)
    return [f for f in out.stdout.split() if f.endswith((".py", ".md", ".toml", ".json", "Makefile"))]


@pytest.mark.parametrize("folder", ["iac_gym", "agents", "benchmarks", "docs", "tests", "README.md"])
def test_no_old_spelling_outside_the_shim(folder):
    pattern = re.compile(r"\b(" + "|".join(OLD_NAMES) + r")(?:[0-9])?\b")
    found = []
    for path in tracked(folder):
        if path in ALLOWED or path in STALE_PAGES:
            continue
        for number, line in enumerate((ROOT / path).read_text().splitlines(), 1):
            if "deprecations." in line:  # an old attribute made by the shim, e.g. deprecations.old_property(...)
                continue
            for match in pattern.finditer(line):
                found.append(f"{path}:{number}: {match.group(1)}")
    assert not found, "\n".join(found[:40])
