"""Any JointTrajectory, however hostile: an accepted one keeps every set-point and every joint state
inside the arm's position, speed and acceleration limits; a refused one says why."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vs6577_kinematics as kin
from vs6577_driver.joint_trajectory import NS, TrajectoryError, plan
from vs6577_driver.servo import ServoModel
from vs6577_driver.servo_params import ServoParams

MODEL = kin.VS6577
NAMES = [f"joint_{i}" for i in range(1, 7)]
LO, HI = np.array(MODEL.lower), np.array(MODEL.upper)
VMAX, AMAX = np.array(MODEL.velocity), np.array(MODEL.acceleration)
HOME = list(MODEL.home)

# numbers a careless or hostile sender puts in a message
wild = st.one_of(
    st.floats(-4.0, 4.0),
    st.sampled_from([0.0, 1e-300, -1e-300, 1.7e308, -1.7e308, 1e6, 50.0, 5.72, -5.72, 2.967, -2.967]),
)


@st.composite
def trajectories(draw):
    """Wild numbers, points near the start at any times, and gentle trajectories a planner would
    send (most of which are accepted): each a third of the cases."""
    kind = draw(st.sampled_from(["wild", "near", "gentle"]))
    n = draw(st.integers(1, 5))
    fast = st.one_of(st.floats(1e-4, 4.0), st.sampled_from([1e-9, 0.008, 0.05, 2e9]))
    dts = draw(st.lists(st.floats(0.3, 4.0) if kind == "gentle" else fast, min_size=n, max_size=n))
    times = list(np.cumsum(dts))
    if draw(st.booleans()):
        times[0] = 0.0  # a first point at time 0 (refused unless it is the start)
    with_v = draw(st.booleans())
    points = []
    for k in range(n):
        if kind == "wild":
            q = [draw(wild) for _ in range(6)]
            v = [draw(wild) if draw(st.booleans()) else 0.0 for _ in range(6)]
        else:
            q = [h + draw(st.floats(-0.3, 0.3)) for h in HOME]
            v = [draw(st.floats(-0.3, 0.3) if kind == "gentle" else wild) for _ in range(6)]
        if k == n - 1 and (kind == "gentle" or draw(st.booleans())):
            v = [0.0] * 6
        points.append((times[k], q, v if with_v else []))
    return points


def sampled(p, rate_hz):
    period = round(NS / rate_hz)
    ts = np.arange(p.start_ns - 3 * period, p.end_ns + 4 * period, period)
    return np.array([p.sample(int(t)) for t in ts]), period / NS


def inside_limits(q, dt):
    assert np.isfinite(q).all()
    assert (q >= LO - 1e-9).all() and (q <= HI + 1e-9).all()
    v = np.diff(q, axis=0) / dt
    assert (np.abs(v) <= VMAX * (1 + 1e-7) + 1e-9).all(), np.abs(v).max(axis=0)
    a = np.diff(q, 2, axis=0) / dt**2
    assert (np.abs(a) <= AMAX * (1 + 1e-7) + 1e-6).all(), np.abs(a).max(axis=0)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(trajectories())
def test_an_accepted_trajectory_never_leaves_the_limits_and_a_refused_one_says_why(points):
    try:
        p = plan(NAMES, points, HOME, 10 * NS, MODEL)
    except TrajectoryError as exc:
        msg = str(exc)
        assert msg and ("point" in msg or "joint" in msg), msg
        return
    span_s = (p.end_ns - p.start_ns) / NS
    # a trajectory over hours is sampled more sparsely (a cycle's mean speed and acceleration are
    # still bounded by the cubic's), one that a test can step through at the servo's own rates
    rates = (1024.0, 125.0) if span_s <= 60 else (20_000 / span_s,)
    for rate in rates:
        inside_limits(*sampled(p, rate))
    if span_s > 60:
        return
    # and the simulated arm that follows the set-points stays inside them too
    q, dt = sampled(p, 1024.0)
    servo = ServoModel(ServoParams(), dt, HOME)
    for c in q:
        servo.step(c)
        m, v = np.array(servo.measured()), np.array(servo.vel)
        assert np.isfinite(m).all() and np.isfinite(v).all()
        assert (m >= LO - 1e-9).all() and (m <= HI + 1e-9).all()
        assert (np.abs(v) <= VMAX * (1 + 1e-9)).all()


@settings(max_examples=100, deadline=None)
@given(trajectories(), st.floats(0.0, 1.0))
def test_a_trajectory_that_takes_over_a_moving_one_keeps_the_limits_across_the_hand_over(points, when):
    first = plan(NAMES, [(1.0, [0.3, 0.1, 1.4, 0.2, 0.3, 0.1], []), (2.5, HOME, [])], HOME, 0, MODEL)
    now = round(when * 2.5 * NS)
    try:
        second = plan(NAMES, points, first.sample(now), now, MODEL, start_v=first.velocity(now))
    except TrajectoryError as exc:
        assert str(exc)
        return
    span_s = (second.end_ns - now) / NS
    period = NS // 1024 if span_s <= 60 else round(NS * span_s / 20_000)
    ts = np.arange(0, second.end_ns + 4 * period, period)
    q = np.array([first.sample(int(t)) if t < now else second.sample(int(t)) for t in ts])
    inside_limits(q, period / NS)


def test_overflowing_velocities_cannot_make_a_nan_set_point():
    # two points at the present position with the largest finite velocities: refused, never inf - inf
    pts = [(10.0, HOME, [1.7e308] * 6), (20.0, HOME, [0.0] * 6)]
    try:
        plan(NAMES, pts, HOME, 0, MODEL)
    except TrajectoryError as exc:
        assert "beyond its limit" in str(exc)
    else:
        raise AssertionError("accepted")
    assert all(math.isfinite(x) for x in plan(NAMES, [(2.0, HOME, [])], HOME, 0, MODEL).sample(NS))
