"""Path files and the one trajectory engine: the paper's file is the paper's experiment, each
example runs, time laws keep their limits, and a path that cannot run is named where it fails."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

import vs6577_kinematics as kin
from vs6577_eval import offline, reference
from vs6577_eval.paths import PathError, check, load_path, parse, sample

REPO = Path(__file__).resolve().parents[3]
PATHS = REPO / "config" / "paths"
EXAMPLES = ("square", "figure_eight", "pick_and_place", "circle_poses")
DOWN = [0, 180, 0]


@functools.cache
def example(name: str) -> reference.Trajectory:
    return reference.load(PATHS / f"{name}.yaml")


def path(*segments: dict, start: object = "home", rate: float = 512.0) -> reference.Trajectory:
    spec = parse({"name": "t", "start": start, "rate_hz": rate, "segments": list(segments)})
    traj = sample(spec)
    check(traj)
    return traj


APPROACH = {"name": "approach", "move_pose": {"xyz": [0.35, 0.0, 0.60], "rpy_deg": DOWN}, "duration_s": 3.0}


@pytest.mark.parametrize(("name", "step"), [("short", False), ("paper_sim", False), ("short", True)])
def test_the_paper_file_is_the_paper_experiment(name, step):
    file = reference.load(PATHS / "paper.yaml", name, step)
    code = reference.generate(reference.profile(name, step=step))
    assert file.phases == code.phases == reference.PHASES
    assert len(file) == len(code)
    np.testing.assert_array_equal(file.phase, code.phase)
    np.testing.assert_allclose(file.t, code.t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(file.poses, code.poses, rtol=0, atol=1e-9)
    np.testing.assert_allclose(file.q, code.q, rtol=0, atol=1e-9)
    for phase in reference.PHASES:
        np.testing.assert_allclose(file.windows[phase], code.windows[phase], rtol=0, atol=1e-9)


def test_the_paper_file_without_a_profile_is_the_short_profile():
    own, short = reference.load(PATHS / "paper.yaml"), reference.load(PATHS / "paper.yaml", "short")
    np.testing.assert_array_equal(own.poses, short.poses)
    with pytest.raises(PathError, match=r"no profile 'fast'; it has \['paper', 'paper_sim', 'short'\]"):
        reference.load(PATHS / "paper.yaml", "fast")


def test_offline_figures_of_the_paper_file_equal_the_experiments():
    by_file = offline.run(reference.load(PATHS / "paper.yaml", "short"), estimate_lags=False).report["phases"]
    by_code = offline.run(reference.profile("short"), estimate_lags=False).report["phases"]
    assert list(by_file) == list(by_code) == [*reference.PHASES, "overall"]
    for phase in by_code:
        for a in ("x", "y", "z", "3d"):
            assert by_file[phase]["rmse_m"][a] == pytest.approx(by_code[phase]["rmse_m"][a], abs=1e-8)


@pytest.mark.parametrize("name", EXAMPLES)
def test_each_example_runs_and_its_phases_are_its_segments(name):
    traj = example(name)
    spec = load_path(PATHS / f"{name}.yaml")
    assert traj.phases == tuple(s.name for s in spec.segments)
    assert list(np.unique(traj.phase)) == list(range(len(traj.phases)))
    assert np.all(np.diff(traj.phase) >= 0)
    starts = [traj.windows[p][0] for p in traj.phases]
    ends = [traj.windows[p][1] for p in traj.phases]
    assert starts[1:] == ends[:-1] and starts[0] == 0.0
    # continuous: the step across each boundary no larger than the steps beside it
    step = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1)
    for b in np.flatnonzero(np.diff(traj.phase)):
        assert step[b] <= 1.5 * max(step[b - 1], step[b + 1]) + 1e-9, (traj.phases[traj.phase[b]], step[b - 1 : b + 2])
    np.testing.assert_allclose(kin.forward_batch(traj.q)[:, :3, 3], traj.positions, atol=1e-9)
    np.testing.assert_allclose(traj.q[-1], kin.VS6577.home, atol=1e-9)  # each ends where it started


def test_the_square_is_square():
    traj = example("square")
    corners = {"side_1": (0.35, 0.05), "side_2": (0.25, 0.05), "side_3": (0.25, -0.05), "side_4": (0.35, -0.05)}
    for k, (side, (x, y)) in enumerate(corners.items()):
        p = traj.positions[traj.phase == traj.phases.index(side)]
        a = np.array(list(corners.values())[k - 1] + (0.60,))
        b = np.array((x, y, 0.60))
        d = (b - a) / np.linalg.norm(b - a)
        off = (p - a) - np.outer((p - a) @ d, d)
        assert np.abs(off).max() < 1e-12  # on the line
        np.testing.assert_allclose(p[-1], b, atol=1e-4)  # the corner, within the last sample's travel
        R = traj.poses[traj.phase == traj.phases.index(side)][:, :3, :3]
        np.testing.assert_allclose(R, np.broadcast_to(kin.rpy_to_matrix((0, math.pi, 0)), R.shape), atol=1e-12)


def test_the_figure_eight_turns_both_ways_through_its_crossing():
    traj = example("figure_eight")
    for loop, centre, sense in (("loop_1", 0.31, 1.0), ("loop_2", 0.39, -1.0)):
        p = traj.positions[traj.phase == traj.phases.index(loop)]
        np.testing.assert_allclose(np.hypot(p[:, 0] - centre, p[:, 1]), 0.04, atol=1e-12)
        ang = np.unwrap(np.arctan2(p[:, 1], p[:, 0] - centre))
        assert sense * (ang[-1] - ang[0]) == pytest.approx(2 * math.pi, abs=0.01)
        np.testing.assert_allclose(p[0], (0.35, 0.0, 0.60), atol=1e-4)


@pytest.mark.parametrize("law", ["trapezoid", "quintic"])
def test_a_line_timed_by_speed_and_acceleration_reaches_both_and_never_exceeds_them(law):
    v, a = 0.08, 0.4
    traj = path(
        APPROACH, {"name": "l", "line": {"xyz": [0.35, 0.15, 0.60]}, "speed": v, "accel": a, "law": law}, rate=2048.0
    )
    p = traj.positions[traj.phase == 1]
    dt = 1.0 / traj.rate_hz
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
    acc = np.abs(np.diff(speed)) / dt
    assert 0.99 * v <= speed.max() <= v * (1 + 1e-6)  # the speed limits the duration of both laws here
    assert acc.max() <= a * 1.001  # finite differences of the exact law
    if law == "trapezoid":  # its ramps are made from the acceleration: they reach it
        assert acc.max() >= 0.97 * a
    length = 0.15
    assert traj.windows["l"][1] - traj.windows["l"][0] >= length / v


def test_a_joint_move_timed_by_fractions_of_the_limits_keeps_them():
    traj = path({"name": "m", "move_joint": {"joints_deg": [60, 20, 100, 30, 40, 90]}, "speed": 0.5, "accel": 0.25})
    dt = 1.0 / traj.rate_hz
    vel = np.abs(np.diff(traj.q, axis=0)) / dt
    acc = np.abs(np.diff(traj.q, axis=0, n=2)) / dt**2
    v_lim, a_lim = 0.5 * np.asarray(kin.VS6577.velocity), 0.25 * np.asarray(kin.VS6577.acceleration)
    assert np.all(vel.max(axis=0) <= v_lim * (1 + 1e-6)) and np.all(acc.max(axis=0) <= a_lim * 1.001)
    # the joint that takes longest reaches its share of one limit: the move is no slower than it must be
    assert np.any(vel.max(axis=0) >= 0.99 * v_lim) or np.any(acc.max(axis=0) >= 0.97 * a_lim)


def test_a_line_with_rpy_slerps_to_it_and_a_tum_file_replays_the_same_line(tmp_path):
    line = {
        "name": "l",
        "line": {"xyz": [0.35, 0.1, 0.60], "rpy_deg": [0, 180, 30]},
        "duration_s": 2.0,
    }
    traj = path(APPROACH, line)
    R_end = traj.poses[-1, :3, :3]
    np.testing.assert_allclose(R_end, kin.rpy_to_matrix((0, math.pi, math.radians(30))), atol=1e-9)
    seg = traj.phase == 1
    ts = traj.t[seg] - traj.t[seg][0]
    rows = np.hstack([ts[:, None], traj.positions[seg], kin.matrix_to_quaternion(traj.poses[seg])])
    f = tmp_path / "line.txt"
    np.savetxt(f, rows, header="t x y z qx qy qz qw")
    csv = tmp_path / "line.csv"  # the same as CSV, with its column names
    np.savetxt(csv, rows, delimiter=",", header="t,x,y,z,qx,qy,qz,qw", comments="")
    for file in (f, csv):
        replay = path(APPROACH, {"name": "replay", "tum": {"file": str(file)}})
        assert replay.windows["replay"][1] - replay.windows["replay"][0] == pytest.approx(2.0)
        m = min(seg.sum(), (replay.phase == 1).sum())
        np.testing.assert_allclose(replay.positions[replay.phase == 1][:m], traj.positions[seg][:m], atol=1e-9)


@pytest.mark.parametrize(
    ("segments", "fragment"),
    [
        ([{"name": "x", "line": {"xyz": [0.3, 0, 0.6]}}], r"give duration_s, or both speed and accel"),
        ([{"name": "x", "wiggle": {}}], r"give exactly one of \['move_joint'"),
        ([{"name": "x", "dwell": {}, "duration_s": 1, "sped": 2}], r"unknown key\(s\) \['sped'\]"),
        ([{"name": "a", "dwell": {}, "duration_s": 1}, {"name": "a", "dwell": {}, "duration_s": 1}], r"\['a'\] repeat"),
        ([{"name": "x", "dwell": {}, "duration_s": -1}], r"duration_s must be in \(0, 3600\], got -1"),
        ([{"name": "x", "line": {"xyz": [0.3, 0, 0.6]}, "duration_s": 1, "law": "cubic"}], r"law must be one of"),
        ([{"name": "x", "move_pose": {"xyz": [0.3, 0, 0.6]}, "duration_s": 1}], r"rpy \(rad\) or rpy_deg is required"),
        ([{"name": "overall", "dwell": {}, "duration_s": 1}], r"other than \['overall', 'done'\]"),
        ([{"name": "done", "dwell": {}, "duration_s": 1}], r"other than \['overall', 'done'\], got 'done'"),
    ],
)
def test_a_malformed_file_is_refused_with_the_field_and_what_is_allowed(segments, fragment):
    with pytest.raises(PathError, match=fragment):
        parse({"segments": segments})


@pytest.mark.parametrize(
    ("segments", "fragment"),
    [
        # J1 to 175 deg: past its 170 deg limit
        (
            [{"name": "far", "move_joint": {"joints_deg": [175, 0, 90, 0, 0, 0]}, "duration_s": 5}],
            r"segment 1 \('far', move_joint\), sample \d+ at t = [\d.]+ s: joint_1 at 17\d\.\d+ deg is outside",
        ),
        # 90 deg of J1 in 0.2 s
        (
            [{"name": "fast", "move_joint": {"joints_deg": [90, 0, 90, 0, 0, 0]}, "duration_s": 0.2}],
            r"segment 1 \('fast', move_joint\), sample \d+ .*joint_1 moves at [\d.]+ deg/s, over its limit 328 deg/s",
        ),
        # a line out of reach
        (
            [APPROACH, {"name": "reach", "line": {"xyz": [1.5, 0, 0.6]}, "duration_s": 5}],
            r"segment 2 \('reach', line\), sample \d+ at t = [\d.]+ s: no inverse kinematics solution",
        ),
        # an arc that does not start where the path is
        (
            [APPROACH, {"name": "c", "circle": {"centre": [0.2, 0, 0.6], "radius": 0.05}, "duration_s": 5}],
            r"segment 'c' \(arc\): the path is at \[0.35, 0.0, 0.6\], 100.0 mm off the arc's radius",
        ),
        # straight down the wrist singularity: tool along J4's axis at the home pose, moved sideways
        (
            [{"name": "sideways", "line": {"xyz": [0.598, 0.05, 0.79]}, "duration_s": 5}],
            r"segment 1 \('sideways', line\), sample 0 .*the wrist is 0.00 deg from its singularity",
        ),
    ],
)
def test_a_path_that_cannot_run_names_its_first_failing_sample(segments, fragment):
    with pytest.raises(PathError, match=fragment):
        path(*segments)


def test_a_tum_file_that_does_not_start_where_the_path_is_is_refused(tmp_path):
    f = tmp_path / "far.txt"
    f.write_text("0 0.40 0 0.6 1 0 0 0\n1 0.41 0 0.6 1 0 0 0\n")
    with pytest.raises(PathError, match=r"its first pose is 50.0 mm and [\d.]+ deg from where the path is"):
        path(APPROACH, {"name": "r", "tum": {"file": str(f)}})
    f.write_text("0 0.40 0 0.6 1 0 0 0\n0 0.41 0 0.6 1 0 0 0\n")
    with pytest.raises(PathError, match=r"far.txt:2: times must increase"):
        path(APPROACH, {"name": "r", "tum": {"file": str(f)}})


def test_a_file_that_is_not_yaml_or_not_there_is_named(tmp_path):
    with pytest.raises(PathError, match=r"cannot read path file .*nope.yaml"):
        load_path(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("segments: [\n")
    with pytest.raises(PathError, match=r"bad.yaml is not valid YAML"):
        load_path(bad)
    bad.write_text(yaml.safe_dump({"segments": [{"name": "x", "dwell": {}}]}))
    with pytest.raises(PathError, match=r"bad.yaml: segment 1 \('x', dwell\): a dwell needs duration_s"):
        load_path(bad)
