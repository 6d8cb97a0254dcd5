"""Robot_Move as the emulator models the controller's motion (bcap/motion.py), the via-points the
driver plans for a slow serial line (via_points.py), and the link following a path through them
against the emulator on a real pty."""

from __future__ import annotations

import math
import sys
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vs6577_driver.bcap import codec as bc
from vs6577_driver.bcap import motion as mo
from vs6577_driver.bcap import rc
from vs6577_driver.bcap.client import BcapClient, open_link
from vs6577_driver.bcap.controller import Controller
from vs6577_driver.bcap.emulator import Server
from vs6577_driver.bcap.session import BcapArm, move_round_trip_s, poll_round_trip_s
from vs6577_driver.nodes.serial_link import GIL_SWITCH_S, LinkSettings, SerialLink, settings_error
from vs6577_driver.via_points import LEAD_CYCLES, POLLS_PER_PERIOD, Starts, segment, via_period_s
from vs6577_kinematics.model import VS6577

V, A = VS6577.velocity, VS6577.acceleration
HOME = list(VS6577.home)


def at_j2(x: float) -> list[float]:
    """Home with J2 at x."""
    return [HOME[0], x, *HOME[2:]]


# -- the motion model ------------------------------------------------------------------------


def test_a_ptp_profile_is_a_trapezoid_or_a_triangle_of_the_leading_joint():
    long = mo.ptp_profile([1.0, 0.1, 0, 0, 0, 0], 50.0, 50.0, V, A)
    assert long is not None
    v, a = 0.5 * V[0], 0.5 * A[0]
    assert long.accel_s == pytest.approx(v / a) and long.duration == pytest.approx(1.0 / v + v / a)
    short = mo.ptp_profile([0.01, 0, 0, 0, 0, 0], 100.0, 10.0, V, A)
    assert short is not None and short.duration == pytest.approx(2 * math.sqrt(0.01 / (0.1 * A[0])))
    assert mo.ptp_profile([0.0] * 6, 50.0, 50.0, V, A) is None
    # the leading joint is the one with the longest time at its own limit, not the largest angle
    assert mo.leading_joint([0.5, 0.4, 0, 0, 0, 0], [10.0, 1.0, 1, 1, 1, 1]) == 1


@given(st.floats(0.001, 3.0), st.floats(1.0, 100.0), st.floats(1.0, 100.0))
@settings(max_examples=100, deadline=None)
def test_progress_is_monotone_continuous_and_within_the_speed_and_acceleration(d, speed, accel):
    prof = mo.ptp_profile([d, 0, 0, 0, 0, 0], speed, accel, V, A)
    assert prof is not None
    t = np.linspace(-0.1, prof.duration + 0.1, 4001)
    u = np.array([prof.progress(x) for x in t])
    assert u[0] == 0.0 and u[-1] == 1.0 and np.all(np.diff(u) >= -1e-12)
    dt = t[1] - t[0]
    vel = np.diff(u) * d / dt
    assert vel.max() <= speed / 100 * V[0] * (1 + 1e-6) + 1e-9
    acc = np.diff(u, 2) * d / dt**2
    assert np.abs(acc).max() <= accel / 100 * A[0] * (1 + 1e-3) + 1e-6


@pytest.mark.parametrize(
    ("comp", "pose", "option", "fragment"),
    [
        (2, "@P J(0,0,90,0,0,0)", "", "only 1 (PTP"),
        (1, "@P P(300,0,400,180,0,180,5)", "", "only a joint pose"),
        (1, [0.0] * 6, "", "must be a string"),
        (1, "@P J(0,0,90,0,0)", "", "6 finite joint values"),
        (1, "@P J(0,0,nan,0,0,0)", "", "6 finite joint values"),
        (1, "@P J(0,0,90,0,0,0)", "SPEED=0", "a percentage in (0, 100]"),
        (1, "@P J(0,0,90,0,0,0)", "SPEED=150", "a percentage in (0, 100]"),
        (1, "@P J(0,0,90,0,0,0)", "SPEED=fast", "not a number"),
        (1, "@P J(0,0,90,0,0,0)", "TOOL=1", "SPEED, ACCEL, DECEL and NEXT"),
        (1, "@P J(0,0,90,0,0,0)", "ACCEL=20, DECEL=30", "DECEL must equal ACCEL"),
    ],
)
def test_parse_move_says_what_it_cannot_take(comp, pose, option, fragment):
    with pytest.raises(mo.MoveError, match=fragment.replace("(", r"\(").replace("[", r"\[")):
        mo.parse_move(comp, pose, option)


