"""The shape of the code: no module over 400 lines and no function over 80, or a one-line reason.

A reason is a comment ``# long: why`` at the top of the module, or on the line above the
function (above its decorators). The tables of node parameters count as code here too.
"""

from __future__ import annotations

import ast

from conftest import REPO

PACKAGES = ("vs6577_common", "vs6577_kinematics", "vs6577_driver", "vs6577_eval")
MODULE_LINES, FUNCTION_LINES = 400, 80


def _sources():
    for package in PACKAGES:
        yield from sorted((REPO / package).rglob("*.py"))


def _long_ones(path, root=REPO):
    text = path.read_text()
    lines = text.splitlines()
    out = []
    if len(lines) > MODULE_LINES and not any(line.startswith("# long: ") for line in lines[:60]):
        out.append(f"{path.relative_to(root)}: {len(lines)} lines")
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            top = min([node.lineno, *(d.lineno for d in node.decorator_list)])
            if n > FUNCTION_LINES and not lines[top - 2].strip().startswith("# long: "):
                out.append(f"{path.relative_to(root)}:{node.lineno} {node.name}: {n} lines")
    return out


def test_no_module_or_function_is_long_without_a_reason():
    long = [item for path in _sources() for item in _long_ones(path)]
    assert not long, "\n".join(long)


def test_the_check_sees_a_long_function(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(FUNCTION_LINES + 1))
    f = tmp_path / "m.py"
    f.write_text(f"def f():\n{body}\n")
    assert _long_ones(f, tmp_path) == [f"m.py:1 f: {FUNCTION_LINES + 2} lines"]
    f.write_text(f"# long: a table\ndef f():\n{body}\n")
    assert _long_ones(f, tmp_path) == []
