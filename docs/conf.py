"""Sphinx configuration of the iac-gym documentation (MyST Markdown pages, autodoc API reference).

Build: ``make docs`` (or ``python -m sphinx -W -b html docs docs/_build/html``).
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "docs" / "_ext"))

project = "iac-gym"
author = "the iac-gym authors"
copyright = "the iac-gym authors, MIT licence"
release = "0.1.0"

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax", "iac_docs"]
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_ext"]
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]

autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the docstrings say the types and units
# The optional libraries that modules import at their top (the SB3 vector env, the Optuna sampler and
# the lab's command line) are mocked, so that the API pages build with the `docs` extra alone
# (`make docs` installs nothing else; tests/e2e/test_docs.py builds with the other extras hidden).
autodoc_mock_imports = ["stable_baselines3", "sb3_contrib", "torch", "optuna"]
napoleon_google_docstring = True
napoleon_numpy_docstring = False

html_theme = "furo"  # Gymnasium's theme: code blocks and wide tables scroll instead of being cut or squeezed
html_title = "iac-gym"
html_static_path = ["_static"]
html_css_files = ["iac_gym.css"]

# -- the package's docstrings -----------------------------------------------------------------
# The docstrings are written as plain text with Markdown touches (Gymnasium's classic-control
# layout: "## Arguments" headings, ```python fences) and Google-style sections (napoleon). This
# hook, run after napoleon, turns those touches into reStructuredText: fences into code blocks,
# headings into rubrics, |x| (a norm, not a substitution) escaped, and a paragraph ending in ":"
# followed by an indented block (equations) into a literal block.
autodoc_inherit_docstrings = False  # Gymnasium's own Env.step text is not this package's API
napoleon_use_ivar = True


def _escape_pipes(line: str) -> str:
    parts = line.split("``")
    for i in range(0, len(parts), 2):  # outside inline literals only
        parts[i] = parts[i].replace("|", "\\|")
    return "``".join(parts)


def _rst_docstring(lines: list[str]) -> list[str]:
    out: list[str] = []
    in_fence = False
    for line in lines:
        stripped = line.strip()
        indent = line[: len(line) - len(line.lstrip())]
        if stripped.startswith("```"):
            if in_fence:
                in_fence = False
                out.append("")
            else:
                in_fence = True
                out += [f"{indent}.. code-block:: {stripped[3:] or 'text'}", ""]
            continue
        if in_fence:
            out.append("    " + line)
            continue
        if stripped.startswith("#") and stripped.lstrip("#").startswith(" "):
            out += [f"{indent}.. rubric:: {stripped.lstrip('#').strip()}", ""]
            continue
        out.append(line if stripped.startswith("..") else _escape_pipes(line))
    # A paragraph line ending in ":" followed by a more indented block: a literal block.
    for i, line in enumerate(out):
        nxt = next((k for k in range(i + 1, len(out)) if out[k].strip()), None)
        if (nxt is not None and line.rstrip().endswith(":") and not line.rstrip().endswith("::")
                and not line.lstrip().startswith((":", "..", "-", "*"))
                and len(out[nxt]) - len(out[nxt].lstrip()) > len(line) - len(line.lstrip())
                and not out[nxt].lstrip().startswith((":", "..", "-", "*"))):
            out[i] = line.rstrip() + ":"
            if nxt == i + 1:
                out.insert(i + 1, "")
    return out


def _process_docstring(app, what, name, obj, options, lines):
    lines[:] = _rst_docstring(lines)


def _no_inline_type(app, what, name, obj, options, lines):
    """Napoleon reads an attribute's, a property's or a constant's first line as ``TYPE: text``; here
    they are sentences ("Number of outputs m (and of inputs: A is m x m)."), so an empty type is put
    before them and the sentence stays whole. Run before napoleon."""
    if what in ("attribute", "property", "data") and lines and lines[0].strip():
        lines[0] = ": " + lines[0]


def _figures(app, doctree):
    """A Markdown image alone in its paragraph, ``![caption](file.png)``, becomes a figure: the
    caption under it, and the image a link to the full-size file. The pages stay plain Markdown
    (GitHub shows them too)."""
    from docutils import nodes

    for paragraph in list(doctree.findall(nodes.paragraph)):
        children = [c for c in paragraph.children if not (isinstance(c, nodes.Text) and not c.strip())]
        if len(children) != 1 or not isinstance(children[0], nodes.image) or not children[0].get("alt"):
            continue
        image = children[0]
        image["width"] = "100%"  # a scaled image: the HTML builder links it to the full-size file
        figure = nodes.figure("", image.deepcopy(), nodes.caption("", image["alt"]))
        figure.source, figure.line = paragraph.source, paragraph.line
        doctree.set_id(figure)
        paragraph.replace_self(figure)


def _signature_past_mocks(app, what, name, obj, options, signature, return_annotation):
    """A class built on a mocked base (``autodoc_mock_imports``) would show ``(*args, **kwargs)``:
    show the arguments of its own ``__init__`` instead (without annotations, as everywhere here)."""
    import inspect

    init = vars(obj).get("__init__") if what == "class" and isinstance(obj, type) else None
    if signature != "(*args, **kwargs)" or init is None:
        return None
    params = [p.replace(annotation=inspect.Parameter.empty) for p in inspect.signature(init).parameters.values()]
    return str(inspect.Signature(params[1:])), return_annotation


SHORT_CELL, LONG_CELL = 40, 100
"""Table cells of at most SHORT_CELL characters (a number with its quartiles, a name) are kept on
one line, cells of more than LONG_CELL (a paragraph) get a column wide enough to read; a table
wider than the page scrolls sideways."""


def _table_cells(app, doctree):
    from docutils import nodes

    for entry in doctree.findall(nodes.entry):
        size = len(entry.astext())
        if size <= SHORT_CELL:
            entry["classes"].append("nowrap")
        elif size > LONG_CELL:
            entry["classes"].append("prose")


def setup(app):
    app.connect("autodoc-process-signature", _signature_past_mocks)
    app.connect("autodoc-process-docstring", _no_inline_type, priority=400)
    app.connect("autodoc-process-docstring", _process_docstring, priority=600)
    app.connect("doctree-read", _figures)
    app.connect("doctree-read", _table_cells)
