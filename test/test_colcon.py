"""colcon build installs what `ros2 run vs6577 <exe>` needs: lib/vs6577/<exe> and the ament index marker."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

EXES = ("trajectory_publisher", "ik_solver", "fk_publisher", "driver", "rmse_evaluator", "vs6577")


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    colcon = shutil.which("colcon") or str(Path(sys.executable).parent / "colcon")
    ws = tmp_path_factory.mktemp("ws")
    src = ws / "src" / "vs6577"
    ignore = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "out", "__pycache__", ".pytest_cache", ".ruff_cache")
    shutil.copytree(REPO, src, ignore=ignore)
    proc = subprocess.run(
        [colcon, "build", "--base-paths", "src", "--build-base", "build", "--install-base", "install"],
        cwd=ws, capture_output=True, text=True, timeout=600,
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


@pytest.mark.parametrize("exe", EXES)
def test_installed_executable_answers_help(installed, exe):
    site = next((installed / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(installed))
    proc = subprocess.run([sys.executable, str(installed / "lib" / "vs6577" / exe), "--help"], capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert ("Topics" in proc.stdout) or ("usage: vs6577" in proc.stdout)
    # and it runs the installed copy, not this checkout
    probe = subprocess.run(
        [sys.executable, "-c", "import vs6577_kinematics, sys; print(vs6577_kinematics.__file__)"], capture_output=True, text=True, env=env, cwd="/"
    )
    assert str(site) in probe.stdout


def test_launch_file_names_installed_executables():
    text = (REPO / "launch" / "experiment.launch.py").read_text()
    compile(text, "experiment.launch.py", "exec")
    for exe in EXES[:-1]:
        assert f'executable="{exe}"' in text
