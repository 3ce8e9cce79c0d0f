"""The rows of ``tests/mutations.py`` stay applicable: a refactor that moves or rewrites a mutated
line must update its row, or the mutation would silently stop being tried (the mutation script
itself takes half an hour, so it is not what notices)."""

import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("mutations", ROOT / "tests" / "mutations.py")
mutations = sys.modules["mutations"] = importlib.util.module_from_spec(spec)  # dataclasses look it up
spec.loader.exec_module(mutations)


@pytest.mark.parametrize("m", mutations.MUTATIONS, ids=lambda m: m.name)
def test_each_mutation_applies_once_and_names_tests_that_exist(m):
    path = ROOT / m.file
    assert path.is_file(), m.file
    assert path.read_text().count(m.original) == 1, f"{m.name}: original text not exactly once in {m.file}"
    assert m.replacement != m.original
    for node in m.tests:
        file, _, test = node.partition("::")
        assert (ROOT / file).exists(), node
        if test:
            name = re.sub(r"\[.*\]$", "", test)
            assert re.search(rf"^(async )?def {re.escape(name)}\(", (ROOT / file).read_text(), re.M), node


def test_mutation_names_are_unique():
    names = [m.name for m in mutations.MUTATIONS]
    assert len(names) == len(set(names))
