"""The documentation builds without a warning, and every code block in it runs as printed.

- ``sphinx-build -W`` builds ``docs/`` (the user guide, the API reference from the docstrings,
  the results pages) into a temporary folder: any warning (a broken link or reference, a
  docstring autodoc cannot parse, a missing figure) fails the test.
- Every ```python block of README.md and of docs/**/*.md is run as a script in a fresh
  subprocess (from an empty folder); it must exit cleanly and print something, and a few blocks
  must print what their comments say.
- Every ```bash block of the docs is checked as test_readme.py checks the README's (blocks
  marked long-running or install, by an HTML comment before the fence, are parsed, not run).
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
import tomllib
from test_readme import check_benchmark_command, check_marked_command, commands, fences, make_dry_run

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
PAGES = sorted(p for p in DOCS.rglob("*.md") if "_build" not in p.parts)
USER_TEXT = [ROOT / "README.md", *PAGES]
# What some blocks must print: a piece of the block -> a piece of its output.
PRINTS = {'sorted(trial["trajectory"])': "'cost'", "J at theta_hat = 0": "J at theta_hat = 0: 1.252",
          "its next step": "[nan nan]", "pendulum J": "pendulum J at E_hat = 0: 0.1049",
          "J(0) = {-reward:.4f}": "J(0) = 0.7762", "batch LS after one trial": "[0.3 0.6]",
          "dataclasses.replace(spec, t_final=-1.0)": "refused: t_final must be a positive finite number",
          "TrialSimulator(Typo()": "affine_terms of Typo (typo_terms): called at t = 0 s on the reference",
          '["E11", "E22", "E44", "E66"]': "J at theta = 0: 0.838"}
HISTORY = re.compile(r"\b(previous (session|version|design|kernel)|this session|issues? #?\d+|was rerun|were rerun|"
                     r"rerun after|formerly|no longer|now|the earlier (kernel|design|version))\b", re.I)


def rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def blocks(lang: str) -> list:
    """pytest params (code, marker) of every fenced block of that language in the user-facing text."""
    return [pytest.param(code, marker, id=f"{rel(path)}:{line}") for path in USER_TEXT
            for line, kind, code, marker in fences(path.read_text()) if kind == lang]


def test_there_are_blocks_to_run():
    ids = [p.id for p in blocks("python")]
    assert any(i.startswith("README.md") for i in ids) and sum(i.startswith("docs/") for i in ids) >= 8, ids


@pytest.mark.e2e
@pytest.mark.parametrize(("code", "marker"), blocks("python"))
def test_python_block_runs_and_prints(code, marker, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip(), "the block printed nothing"
    for piece, printed in PRINTS.items():
        if piece in code:
            assert printed in out.stdout, out.stdout


@pytest.mark.parametrize(("code", "marker"), [p for p in blocks("bash") if not p.id.startswith("README")])
def test_docs_bash_block_is_checked(code, marker):
    assert marker, "a docs bash block must be marked <!-- long-running: why --> or <!-- install: why -->"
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


TABLES_ONLY = {"speed", "speed-robots", "compile-time"}
"""The generated pages of scripts that draw no figure (sim_speed.py, compile_time.py)."""


def generated_pages() -> list[Path]:
    return sorted(p for p in (DOCS / "measured").glob("*/index.md"))




def test_the_docs_ship_generated_pages():
    assert {p.parent.name for p in generated_pages()} >= {"compare", "paper", "model-based", "sample-efficiency",
                                                          "realism", "speed", "compile-time"}


@pytest.mark.parametrize("page", generated_pages(), ids=lambda p: p.parent.name)
def test_a_generated_page_and_its_figures_come_from_one_run(page):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        from common import page_run_id, read_run_id
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    text = page.read_text()
    run_id = page_run_id(text)
    assert run_id, "the page names no run id"
    assert re.findall(r"^#{1,2} .*$", text, re.M)[1:3] == ["## Verdict", "## The run"], "a page opens with its verdict"
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", text)
    assert figures or page.parent.name in TABLES_ONLY, "a generated page shows its figures"
    for name in figures:
        assert read_run_id(page.parent / name) == run_id, name
    assert {p.name for p in page.parent.glob("*.png")} == set(figures), "figures of another run beside the page"


API = DOCS / "api"
API_MODULES = ["iac_gym.envs", "iac_gym.envs.drift", "iac_gym.envs.sb3_vec", "iac_gym.systems",
               "iac_gym.systems.rigid_body", "iac_gym.control", "iac_gym.reference", "iac_gym.simulate",
               "iac_gym.validate", "iac_gym.adaptation", "iac_gym.deprecations",
               "iac_gym.paper_model", "agents", "agents.rewards", "agents.surrogate", "agents.forgetting",
               "agents.safety", "agents.safeopt", "agents.optuna", "agents.study"]
DIRECTIVE = re.compile(r"^\.\. auto(module|class|function|data):: ([\w.]+)", re.M)


def module_members(name: str) -> set[str]:
    """What ``automodule:: NAME`` with ``:members:`` documents: the names of ``__all__`` if the
    module has one, else what the module itself defines; of those, the classes and functions and
    the constants with a docstring."""
    import importlib
    import inspect

    from sphinx.pycode import ModuleAnalyzer

    module = importlib.import_module(name)
    attr_docs = {key[1] for key in ModuleAnalyzer.for_module(name).find_attr_docs() if key[0] == ""}
    names = getattr(module, "__all__", None) or [n for n, v in vars(module).items()
                                                 if getattr(v, "__module__", name) == name or n in attr_docs]
    return {n for n in names if not n.startswith("_")
            and (n in attr_docs or inspect.isclass(getattr(module, n)) or inspect.isroutine(getattr(module, n)))}


@pytest.mark.parametrize("module", API_MODULES)
def test_an_api_page_per_module_documents_all_of_it_once(module):
    page = API / f"{module}.md"
    directives = DIRECTIVE.findall(page.read_text())
    assert directives[0] == ("module", module), "the page opens with its module's docstring"
    assert f"\n{module}\n" in (API / "index.md").read_text(), "the page is in the reference's table of contents"
    named = [target.removeprefix(module + ".") for kind, target in directives[1:]]
    assert all(target.startswith(module + ".") for _, target in directives[1:])
    assert len(named) == len(set(named)), "a member documented twice"
    if module != "agents.safeopt":  # its class is documented under agents
        assert set(named) == module_members(module)
    kinds = [kind for kind, _ in directives[1:]]
    if "class" in kinds and module != "agents.study":  # the lab's commands come first there
        assert kinds[0] == "class", "the classes come first"


def test_the_api_pages_are_all_listed():
    assert sorted(p.stem for p in API.glob("*.md") if p.stem != "index") == sorted(API_MODULES)


def _closure(requirements: list[str], own_extras: dict[str, list[str]]) -> set[str]:
    """The distributions these requirements install, with their dependencies (as installed here)."""
    from importlib import metadata

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    seen, todo = set(), [(r, "") for r in requirements]
    while todo:
        text, extra = todo.pop()
        req = Requirement(text)
        if req.marker and not req.marker.evaluate({"extra": extra}):
            continue
        name = canonicalize_name(req.name)
        if name == "iac-gym":  # an extra naming others: iac-gym[plot,learn]
            todo += [(r, "") for e in req.extras for r in own_extras[e]]
            continue
        new = {(name, e) for e in ("", *req.extras)} - seen
        seen |= new
        try:
            requires = metadata.requires(name) or []
        except metadata.PackageNotFoundError:
            continue
        todo += [(r, e) for _, e in new for r in requires]
    return {name for name, _ in seen}


def imports_outside_the_docs_extra() -> list[str]:
    """Top-level modules that only the other extras install: not there where `make docs` installed
    the package with its `docs` extra alone."""
    from importlib import metadata

    from packaging.utils import canonicalize_name

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    needed = _closure([*project["dependencies"], *extras["docs"]], extras)
    others = _closure([r for name, reqs in extras.items() if name != "docs" for r in reqs], extras) - needed
    return sorted(module for module, dists in metadata.packages_distributions().items()
                  if all(canonicalize_name(d) in others for d in dists) and module.isidentifier())


BUILD_WITHOUT = """
import importlib.abc, sys
BLOCKED = set({blocked!r})
class Absent(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}} (not in the docs extra)", name=name)
sys.meta_path.insert(0, Absent())
from sphinx.cmd.build import main
sys.exit(main({argv!r}))
"""
"""Run sphinx-build as `make docs` does, with the modules of the other extras made unimportable."""


def test_the_docs_extra_leaves_out_the_heavy_extras():
    blocked = imports_outside_the_docs_extra()
    assert {"optuna", "matplotlib", "sklearn", "torch", "stable_baselines3", "dask"} <= set(blocked), blocked
    assert not {"sphinx", "myst_parser", "furo", "numpy", "scipy", "numba", "gymnasium"} & set(blocked), blocked
    steps = [s for s in make_dry_run("docs", "VENV=/nonexistent/venv").splitlines() if "pip install" in s]
    assert steps == ['/nonexistent/venv/bin/python -m pip install --quiet -e ".[docs]"'], steps


@pytest.mark.e2e
def test_the_site_builds_without_warnings_from_the_docs_extra_alone(tmp_path):
    html = tmp_path / "html"
    argv = ["-W", "--keep-going", "-q", "-b", "html", str(DOCS), str(html)]
    code = BUILD_WITHOUT.format(blocked=imports_outside_the_docs_extra(), argv=argv)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600,
                         env={**os.environ, "MPLBACKEND": "Agg"})
    assert out.returncode == 0, (out.stdout + out.stderr)[-5000:]
    api = {page.stem: page.read_text() for page in (html / "api").glob("*.html")}
    assert set(api) == {"index", *API_MODULES}
    for module, name in (("iac_gym.envs", "ISSBanditSpec"), ("iac_gym.envs", "TwoLinkISSEnv"), ("agents", "QuadGP"),
                         ("iac_gym.simulate", "TrialSimulator"), ("iac_gym.adaptation", "XSwapping"),
                         ("iac_gym.systems", "RigidBodySystem"), ("iac_gym.systems", "KinematicTree"),
                         ("iac_gym.envs", "PandaISSEnv"), ("iac_gym.systems.rigid_body", "robot_defaults")):
        assert f'id="{module}.{name}"' in api[module], f"{name} is missing from the API reference"
    for module, text in api.items():  # napoleon reads no sentence as "TYPE: description"
        assert 'field-odd">Type<' not in text and 'field-even">Type<' not in text, module
    assert "Number of outputs m (and of inputs: A is m x m)." in api["iac_gym.systems"]
    sampler = re.sub(r"<[^>]+>", "", api["agents.optuna"].split('id="agents.optuna.AgentSampler"', 1)[1][:2000])
    assert "AgentSampler(learner='best', seed=0," in sampler, sampler  # a class on a mocked base: its own arguments
    for page in ("guide/learners.html", "guide/robots.html", "measured/compare/index.html", "measured/paper/index.html",
                 "measured/speed-robots/index.html"):
        assert (html / page).exists(), page
    compare = (html / "measured/compare/index.html").read_text()  # a figure: captioned, linked to its full size
    figure = re.search(r'<figure[^>]*>\s*<a [^>]*href="([^"]+\.png)"><img [^>]*src="([^"]+)"[^>]*/>\s*</a>\s*'
                       r'<figcaption>\s*<p><span class="caption-text">best J so far', compare)
    assert figure and figure.group(1) == figure.group(2), compare[:3000]