def test_parse_move_reads_what_the_driver_sends():
    q = [0.1, -0.2, 1.5, 0.0, 0.3, -3.0]
    m = mo.parse_move(mo.COMP_PTP, mo.pose_string(q), mo.option_string(12.3456, 7.0))
    assert m.target == pytest.approx(q, abs=1e-8) and m.passing and m.next_
    assert (m.speed_pct, m.accel_pct) == (12.346, 7.0)  # three decimals
    stop = mo.parse_move(mo.COMP_PTP, "J(0, 0, 90, 0, 0, 0)", "speed=5")
    assert not stop.passing and not stop.next_ and stop.speed_pct == 5.0 and stop.accel_pct == 100.0
    assert mo.round_up(1.0000001) == 1.001 and mo.round_up(2.0) == 2.0


def test_pass_motions_blend_and_a_stop_motion_waits_for_its_end():
    m = mo.Motion(HOME, V, A)
    a = m.start(mo.Move(tuple(at_j2(0.2)), 20.0, 20.0, True, True), 0.0)
    assert a is not None and m.free_at() == pytest.approx(a.profile.decel_start)
    t1 = m.free_at()
    b = m.start(mo.Move(tuple(at_j2(0.4)), 20.0, 20.0, True, True), t1)
    assert b is not None
    # through the via-point at 0.2 without stopping: two equal moves overlap, one braking as the
    # other speeds up, and J2 keeps its top speed
    top = 0.2 / (a.profile.duration - a.profile.accel_s)
    ts = np.arange(t1, t1 + a.profile.accel_s, 0.001)
    speeds = np.diff([m.position(t)[1] for t in ts]) / 0.001
    assert speeds == pytest.approx(np.full(speeds.size, top), rel=1e-6)
    assert m.position(1e3) == pytest.approx(at_j2(0.4)) and not m.moving
    stop = mo.Motion(HOME, V, A)
    c = stop.start(mo.Move(tuple(at_j2(0.2)), 20.0, 20.0, False, True), 0.0)
    assert c is not None and stop.free_at() == pytest.approx(c.profile.duration)


# -- via-points --------------------------------------------------------------------------------


def test_a_segment_takes_one_period_and_respects_the_scale_and_the_external_speed():
    T = 0.096
    q1 = at_j2(0.03)
    s = segment(HOME, q1, T, V, A, 0.9)
    assert s is not None and s.pass_s == pytest.approx(T) and s.duration_s == pytest.approx(2 * T, rel=1e-3)
    # at half the external speed and acceleration, twice the percentages: the same motion
    half = segment(HOME, q1, T, V, A, 0.9, 50.0, 50.0)
    assert half is not None and half.speed_pct == pytest.approx(2 * s.speed_pct, abs=2e-3)
    assert half.pass_s == s.pass_s
    # too far for one period at the scaled limits: slower and longer, never faster
    far = segment(HOME, at_j2(1.5), T, V, A, 0.5)
    assert far is not None and far.pass_s > T and far.speed_pct <= 50.0 + 1e-3
    # the external speed caps what the controller can be asked for
    slow = segment(HOME, at_j2(1.5), T, V, A, 0.9, 10.0, 10.0)
    assert slow is not None and slow.speed_pct <= 100.0 and slow.accel_pct <= 100.0
    assert segment(HOME, HOME, T, V, A) is None


