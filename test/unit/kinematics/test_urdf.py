"""The URDF: generated from the model YAML, checked by an independent library (yourdfpy) against our FK."""

from __future__ import annotations

import dataclasses
import io
import subprocess
import sys

import numpy as np
import pytest

import vs6577_kinematics as kin
from vs6577_kinematics import urdf
from vs6577_kinematics.model import load_model

REPO = __import__("pathlib").Path(__file__).resolve().parents[3]


def load(text: str):
    import yourdfpy  # here, not at collection: trimesh's import costs every pytest worker 0.5 s

    return yourdfpy.URDF.load(
        io.StringIO(text), build_scene_graph=True, load_meshes=False, build_collision_scene_graph=False
    )


def test_the_xacro_is_the_models():
    model = load_model(REPO / "config" / "vs6577_model.yaml")
    assert (REPO / "urdf" / "vs6577.urdf.xacro").read_text() == urdf.xacro_text(model)


def test_tool0_matches_forward_kinematics_at_1000_configurations(rng):
    robot = load(urdf.urdf())
    assert [j for j in robot.actuated_joint_names] == list(kin.VS6577.joint_names)
    lo, hi = kin.VS6577.limits_array()
    qs = rng.uniform(lo, hi, size=(1000, 6))
    worst = 0.0
    for q in qs:
        robot.update_cfg(q)
        T = robot.get_transform("tool0", "base_link")
        worst = max(worst, float(np.abs(T - kin.forward(q)).max()))
    assert worst <= 1e-9, worst
    # home: TCP (0.598, 0, 0.790), rotation Ry(90 deg)
    robot.update_cfg(np.array(kin.VS6577.home))
    assert np.allclose(robot.get_transform("tool0", "base_link")[:3, 3], (0.598, 0.0, 0.790), atol=1e-12)


def test_limits_are_the_models():
    robot = load(urdf.urdf())
    for i, name in enumerate(kin.VS6577.joint_names):
        j = robot.joint_map[name]
        assert j.type == "revolute"
        assert j.limit.lower == pytest.approx(kin.VS6577.lower[i], abs=1e-12)
        assert j.limit.upper == pytest.approx(kin.VS6577.upper[i], abs=1e-12)
        assert j.limit.velocity == pytest.approx(kin.VS6577.velocity[i], abs=1e-12)
    links = {link.name for link in robot.robot.links}
    assert {"base_link", "flange", "tool0"} | {f"link_{i}" for i in range(1, 7)} <= links


def test_the_tool_option_moves_tool0(rng):
    out = subprocess.run(
        [sys.executable, "-m", "vs6577_eval.cli", "urdf", "--tool", "0,0,0.1"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    robot = load(out.stdout)
    tool = np.eye(4)
    tool[2, 3] = 0.1
    model = dataclasses.replace(kin.VS6577, tool=tool)
    for q in rng.uniform(*kin.VS6577.limits_array(), size=(50, 6)):
        robot.update_cfg(q)
        assert np.abs(robot.get_transform("tool0", "base_link") - kin.forward(q, model)).max() <= 1e-9
    bad = subprocess.run(
        [sys.executable, "-m", "vs6577_eval.cli", "urdf", "--tool", "0,0"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "X,Y,Z" in bad.stderr
