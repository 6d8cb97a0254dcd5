"""`vs6577 identify`: known-answer tests on bags simulated with a known servo.

The "robot" of these bags is the offline pipeline (the same servo code as the driver) with
per-joint-different, non-default parameters, measurement noise and encoder quantisation; the
bags are real rosbag2 files read back by the package's reader.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import BRIEF, run_cli

from vs6577_driver.servo_params import ServoParams, load_servo_file
from vs6577_eval import identify, offline
from vs6577_eval.bag import synth
from vs6577_eval.bag.read import load
from vs6577_eval.blas import one_blas_thread
from vs6577_eval.metrics import AXES
from vs6577_kinematics.model import VS6577

DT = 1.0 / 1024.0
ROBOT = synth.known_servo()  # J5's speed limited to 2 rad/s, J3's acceleration to 12 rad/s^2
# the joints the experiment moves with a step (the paper's step reference) and those it moves
# only smoothly (J1, J6 turn with the circle); J4 does not move at all
STEPPED = (1, 2, 4)
SMOOTH = (0, 5)


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread():
    one_blas_thread()  # this test process fits, as `vs6577 identify` does


def lag(f: float, z: float, tau: float) -> float:
    return 2.0 * z / (2.0 * math.pi * f) + tau


def rel(a: float, b: float) -> float:
    return abs(a / b - 1.0)


@pytest.fixture(scope="module")
def step_bag(tmp_path_factory):
    return synth.paper_bag(tmp_path_factory.mktemp("id") / "step", BRIEF, servo=ROBOT, step=True, tracking_error=False)


@pytest.fixture(scope="module")
def smooth_bag(tmp_path_factory):
    return synth.paper_bag(tmp_path_factory.mktemp("id") / "smooth", BRIEF, servo=ROBOT, tracking_error=False)


@pytest.fixture(scope="module")
def step_fit(step_bag):
    return identify.identify([load(step_bag, poses=False)], [str(step_bag)])


def test_a_step_run_identifies_every_parameter_within_3_percent(step_fit):
    fits = step_fit.joints
    for j in STEPPED:
        jf = fits[j]
        assert jf.identified, jf.note
        assert rel(jf.natural_hz, ROBOT.joint("natural_hz")[j]) < 0.03, (j, jf.natural_hz)
        assert rel(jf.damping, ROBOT.joint("damping")[j]) < 0.03, (j, jf.damping)
        assert rel(jf.dead_time_s, ROBOT.joint("dead_time_s")[j]) < 0.03, (j, jf.dead_time_s)
        assert rel(jf.noise_rad, 2e-5) < 0.03, (j, jf.noise_rad)
        assert jf.encoder_counts == 2**20
        assert jf.vaf_percent > 99.9
        assert jf.residual_rms_rad < 1.1 * math.hypot(2e-5, 2 * math.pi / 2**20 / math.sqrt(12))
        assert "only the lag" not in jf.note
        # the reported uncertainty covers the error
        for key, truth in (("natural_hz", ROBOT.joint("natural_hz")[j]), ("damping", ROBOT.joint("damping")[j])):
            assert abs(getattr(jf, key) - truth) < 5 * jf.stderr[key] + 1e-3 * truth, (j, key)
    # the limits that acted, and only those
    assert fits[4].velocity_limit is not None and rel(fits[4].velocity_limit, 2.0) < 0.03
    assert fits[2].acceleration_limit is not None and rel(fits[2].acceleration_limit, 12.0) < 0.03
    assert fits[2].velocity_limit is None
    assert fits[1].velocity_limit is None  # J2 never reached its speed limit on this run


def test_joints_moved_only_smoothly_give_their_lag_and_say_so(step_fit):
    for j in SMOOTH:
        jf = step_fit.joints[j]
        truth = lag(ROBOT.joint("natural_hz")[j], ROBOT.joint("damping")[j], ROBOT.joint("dead_time_s")[j])
        assert rel(jf.lag_s, truth) < 0.03, (j, jf.lag_s, truth)
        # never a confident wrong answer: either the split is within 3 % or the fit says it is not known
        split_ok = all(
            rel(getattr(jf, k), v) < 0.03
            for k, v in (("natural_hz", ROBOT.joint("natural_hz")[j]), ("damping", ROBOT.joint("damping")[j]))
        )
        assert split_ok or "only the lag is well determined" in jf.note, (j, jf)
        assert rel(jf.noise_rad, 2e-5) < 0.03
    assert any("only the lag" in step_fit.joints[j].note for j in SMOOTH)  # J6: 9 Hz behind a smooth turn
    j4 = step_fit.joints[3]
    assert not j4.identified and "hardly moved" in j4.note


def test_the_servo_file_round_trips_into_the_driver_format(step_fit, tmp_path):
    path = tmp_path / "servo.yaml"
    path.write_text(identify.to_yaml(step_fit))
    loaded = load_servo_file(path)
    fitted = step_fit.servo()
    for name in ("natural_hz", "damping", "dead_time_s", "noise_rad"):
        assert np.allclose(loaded.joint(name), fitted.joint(name), rtol=1e-5, atol=1e-9), name
    assert loaded.joint("encoder_counts") == (2**20,) * 6  # J4 takes the others' resolution
    assert loaded.velocity_limit[4] == pytest.approx(2.0, rel=0.03)
    assert loaded.velocity_limit[0] == pytest.approx(VS6577.velocity[0], rel=1e-7)  # never acted: the model's


def test_resimulating_the_commands_reproduces_the_runs_circle_rmse_within_5_percent(smooth_bag, step_bag, step_fit):
    """The paper's question: does the calibrated simulation give the robot's numbers?"""
    from vs6577_eval import analyze

    # Every axis of both runs, the smooth run's small z error too (0.03 mm beside 7 mm in 3-D: it
    # follows the difference of the joints' lags, which a smooth run does show).
    for bag, fit in ((step_bag, step_fit), (smooth_bag, None)):
        data = load(bag)
        fit = fit or identify.identify([load(bag, poses=False)], [str(bag)])
        robot = analyze.analyse(data, lag=False)["phases"]["circle"]["rmse_m"]
        sim = offline.replay(data, fit.servo()).report["phases"]["circle"]["rmse_m"]
        default = offline.replay(data, ServoParams()).report["phases"]["circle"]["rmse_m"]
        for axis in AXES:
            assert rel(sim[axis], robot[axis]) < 0.05, (bag.name, axis, sim[axis], robot[axis])
        # and the default servo does not: the test can fail
        assert rel(default["3d"], robot["3d"]) > 0.2


def test_a_smooth_run_identifies_the_lag_of_every_moving_joint(smooth_bag):
    fit = identify.identify([load(smooth_bag, poses=False)], [str(smooth_bag)], workers=1)
    for j in (*STEPPED, *SMOOTH):
        jf = fit.joints[j]
        truth = lag(ROBOT.joint("natural_hz")[j], ROBOT.joint("damping")[j], ROBOT.joint("dead_time_s")[j])
        assert rel(jf.lag_s, truth) < 0.03, (j, jf.lag_s, truth)


def test_identify_command_writes_a_file_offline_loads(step_bag, tmp_path):
    out = tmp_path / "servo.yaml"
    r = run_cli("identify", step_bag, "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    assert "joint_5" in r.stdout and "wrote" in r.stdout
    r = run_cli("offline", "--servo", out, "--no-lag")
    assert r.returncode == 0, r.stderr
    assert "circle" in r.stdout


def test_a_bag_without_commands_is_refused_with_the_reason(tmp_path):
    import vs6577_kinematics as kin
    from vs6577_eval import reference

    traj = reference.generate(BRIEF)
    t = 10**9 + np.round(traj.t * 1e9).astype(np.int64)
    pose = np.hstack([traj.positions, kin.matrix_to_quaternion(traj.poses)])
    bag = synth.write_bag(tmp_path / "poses", t, pose, t, pose, {"circle": (int(t[0]), int(t[-1]))}, healthy=False)
    r = run_cli("identify", bag, "--quiet")
    assert r.returncode == 2
    assert "joint_command" in r.stderr and "Traceback" not in r.stderr


def test_an_output_that_cannot_be_written_is_refused_before_the_fit_and_nothing_is_lost(step_bag, tmp_path):
    r = run_cli("identify", step_bag, "--out", "/dev/full", "--quiet")
    assert r.returncode == 2 and "/dev/full is not a regular file" in r.stderr, r.stderr
    assert "joint_5" not in r.stdout  # refused before the fit, not after it
    # a bag whose path is not UTF-8 (it goes into the YAML's header): the file is written, as UTF-8
    odd = tmp_path / bytes([98, 0xFF, 103]).decode("utf-8", "surrogateescape")
    odd.symlink_to(step_bag)
    out = tmp_path / "servo.yaml"
    out.write_text("previous: servo\n")
    r = run_cli("identify", odd, "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    text = out.read_bytes().decode("utf-8")  # valid UTF-8 throughout
    assert "natural_hz" in text and load_servo_file(out)


def test_a_write_that_fails_half_way_leaves_the_previous_file(tmp_path):
    from vs6577_eval.outfile import atomic_open

    out = tmp_path / "comparison.md"
    out.write_text("the previous comparison\n")
    with pytest.raises(RuntimeError), atomic_open(out) as f:
        f.write("half of a new one")
        raise RuntimeError("the disk filled up")
    assert out.read_text() == "the previous comparison\n"
    assert [p.name for p in tmp_path.iterdir()] == ["comparison.md"]  # no temporary file left


def test_joint_states_with_a_gripper_joint_first_are_read_by_name(step_bag, step_fit, tmp_path):
    # as many real arms publish them: another joint first, the arm's six after it
    from vs6577_eval import analyze

    names = ["gripper_joint", "joint_3", "joint_1", "joint_2", "joint_6", "joint_4", "joint_5"]
    odd = synth.paper_bag(tmp_path / "gripper", BRIEF, servo=ROBOT, step=True, tracking_error=False, js_names=names)
    plain, mixed = load(step_bag), load(odd)
    np.testing.assert_array_equal(mixed.joints.v, plain.joints.v)
    a, b = analyze.analyse(mixed, lag=False), analyze.analyse(plain, lag=False)
    assert a["phases"]["circle"]["joint_rmse_rad"] == b["phases"]["circle"]["joint_rmse_rad"]
    assert max(a["phases"]["circle"]["joint_rmse_rad"]) < 0.05  # not shifted by a column
    fit = identify.identify([load(odd, poses=False)], [str(odd)])
    np.testing.assert_array_equal([j.natural_hz for j in fit.joints], [j.natural_hz for j in step_fit.joints])
    # a joint missing is named
    short = synth.paper_bag(tmp_path / "short", BRIEF, servo=ROBOT, tracking_error=False, js_names=names[:-1])
    r = run_cli("identify", short, "--quiet")
    assert r.returncode == 2 and "missing ['joint_5']" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_a_stray_stamp_far_from_the_run_does_not_size_the_time_grid(step_bag, step_fit):
    # one joint_states stamped 0 (an unset header) or hours away: the grid spans the run only
    import dataclasses

    from vs6577_eval.metrics import Track

    data = load(step_bag, poses=False)
    js = data.joints
    for stray in (0, int(js.t[-1]) + 10**9 * 3600 * 24 * 365):
        bad = dataclasses.replace(data, joints=Track.of(np.r_[js.t, stray], np.vstack([js.v, js.v[:1]])), windows_ns={})
        seg = identify.segment(bad, "stray")
        assert seg.u.shape[0] <= (int(js.t[-1]) - int(js.t[0])) / (seg.dt * 1e9) + 2
        fit = identify.identify([bad], ["stray"])
        np.testing.assert_allclose(
            [j.natural_hz for j in fit.joints], [j.natural_hz for j in step_fit.joints], rtol=1e-6
        )