def test_a_segments_deceleration_begins_in_the_cycle_the_controller_computes():
    """Each segment's deceleration is planned to begin on a cycle; the controller reads the target
    from the pose string, rounded to its decimals, and computes its own. Planned from the pose as
    sent, the next segment is due in the cycle the controller lets it start in, on slow paths too,
    where the rounding is the largest share of a segment (planned from the unrounded joints, about
    one slow segment in 200 came a cycle later)."""
    rng = np.random.default_rng(7)
    T = 0.104
    q, at_controller = list(HOME), mo.as_sent(HOME)
    for _ in range(5000):
        way = rng.normal(size=6)
        step = 10 ** rng.uniform(-5, -1) * T * way / np.linalg.norm(way)  # 10 µrad/s to 0.1 rad/s
        seg = segment(q, [a + d for a, d in zip(q, step)], T, V, A)
        if seg is None:
            continue
        move = mo.parse_move(mo.COMP_PTP, mo.pose_string(seg.target), mo.option_string(seg.speed_pct, seg.accel_pct))
        dq = [b - a for a, b in zip(at_controller, move.target)]
        prof = mo.ptp_profile(dq, move.speed_pct, move.accel_pct, V, A)
        assert prof is not None and rc.next_cycle(prof.decel_start) == pytest.approx(seg.pass_s, abs=1e-9)
        q, at_controller = list(seg.target), move.target


def test_a_segment_to_a_joint_limit_stays_inside_it_as_the_controller_reads_it():
    """A limit that is no whole number of the pose string's last decimal (1e-6 degree): a target
    at it would round past it, 7e-9 rad, a software limit at a controller that checks to 1e-9."""
    hi, lo = math.radians(10.0000006), math.radians(-10.0000006)
    lower, upper = [lo, *VS6577.lower[1:]], [hi, *VS6577.upper[1:]]
    for at in (hi, lo):
        q_to = [at, *HOME[1:]]
        assert abs(mo.as_sent(q_to)[0]) > hi + 5e-9  # rounded to the nearest, it is past the limit
        seg = segment(HOME, q_to, 0.104, V, A, limits=(lower, upper))
        assert seg is not None
        read = mo.parse_move(mo.COMP_PTP, mo.pose_string(seg.target), mo.option_string(seg.speed_pct, seg.accel_pct))
        assert lo <= read.target[0] <= hi and read.target == seg.target
        assert abs(read.target[0]) == pytest.approx(hi, abs=2e-8)  # one decimal inward, no more


def test_the_via_period_leaves_room_for_a_move_and_the_polls():
    for baud in (38400, 115200):
        T = via_period_s(move_round_trip_s(baud), poll_round_trip_s(baud))
        assert T / rc.CYCLE_S == pytest.approx(round(T / rc.CYCLE_S))
        assert T >= move_round_trip_s(baud) + LEAD_CYCLES * rc.CYCLE_S + POLLS_PER_PERIOD * poll_round_trip_s(baud)
    assert via_period_s(move_round_trip_s(38400), poll_round_trip_s(38400)) == pytest.approx(0.272)
    assert via_period_s(move_round_trip_s(115200), poll_round_trip_s(115200)) == pytest.approx(0.104)


@st.composite
def paths(draw):
    n = draw(st.integers(2, 12))
    scale = draw(st.floats(0.1, 1.0))
    lo, hi = np.array(VS6577.lower), np.array(VS6577.upper)
    pts = [np.array(HOME)]
    for _ in range(n):
        step = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(6)]) * draw(st.sampled_from([1e-4, 0.01, 0.1, 1.0]))
        pts.append(np.clip(pts[-1] + step, lo, hi))
    return scale, pts


@given(paths(), st.sampled_from([0.048, 0.096, 0.264]), st.sampled_from([100.0, 50.0, 5.0]))
@settings(max_examples=60, deadline=None)
def test_the_controllers_blend_of_the_segments_stays_inside_the_scaled_limits(path, period, ext):
    """Segments planned by via_points, run by the motion model one after another as the controller
    takes them: at every 8 ms cycle the command's speed and acceleration stay inside scale x limits,
    and the arm ends at the last via-point (as the pose string gives it)."""
    scale, pts = path
    m = mo.Motion(pts[0], [v * ext / 100 for v in V], [a * ext / 100 for a in A])
    t, q = 0.0, pts[0]
    for p in pts[1:]:
        s = segment(q, p, period, V, A, scale, ext, ext)
        if s is None:
            continue
        m.start(mo.Move(s.target, s.speed_pct, s.accel_pct, True, True), t)
        t += s.pass_s
        q = s.target  # as the controller read it, as the link keeps it
    end = max((r.end for r in m.running), default=0.0)
    cycles = np.arange(0.0, end + 3 * rc.CYCLE_S, rc.CYCLE_S)
    cmd = np.array([m.position(c) for c in cycles])
    vel = np.diff(cmd, axis=0) / rc.CYCLE_S
    acc = np.diff(cmd, 2, axis=0) / rc.CYCLE_S**2
    assert np.all(np.abs(vel) <= scale * np.array(V) * (1 + 1e-3) + 1e-9)
    assert np.all(np.abs(acc) <= scale * np.array(A) * (1 + 1e-3) + 1e-6)
    assert cmd[-1] == pytest.approx(q, abs=1e-9)


