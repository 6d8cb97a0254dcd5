"""Model-based feedforward: the shaped commands make the modelled servo follow the reference
exactly, a model that is off still helps, and commands a path asks beyond the limits saturate, and
say so."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from conftest import CIRCLE_POSES, run_cli
from hypothesis import given, settings
from hypothesis import strategies as st

from vs6577_driver.feedforward import Shaping, StreamShaper, check, cycle_advance, inverse, preroll, shape
from vs6577_driver.reference_filter import FilterError, gaussian_taps
from vs6577_driver.saturation import Saturator, saturate, violation
from vs6577_driver.servo import ServoModel
from vs6577_driver.servo_params import ServoParams
from vs6577_eval import offline, reference
from vs6577_eval.paths.laws import quintic
from vs6577_kinematics.model import VS6577

DT = 1.0 / 1024
HOME = np.array([0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0])


def smooth(t: np.ndarray) -> np.ndarray:
    """A joint reference from rest to rest: each joint a quintic swing (the acceleration continuous)
    after 0.5 s at rest, so a command the dead time holds back has been sent before it moves."""
    return HOME + quintic((t - 0.5) / 3.0)[:, None] * np.array([0.3, -0.2, 0.25, 0.4, -0.3, 0.5])


@pytest.mark.parametrize(
    ("dead_time_s", "tol_rad"),
    [
        (0.0, 1e-9),
        (20 * DT, 1e-9),  # whole periods: the command waits in the model's pipe, exactly
        # 12.6 periods: the model reads the fraction between two positions (linear), where the
        # shaping shifts the reference in time; the two differ by ~w (1 - w) dt^2 q'' / 2
        (0.0123, 1e-5),
    ],
)
def test_the_modelled_servo_follows_the_shaped_commands(dead_time_s, tol_rad):
    # each cycle's command is the one stamped for it; the position a cycle reports is the one its
    # own step reached, so the command answers to the reference a period later: advance -dt
    servo = ServoParams(dead_time_s=dead_time_s)
    t = np.arange(0, 4.5, DT)
    y = smooth(t)
    u, sat = shape(t, y, Shaping(servo, DT, advance_s=-DT))
    assert sat.samples == 0  # inside the limits: the inverse itself
    model = ServoModel(servo, DT, HOME.tolist())
    out = []
    for c in u:
        model.step(c.tolist())
        out.append(model.measured())
    err = np.abs(np.array(out) - y)
    assert err.max() < tol_rad, err.max()
    unshaped = ServoModel(servo, DT, HOME.tolist())
    lagged = []
    for c in y:
        unshaped.step(c.tolist())
        lagged.append(unshaped.measured())
    assert np.abs(np.array(lagged) - y).max() > 1e-3  # without it the servo lags by millimetres' worth


def test_offline_feedforward_from_the_servos_own_model_tracks_the_circle_below_20_micrometres():
    none = offline.run(reference.profile("short"), command_delay_s=0.03, estimate_lags=False).report["phases"]
    own = offline.run(reference.profile("short"), command_delay_s=0.03, estimate_lags=False, feedforward=ServoParams())
    ph = own.report["phases"]
    assert none["circle"]["rmse_m"]["3d"] > 1e-3  # 1.74 mm of lag without it
    assert ph["circle"]["rmse_m"]["3d"] <= 20e-6
    assert ph["transition"]["rmse_m"]["3d"] <= 0.2e-3 and ph["return"]["rmse_m"]["3d"] <= 0.2e-3


@pytest.mark.parametrize(
    "wrong", [{"natural_hz": 3.2}, {"natural_hz": 4.8}, {"dead_time_s": 0.01}], ids=["bw-20%", "bw+20%", "dead+10ms"]
)
def test_a_model_20_percent_or_10_ms_off_is_still_five_times_better_than_none(wrong):
    none = offline.run(reference.profile("short"), command_delay_s=0.03, estimate_lags=False).report["phases"]
    off = offline.run(
        reference.profile("short"),
        command_delay_s=0.03,
        estimate_lags=False,
        feedforward=dataclasses.replace(ServoParams(), **wrong),
    ).report["phases"]
    assert none["circle"]["rmse_m"]["3d"] >= 5 * off["circle"]["rmse_m"]["3d"]


def _inside(t: np.ndarray, u: np.ndarray, servo: ServoParams) -> None:
    check(t, u, servo)  # FeedforwardError at the first command outside a limit


def test_commands_a_path_asks_beyond_the_limits_saturate_and_say_where():
    t = np.arange(0, 1.0, DT)
    servo = ServoParams()
    how = Shaping(servo, DT, cycle_advance(0.03, DT))
    q = np.tile(HOME, (len(t), 1))
    q[:, 0] = math.radians(169.9) * np.clip(t / 0.5, 0, 1) ** 2  # J1 arrives at 169.9 deg still accelerating
    u, sat = shape(t, q, how)
    _inside(t, u, servo)
    assert sat.samples > 0 and sat.per_joint[0] == sat.samples and not any(sat.per_joint[1:])
    assert re.match(r"joint_1 at t = [\d.]+ s is 17\d\.\d+ deg, outside \[-170, 170\]", sat.first), sat.first
    assert "saturated" in sat.message() and "joint_1" in sat.message()
    # where nothing asks for more, the limiter gives the inverse itself
    t_ok, y_ok = preroll(np.arange(0, 4.5, DT), smooth(np.arange(0, 4.5, DT)), how)
    ok = inverse(t_ok, y_ok, how)
    held, none = saturate(t_ok, ok, servo)
    np.testing.assert_array_equal(held, ok)
    assert none.samples == 0
    # a step: its inverse is an impulse far past the limits; held to them, it is a move at the limits
    step = np.tile(HOME, (len(t), 1))
    step[len(t) // 2 :, 1] += 0.2
    u, sat = shape(t, step, Shaping(servo, DT))
    _inside(t, u, servo)
    assert sat.per_joint[1] > 0 and sat.first.startswith("joint_2 at t = 0.499 s")
    a = np.diff(u[:, 1], 2) / DT**2
    assert np.abs(a).max() == pytest.approx(servo.acceleration_limit[1], rel=1e-6)  # as fast as allowed
    assert abs(u[-1, 1] - step[-1, 1]) < 1e-9  # and there in the end, never overshooting on the way
    assert (u[:, 1] <= step[-1, 1] + 1e-12).all()


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.floats(0.05, 3.0), st.sampled_from([0.001, 0.008]))
def test_the_driver_holds_a_stream_as_offline_holds_the_run_and_violation_finds_what_it_changes(seed, scale, dt):
    # commands around the limits (a random acceleration walk, scaled past them or not, some
    # near the joint limits): the stream held one command at a time (the driver's Saturator on
    # stamps) is the run held whole, and the run is changed exactly where violation() finds a
    # command outside a limit
    servo = ServoParams()
    rng = np.random.default_rng(seed)
    n = 200
    amax = np.asarray(servo.acceleration_limit)
    acc = np.cumsum(rng.normal(0.0, 0.3, (n, 6)), axis=0) * amax * scale / 3.0
    start = np.asarray(VS6577.upper) - rng.uniform(0.0, 0.5, 6)  # moving about its upper limits
    u = start + np.cumsum(np.cumsum(acc, axis=0) * dt, axis=0) * dt
    u[:3] = u[3]  # from rest, as a shaped stream starts
    t = np.arange(n) * dt
    held, sat = saturate(t, u, servo)
    stream = Saturator(servo)
    pushed = np.array([stream.push(10**9 + round(k * dt * 1e9), row) for k, row in enumerate(u.tolist())])
    np.testing.assert_allclose(pushed, held, rtol=0, atol=1e-9)
    assert stream.saturation.samples == sat.samples
    assert (violation(t, np.clip(u, VS6577.lower, VS6577.upper), servo) == "") == (
        np.abs(held - np.clip(u, VS6577.lower, VS6577.upper)).max() <= 1e-12
    )
    _inside(t, held, servo)


def test_a_command_braking_to_a_joint_limit_at_full_deceleration_is_held_earlier():
    # J1 stops exactly at its upper limit, braking at its acceleration limit: inside the speed
    # and acceleration limits sample by sample, but the limiter brakes a step earlier (one more
    # step at speed, then braking, must still stop inside the limit), and violation() says so
    servo = ServoParams()
    a, dt, hi = servo.acceleration_limit[0], 0.001, VS6577.upper[0]
    ramp = a * dt * np.arange(1, int(2.0 / (a * dt)) + 1)  # from rest at the limit, and back
    v = np.concatenate([[0.0] * 5, ramp, np.full(50, ramp[-1]), ramp[::-1][1:], np.zeros(50)])
    q1 = np.concatenate([[0.0], np.cumsum(v * dt)])
    u = np.tile(HOME, (len(q1), 1))
    u[:, 0] = hi - q1[-1] + q1
    t = np.arange(len(q1)) * dt
    why = violation(t, u, servo)
    assert why.startswith("joint_1 at t = ") and "faster than it can stop inside its limits" in why, why
    held, sat = saturate(t, u, servo)
    assert sat.per_joint[0] > 0 and (held[:, 0] <= hi).all()
    _inside(t, held, servo)


def test_the_command_line_shapes_for_the_servos_own_model_or_a_file(tmp_path):
    own = run_cli("offline", "--feedforward", "own", "--no-lag", "--json")
    assert own.returncode == 0, own.stderr
    circle = float(own.stdout.split("\n")[2].split()[5])  # the circle row's RMSE 3d, mm
    assert circle <= 0.02
    bad = run_cli("offline", "--feedforward", str(tmp_path / "none.yaml"), "--no-lag")
    assert bad.returncode == 2 and "none.yaml" in bad.stderr and "Traceback" not in bad.stderr
    step = run_cli("offline", "--feedforward", "own", "--step", "--no-lag", "--json")
    assert step.returncode == 0, step.stderr
    said = [line for line in step.stdout.splitlines() if line.startswith("feedforward:")]
    assert len(said) == 1 and "shaped or corrected commands saturated at the limits" in said[0]  # a step asks for more


@pytest.mark.parametrize("filter_hz", [0.0, 20.0])
def test_the_stream_shaper_releases_what_shape_gives_for_the_whole(filter_hz):
    t = np.arange(0, 4.5, DT)
    y = smooth(t)
    how = Shaping(ServoParams(dead_time_s=0.01), DT, cycle_advance(0.03, DT), filter_hz)
    t_ext, y_ext = preroll(t, y, how)  # the stream starts with its first command held before it
    whole, _ = shape(t_ext, y_ext, how)
    stamps = np.round(t * 1e9).astype(np.int64) + 10**9
    period = round(DT * 1e9)
    sh = StreamShaper(how)
    got = [item for s, q in zip(stamps.tolist(), y.tolist(), strict=True) for item in sh.push(s, q)]
    k = len(t_ext) - len(t)
    assert [s for s, _ in got[:k]] == [int(stamps[0]) - i * period for i in range(k, 0, -1)]  # the preroll
    assert [s for s, _ in got[k:]] == stamps.tolist()[: len(got) - k]  # then each command once, in order
    # all but the last reach's worth are released while the stream runs, each as shape() has it
    # (to 1e-6 rad: stamps are whole nanoseconds, 0.5 ns off the float times, and the inverse's second
    # difference multiplies what that moves the reference by 4 / (kp dt^2), ~7000)
    assert len(got) == len(t_ext) - round(sh.reach_ns / period)
    for i, (_, u) in enumerate(got):
        np.testing.assert_allclose(u, whole[i], rtol=0, atol=1e-6)
    rest = sh.flush()  # the end of a stream: the rest unshaped (the reference is at rest there)
    assert [s for s, _ in rest] == stamps.tolist()[len(got) - k :]


def test_a_gap_in_the_stream_drops_what_waits_and_starts_again():
    how = Shaping(ServoParams(), DT, cycle_advance(0.03, DT))
    sh = StreamShaper(how)
    for k in range(10):
        sh.push(10**9 + k * 976_562, list(HOME))
    waiting = sh.waiting()
    new = 10**9 + 10 * 976_562 + 200_000_000  # 0.2 s later: a new stream
    out = sh.push(new, list(HOME))
    assert waiting and all(s not in waiting for s, _ in out)  # stale: never applied late
    assert all(new - sh.reach_ns <= s <= new for s, _ in out)  # only the new stream's (its preroll)


def test_a_filtered_shaping_makes_the_servo_follow_the_reference_smoothed_and_its_jerk_falls():
    # the known answer: with the filter the modelled servo's output is the reference through the
    # taps (ends held), to rounding; unfiltered the commands' jerk at the moves' starts is ~900 rad/s^3
    servo = ServoParams()
    t = np.arange(0, 4.5, DT)
    y = smooth(t)
    jerk = {}
    for f in (0.0, 20.0, 5.0):
        how = Shaping(servo, DT, advance_s=-DT, filter_hz=f)
        u, sat = shape(t, y, how)
        assert sat.samples == 0
        model = ServoModel(servo, DT, HOME.tolist())
        out = []
        for c in u:
            model.step(c.tolist())
            out.append(model.measured())
        h = how.half_width
        padded = np.vstack([np.tile(y[0], (h, 1)), y, np.tile(y[-1], (h, 1))])
        smoothed = np.stack([np.convolve(padded[:, j], how.taps[::-1], mode="valid") for j in range(6)], axis=1)
        assert np.abs(np.array(out) - smoothed).max() < 1e-12, f
        jerk[f] = np.abs(np.diff(u, 3, axis=0)).max() / DT**3
        if f:  # the smoothing's own error: the quintic's curvature over the Gaussian's width
            assert 1e-7 < np.abs(np.array(out) - y).max() < (2e-5 if f == 20.0 else 2e-4), f
    assert jerk[0.0] > 500 and jerk[20.0] < jerk[0.0] / 50 and jerk[5.0] < jerk[20.0] / 5, jerk


@pytest.mark.parametrize("f", [5.0, 20.0, 100.0])
def test_the_filter_passes_half_the_power_at_its_cutoff_and_takes_a_cutoff_in_its_range(f):
    how = Shaping(ServoParams(), DT, filter_hz=f)
    k = np.arange(-how.half_width, how.half_width + 1)
    gain = lambda hz: abs(np.sum(how.taps * np.exp(-2j * math.pi * hz * k * DT)))  # noqa: E731
    assert how.taps.sum() == pytest.approx(1.0, abs=1e-15) and np.array_equal(how.taps, how.taps[::-1])
    assert gain(f) == pytest.approx(math.sqrt(0.5), abs=0.005)
    assert gain(0.1 * f) > 0.996 and gain(3 * f) < 0.05
    for bad in (4.9, 501.0, math.nan):
        with pytest.raises(FilterError, match=r"give 5 to 500 Hz, or 0 \(off\)"):
            gaussian_taps(bad, DT)


def test_a_path_with_corners_saturates_unfiltered_and_is_followed_filtered():
    # poses at 100 Hz replayed piecewise linear: the inverse makes an impulse of every corner
    traj = reference.load(CIRCLE_POSES)
    runs = {
        f: offline.run(
            traj, command_delay_s=0.03, estimate_lags=False, feedforward=ServoParams(), feedforward_filter_hz=f
        )
        for f in (0.0, 20.0)
    }
    none = offline.run(traj, command_delay_s=0.03, estimate_lags=False)
    circle = {f: r.report["phases"]["circle"]["rmse_m"]["3d"] for f, r in runs.items()}
    print("circle RMSE 3d (m): unshaped", none.report["phases"]["circle"]["rmse_m"]["3d"], "shaped", circle)
    assert runs[0.0].saturation.samples > 1000 and circle[0.0] > 0.05e-3
    assert runs[20.0].saturation.samples == 0 and circle[20.0] < 0.005e-3
    assert none.report["phases"]["circle"]["rmse_m"]["3d"] > 500 * circle[20.0]


@pytest.mark.parametrize("filter_hz", [0.0, 20.0])
def test_a_followed_trajectory_is_shaped_so_the_servo_follows_it_and_ends_at_its_last_point(filter_hz):
    # the driver's command path in sim: each cycle steps on the set-point of its own time
    from vs6577_driver.command_path import CommandPath
    from vs6577_driver.feedforward import PlanShaper
    from vs6577_driver.joint_trajectory import NS, prepare
    from vs6577_kinematics.model import JOINT_NAMES

    w1, w2 = [0.3, 0.1, 1.4, 0.2, 0.3, 0.1], [0.5, -0.1, 1.6, 0.0, 0.5, -0.2]
    prep = prepare(list(JOINT_NAMES), [1.0, 2.0], [w1, w2], None, VS6577)  # positions only, from HOME
    period = round(DT * NS)
    err, held = {}, 0
    for shaped in (False, True):
        servo = ServoParams(dead_time_s=0.01)
        done: list[int] = []
        path = CommandPath(HOME.tolist(), VS6577, on_done=lambda: done.append(1))  # noqa: B023
        if shaped:
            path.shaper = PlanShaper(Shaping(servo, DT, -DT, filter_hz))
        path.install(prep, 500 * period, 2, path.next_epoch())
        model = ServoModel(servo, DT, HOME.tolist())
        e = []
        for k in range(1, 4 * 1024):
            model.step(path.set_point_at(k * period))
            e.append(np.abs(np.array(model.measured()) - path.progress().q).max())
        err[shaped] = np.array(e)[700:]  # from 0.2 s into the motion: the start's advance cannot be led
        assert done == [1] and path.follow is None and path.set_point_at(4 * 1024 * period) == w2
        if shaped:
            held = path.shaper.saturator.saturation.samples
    print("largest joint error (rad): unshaped", err[False].max(), "shaped", err[True].max(), "held", held)
    assert err[False].max() > 0.03  # the servo's lag: tens of milliradians
    assert err[True].max() < err[False].max() / (100 if filter_hz else 50)
    # the monotone cubic's acceleration steps at its knots: the inverse steps there, which the limits hold
    assert 0 < held < (50 if filter_hz else 100)


def test_a_shaped_trajectory_preempted_or_stopped_moves_on_within_the_limits():
    # the shaped set-point leads the trajectory; a new trajectory joins the trajectory's own state
    # and a stop decelerates from it, so the shaped set-points change course there: the limiter
    # holds every step within the servo's speed and acceleration, and nothing jumps
    from vs6577_driver.command_path import CommandPath
    from vs6577_driver.feedforward import PlanShaper
    from vs6577_driver.joint_trajectory import NS, prepare
    from vs6577_kinematics.model import JOINT_NAMES

    w1, w2 = [0.3, 0.1, 1.4, 0.2, 0.3, 0.1], [0.5, -0.1, 1.6, 0.0, 0.5, -0.2]
    servo = ServoParams()
    period = round(DT * NS)
    path = CommandPath(HOME.tolist(), VS6577)
    path.shaper = PlanShaper(Shaping(servo, DT, -DT))
    path.install(prepare(list(JOINT_NAMES), [1.0, 2.0], [w1, w2], None, VS6577), period, 2, path.next_epoch())
    u = []
    for k in range(1, 3 * 1024):
        if k == 1024:  # mid-way: another trajectory, back home
            path.install(
                prepare(list(JOINT_NAMES), [1.5], [HOME.tolist()], None, VS6577), k * period, 1, path.next_epoch()
            )
        if k == 1800:  # and a stop on the way
            assert path.stop(k * period)
        u.append(path.set_point_at(k * period))
    u = np.array(u)
    v = np.diff(u, axis=0) / DT
    a = np.diff(v, axis=0) / DT
    assert np.all(np.abs(v) <= np.asarray(servo.velocity_limit) * (1 + 1e-9))
    assert np.all(np.abs(a) <= np.asarray(servo.acceleration_limit) * (1 + 1e-9))
    assert np.abs(v[-100:]).max() < 1e-9  # at rest after the stop
