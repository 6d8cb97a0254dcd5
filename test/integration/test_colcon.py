"""colcon build installs what `ros2 run vs6577 <exe>` needs: lib/vs6577/<exe> and the ament index marker."""

from __future__ import annotations

import os
import re
import runpy
import shutil
import subprocess
import sys
import types
from pathlib import Path

import pytest
from conftest import REPO

from vs6577_common.nodes.base import node_class
from vs6577_common.topics import NODES, ONE_PROCESS

EXES = ("trajectory_publisher", "ik_solver", "fk_publisher", "driver", "rmse_evaluator", ONE_PROCESS[0], "vs6577")


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    colcon = shutil.which("colcon") or str(Path(sys.executable).parent / "colcon")
    ws = tmp_path_factory.mktemp("ws")
    src = ws / "src" / "vs6577"
    ignore = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "out", "__pycache__", ".pytest_cache",
                                    ".ruff_cache", ".mypy_cache", ".hypothesis", "*.egg-info")  # fmt: skip
    shutil.copytree(REPO, src, ignore=ignore)
    proc = subprocess.run(
        [colcon, "build", "--base-paths", "src", "--build-base", "build", "--install-base", "install"],
        cwd=ws,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return ws / "install" / "vs6577"


def test_executables_in_lib_package_dir(installed):
    for exe in EXES:
        path = installed / "lib" / "vs6577" / exe
        assert path.is_file() and os.access(path, os.X_OK), path


def test_ament_index_and_share(installed):
    assert (installed / "share" / "ament_index" / "resource_index" / "packages" / "vs6577").is_file()
    share = installed / "share" / "vs6577"
    assert (share / "package.xml").is_file()
    assert (share / "launch" / "experiment.launch.py").is_file()
    assert (share / "config" / "experiment.yaml").is_file() and (share / "config" / "vs6577_model.yaml").is_file()
    assert (share / "urdf" / "vs6577.urdf.xacro").is_file()
    # the path files and the pose files their tum segments replay
    assert sorted(p.name for p in (share / "config" / "paths").iterdir()) == sorted(
        p.name for p in (REPO / "config" / "paths").iterdir()
    )


@pytest.mark.parametrize("exe", EXES)
def test_installed_executable_answers_help(installed, exe):
    site = next((installed / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(installed))
    proc = subprocess.run(
        [sys.executable, str(installed / "lib" / "vs6577" / exe), "--help"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert ("Topics" in proc.stdout) or ("usage: vs6577" in proc.stdout)


def test_installed_nodes_run_the_installed_copy_and_read_its_robot_model(installed):
    site = next((installed / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(installed))
    code = (
        "import vs6577_common, vs6577_kinematics, vs6577_driver, vs6577_eval\n"
        "from vs6577_kinematics.model import default_model_path\n"
        "print(vs6577_common.__file__, vs6577_kinematics.__file__, vs6577_driver.__file__, vs6577_eval.__file__)\n"
        "print(default_model_path())"
    )
    probe = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd="/")
    assert probe.returncode == 0, probe.stderr
    files, model = probe.stdout.strip().splitlines()
    assert all(f.startswith(str(site)) for f in files.split()), files  # not this checkout
    assert Path(model) == installed / "share" / "vs6577" / "config" / "vs6577_model.yaml"


def _launch_stand_ins(recorded: list[dict], declared: dict[str, str]) -> dict[str, types.ModuleType]:
    """launch / launch_ros have no wheels here: stand-ins that record what the launch file asks for."""

    class LaunchConfiguration:
        def __init__(self, name: str) -> None:
            self.name = name

    class ParameterValue:
        def __init__(self, value: object, value_type: type | None = None) -> None:
            self.value, self.value_type = value, value_type

    class IfCondition:
        def __init__(self, predicate: object) -> None:
            self.predicate = predicate

    class UnlessCondition(IfCondition):
        pass

    def declare(name: str, default_value: str = "", description: str = "") -> str:
        assert description, f"launch argument {name} has no description"
        declared[name] = default_value
        return name

    def node(**kw: object) -> dict:
        recorded.append(kw)
        return kw

    names = ("launch", "launch.actions", "launch.conditions", "launch.substitutions", "launch_ros")
    mods = {n: types.ModuleType(n) for n in (*names, "launch_ros.actions", "launch_ros.parameter_descriptions")}
    mods["launch"].LaunchDescription = list
    mods["launch.actions"].DeclareLaunchArgument = declare
    mods["launch.actions"].LogInfo = lambda msg: {"log": msg}
    mods["launch.conditions"].IfCondition = IfCondition
    mods["launch.conditions"].UnlessCondition = UnlessCondition
    mods["launch.substitutions"].LaunchConfiguration = LaunchConfiguration
    mods["launch_ros.actions"].Node = node
    mods["launch_ros.parameter_descriptions"].ParameterValue = ParameterValue
    return mods


def _run_launch_file(
    installed: Path, monkeypatch, prefixes: list[Path], name: str = "experiment.launch.py"
) -> tuple[list[dict], dict[str, str], list]:
    """The Node()s the launch file makes, the arguments it declares, and what it returns."""
    recorded: list[dict] = []
    declared: dict[str, str] = {}
    for mod_name, mod in _launch_stand_ins(recorded, declared).items():
        monkeypatch.setitem(sys.modules, mod_name, mod)
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join(str(p) for p in [installed, *prefixes]))
    launch_file = installed / "share" / "vs6577" / "launch" / name
    actions = runpy.run_path(str(launch_file))["generate_launch_description"]()
    return recorded, declared, actions


def _index(tmp_path: Path, *packages: str) -> Path:
    """An ament index prefix that has these packages, as a ROS install has them."""
    for pkg in packages:
        (tmp_path / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True, exist_ok=True)
        (tmp_path / "share" / "ament_index" / "resource_index" / "packages" / pkg).write_text("")
        (tmp_path / "share" / pkg).mkdir(parents=True, exist_ok=True)
    return tmp_path


def _argument(value: object) -> str:
    """The launch argument a parameter value reads (through ParameterValue or directly)."""
    return getattr(getattr(value, "value", value), "name", "")


def test_launch_file_starts_every_node_with_parameters_it_declares(installed, monkeypatch):
    recorded, declared, _ = _run_launch_file(installed, monkeypatch, [])
    want = {"mode", "port", "baud", "namespace", "params_file", "use_sim_time", "start_enabled", "rviz"}
    assert want | {"profile", "report_dir"} <= set(declared)
    assert Path(declared["params_file"]) == installed / "share" / "vs6577" / "config" / "experiment.yaml"
    assert declared["one_process"] == "false"
    started = [n["executable"] for n in recorded]
    # the five, each in its own process unless one_process, or all five in one process if so
    assert sorted(started) == sorted([*NODES, ONE_PROCESS[0]]), started  # no robot_state_publisher / rviz2 here
    for n in recorded:
        kind = "UnlessCondition" if n["executable"] in NODES else "IfCondition"
        assert type(n["condition"]).__name__ == kind and n["condition"].predicate.name == "one_process"
    declares = {exe: {p.name for p in node_class(m).PARAMS} for exe, m in NODES.items()}
    for n in recorded:
        assert n["package"] == "vs6577"
        assert (installed / "lib" / "vs6577" / n["executable"]).is_file()
        assert n["namespace"].name == "namespace"
        params_file, overrides, sim_time = n["parameters"]
        assert params_file.name == "params_file"
        assert _argument(sim_time["use_sim_time"]) == "use_sim_time"
        if n["executable"] in NODES:
            params = declares[n["executable"]]
        else:  # one process: an override reaches all five, so it must be a name only one node declares
            params = {k for k in overrides if sum(k in d for d in declares.values()) == 1}
        for key, value in overrides.items():
            assert key in params, f"the launch file sets {n['executable']}.{key}, which that node does not declare"
            assert _argument(value) in declared, f"{n['executable']}.{key} reads an undeclared launch argument"
    together = next(n for n in recorded if n["executable"] == ONE_PROCESS[0])
    separate = [n for n in recorded if n["executable"] in NODES]
    assert together["parameters"][1] == {k: v for n in separate for k, v in n["parameters"][1].items()}
    driver = next(n for n in recorded if n["executable"] == "driver")
    assert {k: _argument(v) for k, v in driver["parameters"][1].items()} == {
        "mode": "mode",
        "port": "port",
        "baud": "baud",
        "start_enabled": "start_enabled",
    }
    assert driver["parameters"][1]["baud"].value_type is int


def test_launch_file_adds_robot_state_publisher_and_rviz_where_installed(installed, monkeypatch, tmp_path):
    # two more packages in the ament index, as a ROS install has them
    recorded, declared, _ = _run_launch_file(
        installed, monkeypatch, [_index(tmp_path, "robot_state_publisher", "rviz2")]
    )
    by_pkg = {n["package"]: n for n in recorded}
    rsp = by_pkg["robot_state_publisher"]
    description = rsp["parameters"][0]["robot_description"].value
    assert '<robot name="denso_vs6577"' in description and 'name="tool0"' in description
    assert rsp["namespace"].name == "namespace"
    rviz = by_pkg["rviz2"]
    assert rviz["condition"].predicate.name == "rviz" and declared["rviz"] == "false"
    config = Path(rviz["arguments"][1])
    assert config == installed / "share" / "vs6577" / "rviz" / "vs6577.rviz" and config.is_file()
    import yaml

    displays = {d["Class"] for d in yaml.safe_load(config.read_text())["Visualization Manager"]["Displays"]}
    assert {"rviz_default_plugins/RobotModel", "rviz_default_plugins/TF", "rviz_default_plugins/Pose"} <= displays


def test_moveit_launch_file_starts_move_group_with_the_installed_config_where_moveit_is(
    installed, monkeypatch, tmp_path
):
    import yaml

    from vs6577_driver.nodes.driver import Driver

    recorded, declared, actions = _run_launch_file(installed, monkeypatch, [], "moveit.launch.py")
    assert [n["executable"] for n in recorded] == ["driver"]  # no MoveIt here: the driver alone, and it says so
    assert any("moveit_ros_move_group is not installed" in str(a) for a in actions)
    declares = {p.name for p in Driver.PARAMS}
    assert set(recorded[0]["parameters"][0]) <= declares and set(declared) == {"mode", "port", "start_enabled"}
    prefix = _index(tmp_path, "moveit_ros_move_group", "robot_state_publisher")
    recorded, _, _ = _run_launch_file(installed, monkeypatch, [prefix], "moveit.launch.py")
    by_pkg = {n["package"]: n for n in recorded}
    params: dict = {}
    for p in by_pkg["moveit_ros_move_group"]["parameters"]:
        params.update(p)
    share = installed / "share" / "vs6577" / "config" / "moveit"
    assert '<robot name="denso_vs6577"' in params["robot_description"].value
    assert params["robot_description_semantic"].value == (share / "vs6577.srdf").read_text()
    assert params["robot_description_kinematics"] == yaml.safe_load((share / "kinematics.yaml").read_text())
    assert params["robot_description_planning"] == yaml.safe_load((share / "joint_limits.yaml").read_text())
    controllers = params["moveit_simple_controller_manager"]
    assert controllers["controller_names"] == ["vs6577_arm_controller"]
    assert "robot_state_publisher" in by_pkg


# import name -> rosdep key, where they differ
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "serial": "python3-serial",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "rosbags": "python3-rosbags-pip",
    "scipy": "python3-scipy",
}
# decompressors for chunks other writers compress: a bag that needs one and lacks it is
# read with that chunk reported as skipped, so they are not dependencies
OPTIONAL = {"lz4", "backports", "compression"}


def test_package_xml_names_every_module_the_code_imports():
    import ast
    import xml.etree.ElementTree as ET

    root = ET.parse(REPO / "package.xml").getroot()
    exec_deps = {e.text for e in root.iter("exec_depend")}
    test_deps = {e.text for e in root.iter("test_depend")}
    assert {"python3-pytest", "python3-hypothesis"} <= test_deps
    ours = {"vs6577_common", "vs6577_kinematics", "vs6577_driver", "vs6577_eval"}
    files = [p for pkg in ours for p in (REPO / pkg).rglob("*.py")] + list((REPO / "launch").glob("*.py"))
    imported = set()
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                imported.add(node.module.split(".")[0])
    third_party = imported - set(sys.stdlib_module_names) - ours - OPTIONAL
    missing = sorted(m for m in third_party if ROSDEP_KEYS.get(m, m) not in exec_deps)
    assert not missing, f"package.xml has no exec_depend for {missing}"
    assert (REPO / "LICENSE").read_text().lstrip().startswith("Apache License")
    assert root.findtext("license") == "Apache-2.0"


def test_nothing_generic_on_a_users_path():
    # pip puts console scripts on PATH: only `vs6577` and `vs6577-<node>` (colcon adds the plain
    # node names in lib/vs6577, where only `ros2 run` looks: test_executables_in_lib_package_dir)
    from importlib.metadata import distribution

    scripts = {e.name for e in distribution("vs6577").entry_points if e.group == "console_scripts"}
    exes = (*NODES, ONE_PROCESS[0])
    assert scripts == {"vs6577", *(f"vs6577-{exe.replace('_', '-')}" for exe in exes)}, scripts


def test_colcon_test_runs_the_suite_and_reports_its_counts(installed):
    colcon = shutil.which("colcon") or str(Path(sys.executable).parent / "colcon")
    ws = installed.parents[1]
    args = ["--base-paths", "src", "--build-base", "build", "--install-base", "install"]
    tests = ["test/unit/kinematics/test_model.py", "test/unit/kinematics/test_errata.py"]
    proc = subprocess.run(
        [colcon, "test", *args, "--pytest-args", *tests],
        cwd=ws, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    res = subprocess.run(
        [colcon, "test-result", "--test-result-base", "build", "--all"], cwd=ws, capture_output=True, text=True
    )
    summary = re.search(r"Summary: (\d+) tests, (\d+) errors, (\d+) failures", res.stdout)
    assert summary and int(summary[1]) > 10 and summary[2] == summary[3] == "0", res.stdout