# -- the emulator's Robot_Move ---------------------------------------------------------------


@pytest.fixture()
def arm():
    made = []

    def make(baud=0, **kw):
        c = Controller(**kw)
        s = Server(c, crc=True, baud=baud)
        client = BcapClient(open_link(s.start_pty(), 115200), crc=True, timeout=2.0, retries=2)
        a = BcapArm(client)
        a.open()
        made.append(s)
        return c, a

    yield make
    for s in made:
        s.close()


def test_robot_move_needs_the_arm_and_the_motors_and_is_refused_in_slave_mode(arm, controller_priority):
    c, a = arm()
    assert a.h is not None
    goal = at_j2(0.1)
    with pytest.raises(bc.BcapError) as e:
        a.move_to(goal, 10.0, 10.0)
    assert e.value.hresult == rc.ARM_NOT_TAKEN and e.value.function == "Robot_Move"
    a.c.robot_execute(a.h.robot, "TakeArm", [0, 0])
    with pytest.raises(bc.BcapError) as e:
        a.move_to(goal, 10.0, 10.0)
    assert e.value.hresult == rc.MOTOR_OFF
    a.enter_slave()
    with pytest.raises(bc.BcapError) as e:
        a.move_to(goal, 10.0, 10.0)
    assert e.value.hresult == rc.REFUSED_IN_SLAVE and c.slave_mode == 0  # and slave mode is left
    a.leave_slave()
    q, speed, accel = a.enter_motion()
    assert (speed, accel) == (100.0, 100.0) and q == pytest.approx(HOME, abs=1e-9)
    with pytest.raises(bc.BcapError) as e:  # a target outside the joint range is the controller's error
        a.move_to([VS6577.upper[0] + 0.1, *HOME[1:]], 10.0, 10.0)
    assert e.value.hresult == rc.software_limit(0) and c.error == rc.software_limit(0)
    with pytest.raises(bc.BcapError) as e:
        a.c.robot_move(a.h.robot, 2, mo.pose_string(goal), "")
    assert e.value.hresult == rc.IN_ERROR  # latched until ClearError
    a.enter_motion()
    with pytest.raises(bc.BcapError) as e:
        a.c.robot_move(a.h.robot, 2, mo.pose_string(goal), "")
    assert e.value.hresult == bc.E_INVALIDARG  # MOVE L is not modelled: refused, not guessed


def test_robot_move_holds_its_reply_until_the_motion_before_lets_it_start(arm, controller_priority):
    c, a = arm()
    a.enter_motion()
    goal1 = at_j2(0.05)
    goal2 = at_j2(0.10)
    prof = mo.ptp_profile([0, 0.05, 0, 0, 0, 0], 5.0, 5.0, V, A)
    assert prof is not None
    t0 = time.monotonic()
    a.move_to(goal1, 5.0, 5.0)  # Next: the reply once it started
    t1 = time.monotonic()
    a.move_to(goal2, 5.0, 5.0)  # held until the first begins to brake
    t2 = time.monotonic()
    assert t1 - t0 < 0.1
    assert t2 - t0 == pytest.approx(prof.decel_start, abs=0.03)
    # without Next the reply waits for the motion: here its deceleration (a pass motion)
    assert a.h is not None
    a.c.robot_move(a.h.robot, 1, mo.pose_string(HOME), mo.option_string(5.0, 5.0, next_=False))
    t3 = time.monotonic()
    assert t3 - t2 >= 0.9 * prof.decel_start
    deadline = time.monotonic() + 5
    while c.motion is not None and c.motion.moving and time.monotonic() < deadline:
        time.sleep(0.01)
        c.advance()
    assert c.error == 0 and c.target == pytest.approx(HOME, abs=1e-12)  # the controller's command: back home


