"""Lint is part of the tests: ruff with the repo's ruff.toml."""

from __future__ import annotations

import shutil
import subprocess
import sys

from conftest import REPO


def test_ruff_clean():
    ruff = shutil.which("ruff") or str(REPO / ".venv" / "bin" / "ruff")
    proc = subprocess.run([ruff, "check", "--no-cache", str(REPO)], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_core_has_no_ros_imports():
    # The pure core must import without rclpy: run it in a clean interpreter with rclpy hidden.
    code = (
        "import sys; sys.modules['rclpy'] = None\n"
        "import vs6577_kinematics, vs6577_driver, vs6577_eval\n"
        "print('ok')\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr
