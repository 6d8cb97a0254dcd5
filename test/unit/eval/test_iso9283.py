"""ISO 9283 characteristics on attained paths whose answer is known, and the test cube and paths."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import run_cli

from vs6577_eval import metrics, reference
from vs6577_eval.iso9283 import cube as cubes
from vs6577_eval.iso9283.characteristics import corner_figures, path_figures, pose_figures, velocity_figures
from vs6577_eval.metrics import Track
from vs6577_eval.paths import check, parse, sample

NS = 1_000_000_000


def circle(t: np.ndarray, r: float = 0.05, period: float = 10.0) -> np.ndarray:
    a = 2 * math.pi * t / period
    return np.stack([0.3 + r * np.cos(a), r * np.sin(a), np.full_like(t, 0.6)], axis=1)


T = np.arange(0, 10.0, 1 / 1024)
COMMAND = circle(T)


@pytest.mark.parametrize("lag_s", [0.0, 0.109, 0.5])
def test_an_offset_gives_exactly_that_at_and_a_lag_changes_nothing(lag_s):
    offset = np.array([0.0, 0.0, 0.0012])  # normal to the circle's plane: every cut moves by it
    attained = circle(T - lag_s) + offset
    extra = circle(np.arange(-1.0, 0.0, 1 / 1024) - lag_s) + offset  # the path before the window, as a run has it
    pf = path_figures(COMMAND, [np.vstack([extra, attained])])
    assert pf.at_m == pytest.approx(0.0012, abs=1e-9)
    assert pf.rt_m == 0.0  # one run: no repeatability


def test_a_time_shifted_copy_has_no_path_error_but_a_tracking_error_of_shift_times_speed():
    shift = 0.1
    v = 2 * math.pi * 0.05 / 10.0  # m/s
    attained = circle(np.arange(-1.0, 10.0, 1 / 1024) - shift)
    # zero but for the polylines' chords: a cut between two samples falls short of the arc by its sag
    sag = 0.05 * (1 - math.cos(math.pi / 10240))
    assert path_figures(COMMAND, [attained]).at_m < 1.01 * sag
    t_ns = np.round(T * NS).astype(np.int64)
    t_att = np.round(np.arange(-1.0, 10.0, 1 / 1024) * NS).astype(np.int64)
    rep = metrics.evaluate(
        Track(t_ns, COMMAND), Track(t_att, attained), {"circle": (int(t_ns[0]), int(t_ns[-1]))}, estimate_lags=False
    )
    chord = 2 * 0.05 * math.sin(v * shift / (2 * 0.05))  # the straight distance between the two points on the arc
    assert rep["phases"]["circle"]["rmse_m"]["3d"] == pytest.approx(chord, rel=1e-6)
    assert chord == pytest.approx(v * shift, rel=1e-3)


def test_gaussian_scatter_gives_rt_of_the_rayleigh_mean_plus_three_sigma():
    # each run moved by its own isotropic Gaussian offset in the plane normal to the path: the
    # distances from the barycentre are Rayleigh, mean sigma sqrt(pi/2), std sigma sqrt((4 - pi)/2)
    rng = np.random.default_rng(7)
    sigma, runs = 0.0002, 4000
    line = np.stack([np.linspace(0.3, 0.4, 200), np.zeros(200), np.full(200, 0.6)], axis=1)
    offsets = np.zeros((runs, 3))
    offsets[:, 1:] = rng.normal(0.0, sigma, (runs, 2))
    pf = path_figures(line, [line + o for o in offsets], points=20)
    expected = sigma * (math.sqrt(math.pi / 2) + 3 * math.sqrt((4 - math.pi) / 2))
    assert pf.rt_m == pytest.approx(expected, rel=0.03)
    assert pf.at_m < 4 * sigma / math.sqrt(runs)  # the barycentre is the command to sampling error


def test_a_known_corner_overshoot_and_rounding_are_measured():
    # along x to the corner at the origin, then along y; the attained path overshoots by 2 mm in x
    # before it turns, or cuts the corner with a 10 mm arc
    s = np.linspace(0, 1, 2001)
    a = np.stack([-0.1 + 0.1 * s, 0 * s, 0 * s], axis=1)
    over = np.stack([0.002 * np.sin(math.pi * s), 0.1 * s, 0 * s], axis=1)
    overshoot = np.vstack([a, over])
    x, y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    cr, co = corner_figures(np.zeros(3), x, y, overshoot)
    assert co == pytest.approx(0.002, abs=1e-6) and cr == pytest.approx(0.0, abs=1e-9)
    rho = 0.01
    th = np.linspace(-math.pi / 2, 0, 500)
    arc = np.stack([-rho + rho * np.cos(th) + 0 * th, rho + rho * np.sin(th), 0 * th], axis=1)
    rounded = np.vstack([a[a[:, 0] <= -rho], arc, np.stack([0 * s, rho + 0.09 * s, 0 * s], axis=1)])
    cr, co = corner_figures(np.zeros(3), x, y, rounded)
    assert cr == pytest.approx(rho * (math.sqrt(2) - 1), rel=1e-4)
    assert co == 0.0  # it cuts the corner: never beyond the second side


def test_velocity_and_pose_figures_of_known_samples():
    speeds = [np.full(100, 0.102), np.full(100, 0.098), np.array([0.099, 0.103, 0.101])]
    av, rv, fv = velocity_figures(0.1, speeds)
    means = np.array([0.102, 0.098, 0.101])
    assert av == pytest.approx(100 * (means.mean() - 0.1) / 0.1)
    assert rv == pytest.approx(100 * 3 * means.std(ddof=1) / 0.1)
    assert fv == pytest.approx(100 * 0.004 / 0.1)
    X = np.array([[1.0, 0, 0], [1.002, 0, 0], [1.0, 0.002, 0], [1.002, 0.002, 0]])
    ap, rp = pose_figures(np.array([1.0, 0.0, 0.0]), X)
    assert ap == pytest.approx(math.hypot(0.001, 0.001))
    assert rp == pytest.approx(math.hypot(0.001, 0.001))  # all four at one distance: no spread


def test_the_test_cube_its_points_and_paths_run_within_the_arm():
    cube = cubes.Cube((0.40, 0.0, 0.50), 0.20)
    assert cube.reachable()
    assert not cubes.Cube((0.40, 0.0, 0.50), 0.80).reachable()
    pts = cube.pose_points()
    np.testing.assert_allclose(pts[0], cube.centre)
    c = cube.corners
    diag = np.linalg.norm(c[2] - c[0])
    for k in range(4):
        assert np.linalg.norm(pts[1 + k] - c[k]) == pytest.approx(0.1 * diag)
        assert abs((pts[1 + k] - pts[0]) @ cube.normal) < 1e-12  # in the test plane
    for name, data in cubes.path_specs(cube, 0.1).items():
        traj = sample(parse({"name": name, **data}))
        check(traj)
        test = traj.positions[
            np.isin(traj.phase, [i for i, p in enumerate(traj.phases) if p not in ("approach", "home")])
        ]
        assert np.abs((test - pts[0]) @ cube.normal).max() < 1e-9, name  # the test paths lie in the plane
    check(sample(parse({"name": "poses", **cubes.pose_spec(cube)})))


def test_the_command_writes_its_report_and_path_files_and_refuses_bad_options(tmp_path):
    out = tmp_path / "iso"
    p = run_cli(
        "iso9283",
        "--cube-center",
        "0.40,0,0.50",
        "--cube-size",
        "0.2",
        "--speeds",
        "50",
        "--repeat",
        "2",
        "--noise",
        "2e-5",
        "--out",
        out,
    )
    assert p.returncode == 0, p.stderr
    rep = json.loads((out / "report.json").read_text())
    assert set(rep["paths"]) == {"line_50", "circle_large_50", "circle_small_50", "rectangle_50"}
    line = rep["paths"]["line_50"]
    assert 0.0 < line["RT_p_mm"] < 1.0 and line["points"] == 200  # noise scatters the two runs
    assert {"AV_pct", "RV_pct", "FV_pct"} <= set(line) and {"CR_mm", "CO_mm"} <= set(rep["paths"]["rectangle_50"])
    assert set(rep["poses"]) == {"P1", "P2", "P3", "P4", "P5"}
    assert "| line | 50 %" in (out / "report.md").read_text()
    for f in (out / "paths").glob("*.yaml"):  # each runs over ROS as it is: `vs6577 experiment --path`
        reference.load(f)
    for args, why in (
        (("--repeat", "1"), "--repeat takes at least 2 runs"),
        (("--cube-size", "0.2"), "give --cube-center and --cube-size together"),
        (("--cube-center", "0.4,0,0.5", "--cube-size", "0.9"), "leaves the reachable space"),
        (("--speeds", "0,50"), "each speed is a percentage in (0, 100]"),
        (("--set", "driver.nosuch=1"), "driver has no parameter 'nosuch'"),
    ):
        p = run_cli("iso9283", *args, "--out", tmp_path / "bad")
        assert p.returncode == 2 and why in p.stderr and "Traceback" not in p.stderr, (args, p.stderr)