def test_the_external_speed_scales_the_controllers_motion(arm, controller_priority):
    c, a = arm()
    assert a.h is not None
    hv = a.c.robot_get_variable(a.h.robot, "@EXTSPEED")
    a.c.variable_put_value(hv, 50.0)
    hv = a.c.robot_get_variable(a.h.robot, "@EXTACCEL")
    a.c.variable_put_value(hv, 50.0)
    _, speed, accel = a.enter_motion()
    assert (speed, accel) == (50.0, 50.0)
    a.move_to(at_j2(0.05), 10.0, 10.0)
    assert c.motion is not None
    r = c.motion.running[-1]
    want = mo.ptp_profile([0, 0.05, 0, 0, 0, 0], 5.0, 5.0, V, A)  # half of what was sent
    assert want is not None
    assert (r.profile.accel_s, r.profile.duration) == pytest.approx((want.accel_s, want.duration), rel=1e-6)


# -- the link, following a path through via-points on a real pty ---------------------------------


class Host:
    """The driver's side of the link (serial_link.LinkHost): a path in joint space, and what comes back."""

    def __init__(self, path) -> None:
        self.path = path
        self.enabled = True
        self.t0 = time.time_ns()
        self.states: list[tuple[int, list[float]]] = []
        self.faults: list[str] = []
        self.errors: list[str] = []
        self.logs: list[str] = []
        self.values: dict[str, str] = {}
        self.lock = threading.Lock()

    def may_move(self) -> bool:
        return self.enabled

    def set_point_at(self, t_ns: int) -> list[float]:
        return self.path((t_ns - self.t0) / 1e9)

    def hold_at(self, q) -> None:
        pass

    def now_ns(self) -> int:
        return time.time_ns()

    def publish_joints(self, q, v, age_ns: int = 0) -> None:
        with self.lock:
            self.states.append((time.time_ns() - age_ns, list(q)))

    def fault(self, message: str) -> None:
        self.faults.append(message)
        self.enabled = False

    def link_error(self, message: str) -> None:
        self.errors.append(message)

    def link_ok(self) -> None:
        pass

    def state_changed(self) -> None:
        pass

    def report(self, key: str, value: str) -> None:
        self.values[key] = value

    def log(self, message: str) -> None:
        self.logs.append(message)


def _settings(port: str, baud: int, period: float = 0.0) -> LinkSettings:
    return LinkSettings(
        port=port, baud=baud, parity="N", stopbits=1, link_timeout_s=0.0, retries=3, velocity_scale=0.9,
        reconnect_s=1.0, controller="rc8", via_period_s=period, model=VS6577,
    )  # fmt: skip


def _on_pty(baud: int, path) -> tuple[Controller, Server, Host, SerialLink]:
    """The emulator on a pty at baud, and the link following path through it."""
    ctrl = Controller()
    srv = Server(ctrl, crc=True, baud=baud)
    host = Host(path)
    link = SerialLink(_settings(srv.start_pty(), baud), host)
    # its thread calls the host at once: a host starts it once it is whole, never the constructor
    assert not link.thread.is_alive() and not srv.requests
    link.start()
    return ctrl, srv, host, link


def _wave(t: float) -> list[float]:
    t = max(0.0, t - 0.5)
    w = 2 * math.pi / 3.0
    return [HOME[0] + 0.2 * math.sin(w * t), HOME[1] + 0.1 * (1 - math.cos(w * t)), *HOME[2:]]


