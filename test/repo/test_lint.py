"""The shape of the code, checked: lint, types, the ROS boundary, private names, each fact once.

Each rule scans every file of the three packages (not just what their __init__ imports), so
a new module that breaks one fails here.
"""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import REPO

PACKAGES = ("vs6577_common", "vs6577_kinematics", "vs6577_driver", "vs6577_eval")
# the ROS client library and everything that only exists with it
ROS_MODULES = re.compile(
    r"^(rclpy|rcl_interfaces|rosidl_\w+|builtin_interfaces|std_msgs|std_srvs|sensor_msgs|geometry_msgs"
    r"|trajectory_msgs|diagnostic_msgs|tf2_msgs|launch|launch_ros)(\.|$)"
)


def _tool(name: str) -> str:
    return shutil.which(name) or str(Path(sys.executable).parent / name)


def _sources() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py"))


def _imports(tree: ast.AST, path: Path) -> list[tuple[str, list[str], int]]:
    """(module, imported names, line) of every import in the file, relative ones resolved."""
    parts = path.relative_to(REPO).with_suffix("").parts
    package = parts[:-1]  # a module's package, or an __init__'s own
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                module = ".".join((*base, node.module) if node.module else base)
            else:
                module = node.module or ""
            found.append((module, [a.name for a in node.names], node.lineno))
    return found


def test_ruff_clean():
    proc = subprocess.run([_tool("ruff"), "check", "--no-cache", str(REPO)], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_mypy_clean():
    # strictness per package is in mypy.ini (strict on vs6577_kinematics); the benchmarks too, which
    # no test runs: a name they use that the code no longer has is found here
    proc = subprocess.run([_tool("mypy"), *PACKAGES, "benchmarks"], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_rclpy_only_under_nodes():
    wrong = []
    for path in _sources():
        rel = path.relative_to(REPO)
        if "nodes" in rel.parts:
            continue
        for module, _, line in _imports(ast.parse(path.read_text()), path):
            if ROS_MODULES.match(module):
                wrong.append(f"{rel}:{line} imports {module}")
    assert not wrong, "ROS imports outside */nodes/:\n" + "\n".join(wrong)


def test_pure_core_imports_without_ros():
    # every module outside nodes/, imported in a clean interpreter where rclpy cannot be found
    modules = [".".join(p.relative_to(REPO).with_suffix("").parts) for p in _sources() if "nodes" not in p.parts]
    # (a __main__ module runs its program when imported: the CLI tests run it)
    modules = [m.removesuffix(".__init__") for m in modules if not m.endswith(".__main__")]
    code = "import importlib, sys\nsys.modules['rclpy'] = None\n" + "".join(
        f"importlib.import_module({m!r})\n" for m in modules
    )
    proc = subprocess.run([sys.executable, "-c", code + "print('ok')"], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr


def test_no_module_imports_another_modules_private_name():
    wrong = []
    for path in _sources():
        tree = ast.parse(path.read_text())
        for module, names, line in _imports(tree, path):
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if module.split(".")[0] in PACKAGES and private:
                wrong.append(f"{path.relative_to(REPO)}:{line} from {module} import {', '.join(private)}")
        # module._name attribute access on an imported package module
        aliases = {
            a.asname or a.name for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)) for a in n.names
        }
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases:
                if node.attr.startswith("_") and not node.attr.startswith("__") and node.value.id not in ("os", "sys"):
                    wrong.append(f"{path.relative_to(REPO)}:{node.lineno} uses {node.value.id}.{node.attr}")
    assert not wrong, "\n".join(wrong)


def _constants(path: Path) -> list[tuple[object, int]]:
    """Every literal of the file except docstrings."""
    tree = ast.parse(path.read_text())
    docs = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                docs.add(id(first.value))
    return [(n.value, n.lineno) for n in ast.walk(tree) if isinstance(n, ast.Constant) and id(n) not in docs]


def test_each_fact_is_defined_once():
    # fact -> (the one module allowed to spell it, the literals that spell it)
    from vs6577_common import topics
    from vs6577_driver.bcap import codec, rc

    hresults = {v for k, v in vars(codec).items() if re.match(r"^(S|E|ERR)_[A-Z_]+$", k) and v > 0x900}
    controller = {v for k, v in vars(rc).items() if k.isupper() and isinstance(v, int) and v >= 0x0F000000}
    controller |= {f(j) for f in (rc.speed_over, rc.acceleration_over, rc.software_limit) for j in range(8)}
    controller -= hresults  # b-CAP's own, which rc.py takes from codec.py
    facts = {
        "topic names": (
            "vs6577_common/topics.py",
            {v for k, v in vars(topics).items() if k.isupper() and isinstance(v, str) and "/" not in v},
        ),
        "message types": ("vs6577_common/topics.py", {v for v in topics.TOPIC_TYPES.values()}),
        "node modules": ("vs6577_common/topics.py", set(topics.NODES.values())),
        "phases": ("vs6577_eval/reference.py", {"transition", "return"}),
        "joint names": ("vs6577_kinematics/model.py", {f"joint_{i}" for i in range(1, 7)}),
        "b-CAP HRESULTs": ("vs6577_driver/bcap/codec.py", hresults),
        "controller codes": ("vs6577_driver/bcap/rc.py", controller),
        "b-CAP function names": ("vs6577_driver/bcap/codec.py", set(codec.FUNCTION_NAMES.values())),
    }
    wrong = []
    for path in _sources():
        rel = str(path.relative_to(REPO))
        for value, line in _constants(path):
            for fact, (home, values) in facts.items():
                if rel != home and isinstance(value, (str, int)) and not isinstance(value, bool) and value in values:
                    wrong.append(f"{rel}:{line} spells {value!r} ({fact} belong in {home})")
    assert not wrong, "\n".join(wrong)
    # the braking curve: one sqrt of the stopping distance, in limits.py
    spelled = [p for p in _sources() if "2.0 * a" in p.read_text() and "sqrt" in p.read_text()]
    assert [str(p.relative_to(REPO)) for p in spelled] == ["vs6577_driver/limits.py"], spelled
    # the limits: no degrees table in code, the model file is the only one
    model = (REPO / "vs6577_kinematics" / "model.py").read_text()
    assert "-170" not in model and "328" not in model


def test_lines_fit_120_columns():
    long = [
        f"{p.relative_to(REPO)}:{i}"
        for p in [*_sources(), *(REPO / "test").glob("*.py"), *(REPO / "benchmarks").glob("*.py"), REPO / "setup.py"]
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if len(line) > 120
    ]
    assert not long, f"{len(long)} lines over 120 columns: {long[:10]}"
