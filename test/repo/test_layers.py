"""The packages' layers: imports only go down, and a node that records no bag starts without rosbags.

vs6577_common (topics, the CDR codec) < vs6577_kinematics < vs6577_driver < vs6577_eval: a module
may import its own package and the ones below it, never one above (docs/architecture.md).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from vs6577_common import topics

REPO = Path(__file__).resolve().parents[2]
LAYERS = ("vs6577_common", "vs6577_kinematics", "vs6577_driver", "vs6577_eval")


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, top-level package) of every absolute import in a module, at any depth."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name.split(".")[0]) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module.split(".")[0]))
    return out


def test_no_import_goes_up_a_layer():
    up = []
    for rank, package in enumerate(LAYERS):
        for path in sorted((REPO / package).rglob("*.py")):
            for line, name in _imports(path):
                if name in LAYERS and LAYERS.index(name) > rank:
                    up.append(f"{path.relative_to(REPO)}:{line} imports {name}")
    assert not up, "\n".join(up)


def test_the_interface_table_imports_nothing():
    # setup.py reads it with runpy before anything is installed
    assert _imports(REPO / "vs6577_common" / "topics.py") == []


def test_the_layer_test_would_see_an_upward_import(tmp_path):
    bad = tmp_path / "m.py"
    bad.write_text("def f():\n    from vs6577_eval.bag import read\n")
    assert _imports(bad) == [(2, "vs6577_eval")]


BLOCK_ROSBAGS = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "rosbags" or name.startswith("rosbags."):
            raise ImportError("rosbags is not installed (blocked by the test)")
sys.meta_path.insert(0, Block())
import importlib
importlib.import_module(sys.argv[1])
"""


@pytest.mark.parametrize("node", sorted(n for n in topics.NODES if n != "rmse_evaluator"))
def test_a_node_that_records_no_bag_imports_without_rosbags(node):
    r = subprocess.run(
        [sys.executable, "-c", BLOCK_ROSBAGS, topics.NODES[node]], capture_output=True, text=True, timeout=120, cwd=REPO
    )
    assert r.returncode == 0, r.stderr[-2000:]