@pytest.mark.parametrize("baud", [115200, 38400])
def test_the_link_follows_a_path_through_via_points_and_comes_to_rest_when_disabled(baud, controller_priority):
    ctrl, srv, host, link = _on_pty(baud, _wave)
    try:
        assert link.refusal is not None and "282 kbaud" in link.refusal
        time.sleep(6.0)
        host.enabled = False
        deadline = time.monotonic() + 5
        while link.streaming and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not link.streaming and not ctrl.motor  # at rest, motors off, the arm given back
    finally:
        link.close()
        srv.close()
    assert not host.faults and not host.errors and ctrl.error == 0, (host.faults, host.errors)
    with host.lock:
        t = np.array([s[0] for s in host.states], dtype=np.float64)
        q = np.array([s[1] for s in host.states])
    tt = (t - host.t0) / 1e9
    sel = (tt > 1.5) & (tt < 5.5)  # moving along the path, before the disable
    tt = tt[sel]
    rate = (tt.size - 1) / (tt[-1] - tt[0])
    # the polls the period holds, and never a gap that would look like a lost stream
    assert rate >= 0.9 * link.rate_hz, (rate, link.rate_hz)
    assert np.diff(tt).max() < 2.5 / link.rate_hz
    # the servo behind the emulator lags (4 Hz, damping 1: its phase at the wave's 1/3 Hz is
    # 2 atan(w / wn), 79.4 ms); the via-points add none but the controller's cycle (each cycle
    # holds the motion's position at its start: up to 8 ms). The path delayed by that fits best
    w, wn = 2 * math.pi / 3.0, 2 * math.pi * 4.0
    servo_lag = 2 * math.atan(w / wn) / w
    delays = np.arange(0.0, 0.3, 0.0005)
    rms = [np.sqrt(((q[sel][:, 0] - np.array([_wave(x - d)[0] for x in tt])) ** 2).mean()) for d in delays]
    best = delays[int(np.argmin(rms))]
    assert servo_lag <= best <= servo_lag + rc.CYCLE_S, (best, servo_lag)
    # what is left is the smoothing of a quadratic B-spline (three boxes of one period): J1's
    # sine loses 1 - sinc(w T / 2)^3 of its amplitude
    x = w * link.via_period_s / 2
    smoothing = 0.2 * (1 - (math.sin(x) / x) ** 3) / math.sqrt(2)
    # the link's own account goes with a failure: segments late (unblended), its longest calls
    account = {k: host.values.get(k) for k in ("via_points_late", "robot_move_max_ms", "poll_gap_max_ms")}
    assert min(rms) <= 1.3 * smoothing + 0.001, (min(rms), smoothing, account)


def test_a_segment_starts_when_the_controller_took_it_whatever_a_busy_machine_adds_to_its_reply():
    ms = 1_000_000
    due = 1000 * ms
    starts = Starts()

    def start(due_ns: int, began_ns: int, sent_late: bool) -> tuple[int, bool]:
        """The segment's start, and whether it was counted late."""
        late = starts.late
        return starts.start(due_ns, began_ns, sent_late), starts.late > late

    assert start(due, due - 13 * ms, False) == (due - 13 * ms, False)  # the first: as it arrived, early
    assert start(due, due + 6 * ms, False) == (due, False)  # a reply 6 ms late: on time
    assert start(due, due + 30 * ms, False) == (due, False)  # once 30 ms late: a busy machine
    assert start(due, due + 0 * ms, False) == (due, False)
    assert start(due, due + 20 * ms, True) == (due + 20 * ms, True)  # sent too late: when it came
    # two replies in a row late by different amounts: a busy machine twice
    assert start(due, due + 9 * ms, False) == (due, False)
    assert start(due, due + 13 * ms, False) == (due, False)
    assert start(due, due, False) == (due, False)
    # the controller took one a cycle late: every reply after it is as late, twice running
    assert start(due, due + 8 * ms + 300_000, False) == (due, False)
    assert start(due, due + 8 * ms + 100_000, False) == (due + 8 * ms + 100_000, True)
    assert start(due, due + 9 * ms, False) == (due, False)  # the schedule starts from there: once is once
    assert start(due, due + 200_000, False) == (due, False)
    assert (starts.sent_late, starts.taken_late, starts.late) == (1, 1, 2)


