"""`vs6577 iso9283 --ros`: the test paths run over DDS as `vs6577 experiment --path` runs them, and
their ISO figures agree with the offline pipeline's."""

from __future__ import annotations

import json

import pytest
from conftest import run_cli

CUBE = ("--cube-center", "0.40,0,0.50", "--cube-size", "0.2", "--speeds", "100", "--repeat", "2")


def test_the_line_and_the_rectangle_over_ros_give_the_offline_figures(ros_domain, tmp_path):
    tests = ("--tests", "line,rectangle")
    ros = run_cli("iso9283", *CUBE, *tests, "--ros", "--out", tmp_path / "ros")
    assert ros.returncode == 0, ros.stderr
    off = run_cli("iso9283", *CUBE, *tests, "--out", tmp_path / "off")
    assert off.returncode == 0, off.stderr
    a = json.loads((tmp_path / "ros" / "report.json").read_text())
    b = json.loads((tmp_path / "off" / "report.json").read_text())
    assert a["runs"] == "over ROS, sim" and b["runs"] == "offline"
    assert set(a["paths"]) == set(b["paths"]) == {"line_100", "rectangle_100"}
    for key, figs in b["paths"].items():
        for name in ("AT_p_mm", "AV_pct", "CR_mm", "CO_mm"):
            if name in figs:
                assert a["paths"][key][name] == pytest.approx(figs[name], rel=0.02, abs=0.02), (key, name)
    # each run left its bag and report: the figures come from recorded runs
    runs = sorted(p.relative_to(tmp_path / "ros" / "runs") for p in (tmp_path / "ros" / "runs").glob("*/run_*/bag"))
    assert [str(p.parent) for p in runs] == [
        "line_100/run_1",
        "line_100/run_2",
        "rectangle_100/run_1",
        "rectangle_100/run_2",
    ]
