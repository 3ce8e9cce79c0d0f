"""The package's imports point one way, and ``import iac_gym`` is cheap.

Every module of ``iac_gym`` belongs to one layer; a module imports only modules of its own layer
or of the layers below, at module level or inside a function alike (read from the sources with
``ast``, so that no import is hidden by the order tests happen to run in), and the module graph
has no cycle. ``import iac_gym`` registers the ids and imports nothing else of the package: no
system, no compiled code, no file written.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "iac_gym"

LAYERS = (
    # the leaf tools: the system contract, validation, the old spellings, the compiled cache, linear algebra
    ("iac_gym.contract", "iac_gym.validate", "iac_gym.deprecations", "iac_gym.engine", "iac_gym.engine.cache",
     "iac_gym._linalg"),
    # the systems of the class and what describes them (references, identifiers, the numpy reference model)
    ("iac_gym.systems", "iac_gym.systems.*", "iac_gym.reference", "iac_gym.adaptation", "iac_gym.paper_model"),
    ("iac_gym.control",),  # the ISS law
    ("iac_gym.engine.layout", "iac_gym.engine.results"),  # the engine's data
    ("iac_gym.engine.kernel",),  # the compiled trial
    ("iac_gym.engine.trials",),  # its marshalling
    ("iac_gym.simulate",),  # the Python face of the engine
    ("iac_gym.envs", "iac_gym.envs.*"),  # the environments
    # registration, and what builds on the registered ids: the warm-up command, the SB3 adapter
    ("iac_gym", "iac_gym.engine.__main__", "iac_gym.envs.sb3_vec"),
)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def layer(module: str) -> int:
    """The layer naming ``module`` itself, else the one whose ``package.*`` holds it."""
    for index, members in enumerate(LAYERS):
        if module in members:
            return index
    for index, members in enumerate(LAYERS):
        if any(member.endswith(".*") and module.startswith(member[:-1]) for member in members):
            return index
    raise AssertionError(f"{module} is in no layer: add it to LAYERS")


def imports(module: str) -> set[str]:
    """The package's modules that ``module`` imports anywhere in its source (function-local too)."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package
            for _ in range(node.level - 1):
                base = base.rpartition(".")[0]
            source = (f"{base}.{node.module}" if node.module else base) if node.level else node.module
            # "from X import y": the submodule X.y if there is one, else a name of X
            names = [f"{source}.{alias.name}" if f"{source}.{alias.name}" in MODULES else source
                     for alias in node.names]
        else:
            continue
        found.update(name for name in names if name in MODULES)
    return found - {module}


GRAPH = {module: imports(module) for module in MODULES}


def test_every_module_has_a_layer():
    for module in MODULES:
        layer(module)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_a_module_imports_only_its_layer_and_those_below(module):
    upward = sorted(other for other in GRAPH[module] if layer(other) > layer(module))
    assert not upward, f"{module} (layer {layer(module)}) imports a higher layer: {upward}"


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The cycles a depth-first search meets (empty: the graph is acyclic)."""
    found, state, stack = [], {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                found.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node)
    return found


def test_the_import_graph_has_no_cycle():
    assert cycles(GRAPH) == []


def test_the_cycle_search_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == [["a", "b", "c", "a"]]


def test_the_import_reader_sees_function_local_and_relative_imports():
    """The kernel once reached the control law, which reached the systems, which reached the
    kernel through a function-local import: the reader must see such an import."""
    assert "iac_gym.engine.kernel" in GRAPH["iac_gym.engine.trials"]
    assert "iac_gym.envs" in GRAPH["iac_gym"]  # inside __getattr__


def test_package_inits_import_nothing_of_the_package_at_import_time():
    """Importing a submodule runs its packages' ``__init__``: they import nothing at module level."""
    for module, path in MODULES.items():
        if path.name != "__init__.py":
            continue
        top = [node for node in ast.parse(path.read_text()).body if isinstance(node, (ast.Import, ast.ImportFrom))]
        ours = [ast.unparse(node) for node in top if isinstance(node, ast.ImportFrom) and (
            node.level or (node.module or "").startswith("iac_gym"))]
        assert not ours, f"{module} imports {ours} when imported"


PROBE = """
import json, os, sys
writes = []
def audit(event, args):
    if event in ("os.mkdir", "os.rename", "os.remove", "os.rmdir", "shutil.rmtree", "os.chmod"):
        writes.append([event, str(args[0])])
    elif event == "open" and isinstance(args[1], str) and any(c in args[1] for c in "wax+"):
        writes.append([event, str(args[0])])
sys.addaudithook(audit)
import iac_gym
import gymnasium as gym
registered = all(env_id in gym.registry for env_id in iac_gym.ENV_IDS + iac_gym.EPISODIC_IDS)
after_import = sorted(m for m in sys.modules if m.startswith("iac_gym"))
numba = "numba" in sys.modules
written, folder = list(writes), os.path.exists(os.environ["IAC_GYM_KERNEL_DIR"])
gym.make("TwoLinkISS-v0")  # may compile (and cache) the system's function: not part of the import
after_make = sorted(m for m in sys.modules if m.startswith("iac_gym"))
print(json.dumps(dict(registered=registered, after_import=after_import, numba=numba, after_make=after_make,
                      writes=written, folder=folder)))
"""


def test_import_iac_gym_registers_the_ids_and_does_nothing_else(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT), IAC_GYM_KERNEL_DIR=str(tmp_path / "kernels"))
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    probe = json.loads(out.stdout.strip().splitlines()[-1])
    assert probe["registered"] and probe["after_import"] == ["iac_gym"] and not probe["numba"]
    assert probe["writes"] == [] and not probe["folder"]  # the import wrote no file, made no cache folder
    # gym.make of one id imports that id's system, no other
    systems = [m for m in probe["after_make"] if m.startswith("iac_gym.systems.") and m != "iac_gym.systems.base"]
    assert systems == ["iac_gym.systems.two_link"], probe["after_make"]
    assert not any(m.endswith(("three_link_iss", "actuator_iss")) for m in probe["after_make"])


def names_from(module: str, source: str) -> set[str]:
    """The names ``module`` imports from the module ``source``."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            base = package
            for _ in range(node.level - 1):
                base = base.rpartition(".")[0]
            if (f"{base}.{node.module}" if node.level else node.module) == source:
                names.update(alias.name for alias in node.names)
    return names


@pytest.mark.parametrize("module", ["iac_gym.engine.kernel", "iac_gym.engine.trials", "iac_gym.engine.layout",
                                    "iac_gym.engine.results"])
def test_below_the_boundary_nothing_is_validated_again(module):
    """The engine takes validated values: from ``iac_gym.validate`` it reads bounds (constants), no check."""
    checks = sorted(name for name in names_from(module, "iac_gym.validate") if not name.isupper())
    assert checks == [], f"{module} imports validators {checks}"