@pytest.mark.parametrize(("delay_s", "late_every", "late"), [(0.006, 0, False), (0.0, 5, True)])
def test_a_segment_is_late_only_when_the_controller_took_it_late(delay_s, late_every, late, controller_priority):
    """Every reply 6 ms late (a busy machine: more than half a cycle, less than one) is no late
    segment; every 5th request taken up 30 ms after it came (a move then reaches the controller
    after the one before began to brake, or a poll holds the next move past its lead) is."""
    ctrl, srv, host, link = _on_pty(115200, _wave)
    srv.faults.delay_s, srv.faults.late_every, srv.faults.late_s = delay_s, late_every, 0.03
    try:
        time.sleep(4.0)
        host.enabled = False
        deadline = time.monotonic() + 5
        while link.streaming and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not link.streaming
    finally:
        link.close()
        srv.close()
    assert not host.faults and not host.errors and ctrl.error == 0, (host.faults, host.errors)
    n_late, n_sent = (int(x) for x in host.values["via_points_late"].split(" of "))
    # the driver judges from its side what the controller did: its count is the controller's (the
    # wave has no crawl, whose follower the emulator counts late and the driver sends as planned).
    # A motion the emulator started late because its own thread was held off (a loaded machine:
    # the emulator says so) arrived in time, which is what the driver sees and a controller,
    # running its cycle on time, would have done
    emu = ctrl.late_starts
    assert n_sent > 20 and (n_late > 0) == late, host.values
    assert emu.started == n_sent and emu.arrived_late == n_late, (emu, host.values)


def test_a_link_makes_its_process_hand_the_gil_over_within_gil_switch_s(controller_priority):
    """Its thread takes the GIL back after each system call of a cycle: within GIL_SWITCH_S,
    not Python's 5 ms, of a thread that checks a trajectory meanwhile."""
    sys.setswitchinterval(0.005)
    _, srv, _, link = _on_pty(115200, lambda t: list(HOME))
    try:
        assert GIL_SWITCH_S < 0.005 and sys.getswitchinterval() == pytest.approx(GIL_SWITCH_S)
    finally:
        link.close()
        srv.close()


def test_a_via_period_the_line_cannot_keep_is_refused_with_the_least_it_can():
    why = settings_error(_settings("/dev/ttyUSB0", 38400, 0.05))
    assert why is not None and "shorter than a Robot_Move at 38400 baud" in why and "0.108 s" in why
    assert settings_error(_settings("/dev/ttyUSB0", 38400, 0.2)) is None
    assert settings_error(_settings("/dev/ttyUSB0", 38400, 0.0)) is None  # 0: the line's own
    assert settings_error(_settings("socket://10.0.0.1:5007", 38400, 0.05)) is None  # slave mode there


def test_an_estop_during_via_points_halts_the_controllers_motion(controller_priority):
    ctrl, srv, host, link = _on_pty(115200, _wave)
    try:
        deadline = time.monotonic() + 10
        while not (ctrl.motion is not None and ctrl.motion.moving) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert ctrl.motion is not None and ctrl.motion.moving  # following the wave
        host.enabled = False  # as the driver's ~/stop: nothing may move, then the e-stop
        link.estop = True
        deadline = time.monotonic() + 5

        def reported() -> bool:
            return "e-stopped" in host.values.get("link", "")

        while (link.streaming or ctrl.error != rc.ESTOP or not reported()) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert ctrl.error == rc.ESTOP and ctrl.motion is None and not ctrl.motor and not link.streaming
        assert reported(), host.values
        time.sleep(0.5)
        assert not ctrl.motor and ctrl.error == rc.ESTOP  # and it stays so: nothing moves on its own
    finally:
        link.close()
        srv.close()


def _crawl(t: float) -> list[float]:
    """J1 creeping away from rest, as the paper's circle starts: micro-radians a period at first."""
    t = max(0.0, t - 0.5)
    return [HOME[0] + 2e-6 * t**3, *HOME[1:]]


def test_a_crawl_keeps_the_polls_and_the_period(controller_priority):
    """Near rest the SPEED and ACCEL a segment needs round up to the option's last decimal and the
    segment ends early: the next one still waits for its period, so the joints are polled as usual."""
    ctrl, srv, host, link = _on_pty(38400, _crawl)
    try:
        time.sleep(5.0)
    finally:
        host.enabled = False
        link.close()
        srv.close()
    with host.lock:
        t = np.array([s[0] for s in host.states], dtype=np.float64)
    tt = (t - host.t0) / 1e9
    tt = tt[(tt > 1.0) & (tt < 4.8)]
    assert ctrl.counts.get("72", 0) > 5  # it moved
    assert ctrl.counts.get("72", 0) <= 5.0 / link.via_period_s + 2  # one Robot_Move a period, no more
    assert np.diff(tt).max() < 2.5 / link.rate_hz, np.diff(tt).max()
    assert (tt.size - 1) / (tt[-1] - tt[0]) >= 0.9 * link.rate_hz
