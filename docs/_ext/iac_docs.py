"""Sphinx directives of the iac-gym documentation.

``preset-arguments``: the table of a preset's keyword arguments (name, default, meaning), made by
``iac_gym.envs.presets.preset_arguments`` from the spec's and the system's docstrings, so that the
guide cannot drift from the code::

    ```{preset-arguments} iac_gym.envs.TwoLinkISSEnv
    ```
"""

from __future__ import annotations

import importlib

from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective


class PresetArguments(SphinxDirective):
    required_arguments = 1
    has_content = False

    def run(self):
        from iac_gym.envs.presets import preset_arguments

        module, _, name = self.arguments[0].rpartition(".")
        preset = getattr(importlib.import_module(module), name)
        lines = [".. list-table::", "   :header-rows: 1", "   :widths: 18 22 60", "",
                 "   * - argument", "     - default", "     - meaning (units)"]
        for arg in preset_arguments(preset):
            lines += [f"   * - ``{arg.name}``", f"     - {literal(arg.default)}", f"     - {arg.meaning}"]
        node_list = []
        from docutils import nodes

        container = nodes.container()
        self.state.nested_parse(StringList(lines, source="preset-arguments"), self.content_offset, container)
        node_list.extend(container.children)
        return node_list


def literal(text: str) -> str:
    """``text`` as an inline literal (backquotes inside it doubled out of the way)."""
    return "``" + text.replace("``", "'") + "``"


def setup(app):
    app.add_directive("preset-arguments", PresetArguments)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
