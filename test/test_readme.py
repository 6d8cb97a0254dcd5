"""The README and docs/nodes.md stay true to the code: parameters, executables, the two set-up commands."""

from __future__ import annotations

import re

from conftest import REPO

from vs6577_common.nodes.base import node_class
from vs6577_common.topics import CLI, NODES


def test_every_parameter_is_documented_with_its_range():
    text = (REPO / "docs" / "nodes.md").read_text()
    for node, module in NODES.items():
        section = text.split(f"**`{node}`**", 1)[1].split("**`", 1)[0]
        for p in node_class(module).PARAMS:
            row = next((line for line in section.splitlines() if line.startswith(f"| `{p.name}` |")), None)
            assert row is not None, f"{node}.{p.name} missing from docs/nodes.md"
            assert p.allowed() in row, f"{node}.{p.name}: docs/nodes.md does not say the allowed values {p.allowed()!r}"
            when = "settable" if p.dynamic else "read-only"
            assert f"| {when} |" in row, f"{node}.{p.name}: docs/nodes.md must say it is {when} at run time"


def test_ci_runs_the_readme_test_command():
    text = (REPO / "README.md").read_text()
    commands = re.findall(r"^(\./scripts/\S+)\s", text, flags=re.M)
    assert commands[:2] == ["./scripts/experiment", "./scripts/test"]
    assert "exec ./scripts/test" in (REPO / ".ci" / "run").read_text()


def test_executables_are_documented():
    text = (REPO / "README.md").read_text()
    for name in (*NODES, CLI[0]):
        assert f"`{name}`" in text, name
