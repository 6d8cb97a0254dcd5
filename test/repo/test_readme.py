"""The README and docs/nodes.md stay true to the code: parameters, executables, the two set-up commands."""

from __future__ import annotations

import re

from conftest import REPO

from vs6577_common.nodes.base import node_class
from vs6577_common.topics import CLI, NODES


def test_the_parameter_tables_are_what_the_code_declares():
    from vs6577_eval.nodes import doc

    text = (REPO / "docs" / "nodes.md").read_text()
    assert doc.render(text) == text, "docs/nodes.md is stale: run python -m vs6577_eval.nodes.doc"
    for node, module in NODES.items():  # and the generator leaves nothing out
        section = text.split(f"**`{node}`**", 1)[1].split("**`", 1)[0]
        for p in node_class(module).PARAMS:
            row = next((line for line in section.splitlines() if line.startswith(f"| `{p.name}` |")), None)
            assert row is not None and p.allowed() in row, f"{node}.{p.name}"
            assert f"| {'settable' if p.dynamic else 'read-only'} |" in row, f"{node}.{p.name}"


def test_a_stale_table_is_seen():
    from vs6577_eval.nodes import doc

    text = (REPO / "docs" / "nodes.md").read_text()
    stale = text.replace("| `watchdog_s` | `0.5` |", "| `watchdog_s` | `0.7` |")
    assert stale != text and doc.render(stale) != stale and doc.render(stale) == text


def test_ci_runs_the_readme_test_command():
    text = (REPO / "README.md").read_text()
    commands = re.findall(r"^(\./scripts/\S+)\s", text, flags=re.M)
    assert commands[:2] == ["./scripts/experiment", "./scripts/test"]
    assert "exec ./scripts/test" in (REPO / ".ci" / "run").read_text()


def test_executables_are_documented():
    text = (REPO / "README.md").read_text()
    for name in (*NODES, CLI[0]):
        assert f"`{name}`" in text, name
