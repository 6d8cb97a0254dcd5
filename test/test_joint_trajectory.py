"""Joint trajectories: checked whole before anything moves, sampled through their waypoints."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vs6577_kinematics as kin
from vs6577_driver.joint_trajectory import NS, TrajectoryError, plan

NAMES = [f"joint_{i}" for i in range(1, 7)]
HOME = [0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0]
W1 = [0.3, 0.1, 1.4, 0.2, 0.3, 0.1]
W2 = [0.5, -0.1, 1.6, 0.0, 0.5, -0.2]


def _plan(points, names=NAMES, start=HOME):
    return plan(names, points, start, 5 * NS, kin.VS6577)


def test_passes_each_waypoint_at_its_time_from_the_start_set_point():
    p = _plan([(1.0, W1, []), (2.5, W2, [])])
    assert p.sample(5 * NS) == pytest.approx(HOME)  # starts where the arm is
    assert p.sample(6 * NS) == pytest.approx(W1, abs=1e-12)
    assert p.sample(round(7.5 * NS)) == pytest.approx(W2, abs=1e-12)
    assert p.sample(100 * NS) == pytest.approx(W2)  # and holds the last point
    mid = p.sample(round(6.75 * NS))  # positions only: linear between points
    assert mid == pytest.approx([(a + b) / 2 for a, b in zip(W1, W2)], abs=1e-12)
    assert p.end_ns == round(7.5 * NS)


def test_joints_in_any_order():
    order = [5, 4, 3, 2, 1, 0]
    p = _plan([(1.0, [W1[i] for i in order], [])], names=[NAMES[i] for i in order])
    assert p.sample(6 * NS) == pytest.approx(W1, abs=1e-12)


def test_with_velocities_cubic_segments_meet_positions_and_velocities():
    v1 = [0.1, -0.05, 0.0, 0.2, 0.0, 0.1]
    p = _plan([(1.0, W1, v1), (2.0, W2, [0.0] * 6)])
    assert p.sample(6 * NS) == pytest.approx(W1, abs=1e-12)
    h = 1e-6
    a, b = np.array(p.sample(6 * NS - round(h * NS))), np.array(p.sample(6 * NS + round(h * NS)))
    np.testing.assert_allclose((b - a) / (2 * h), v1, atol=1e-5)  # the waypoint's velocity, from both sides


@pytest.mark.parametrize(
    ("points", "names", "fragment"),
    [
        ([(1.0, W1, [])], [*NAMES[:5], "elbow"], "joint_names must be"),
        ([], NAMES, "no points"),
        ([(1.0, W1[:5], [])], NAMES, "needs 6 positions"),
        ([(1.0, [math.nan, *W1[1:]], [])], NAMES, "NaN"),
        ([(1.0, W1, []), (2.0, [3.2, *W2[1:]], [])], NAMES, "point 1 (t = 2 s): joint_1 = 3.2000 rad outside"),
        ([(1.0, W1, []), (1.0, W2, [])], NAMES, "times must increase"),
        ([(0.0, W1, [])], NAMES, "times must increase"),
        ([(0.05, W1, [])], NAMES, "joint_1 would move at 6.000 rad/s"),
    ],
)
def test_refused_whole_with_the_reason(points, names, fragment):
    with pytest.raises(TrajectoryError) as err:
        _plan(points, names=names)
    assert fragment in str(err.value), str(err.value)


def test_a_first_point_at_the_start_position_may_have_time_zero():
    p = _plan([(0.0, HOME, []), (1.0, W1, [])])
    assert [pt.time_s for pt in p.points] == [0.0, 1.0]


def _trajectory(points, names=NAMES):
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=list(names))
    for t, q in points:
        sec = math.floor(t)
        msg.points.append(
            JointTrajectoryPoint(positions=list(q), time_from_start=Duration(sec=sec, nanosec=round((t - sec) * NS)))
        )
    return msg


def test_the_driver_follows_a_trajectory_a_user_sends(ros):
    # three waypoints over 3 s, joints in another order, as rqt's joint trajectory controller or a
    # planner sends them: the arm passes each waypoint at its time, within the servo's lag
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from vs6577_eval.topics import NODES
    from vs6577_kinematics.nodes.rosutil import qos_profile

    _, procs, probe = ros
    procs.start("driver", NODES["driver"], start_enabled=True, rate_hz=250.0)
    states = probe.collect(JointState, "joint_states")
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos_profile("diagnostics"))
    pub = probe.node.create_publisher(JointTrajectory, "joint_trajectory", qos_profile("trajectory"))
    probe.spin_until(lambda: pub.get_subscription_count() > 0 and len(states) > 10, 30, "the driver")
    # refused whole: the last point is outside joint_3's limits; nothing moves
    bad = _trajectory([(1.0, W1), (2.0, [*W2[:2], 3.0, *W2[3:]])])
    n0 = len(states)
    pub.publish(bad)
    probe.spin_until(lambda: any("trajectory refused" in s.message for m in diags for s in m.status), 10, "refusal")
    assert np.abs(np.array([s.position for s in states[n0:]]) - HOME).max() < 1e-9
    # followed
    order = [2, 0, 1, 5, 3, 4]
    w3 = [0.2, 0.0, 1.5, -0.1, 0.2, 0.0]
    waypoints = [(1.0, W1), (2.0, W2), (3.0, w3)]
    good = _trajectory([(t, [q[i] for i in order]) for t, q in waypoints], names=[NAMES[i] for i in order])
    n0 = len(states)
    t_sent = probe.node.get_clock().now().nanoseconds
    pub.publish(good)
    probe.spin_until(lambda: len(states) > n0 and states[-1].header.stamp.sec * NS + states[-1].header.stamp.nanosec
                     > t_sent + 4.5 * NS, 30, "the trajectory's end")  # fmt: skip
    t = np.array([s.header.stamp.sec * NS + s.header.stamp.nanosec for s in states[n0:]])
    q = np.array([s.position for s in states[n0:]])
    moved = np.nonzero(np.abs(q - HOME).max(axis=1) > 1e-6)[0]
    start = int(t[moved[0]]) - NS // 250  # the driver starts the trajectory when it arrives
    assert start >= t_sent - NS // 250  # stamped 0: it starts when it arrives, never before it was sent
    for tk, wk in waypoints[:-1]:
        dist = np.abs(q - wk).max(axis=1)
        k = int(np.argmin(dist))
        when = (int(t[k]) - start) / NS
        assert dist[k] < 0.03, (tk, dist[k])  # passes the waypoint (the servo rounds the corners)
        assert tk - 0.02 <= when <= tk + 0.3, (tk, when)  # at its time, within the servo's lag
    tk, wk = waypoints[-1]
    near = np.nonzero(np.abs(q - wk).max(axis=1) < 0.01)[0]
    assert tk - 0.02 <= (int(t[near[0]]) - start) / NS <= tk + 0.3  # arrives at the last one in time
    assert np.abs(q[-1] - wk).max() < 1e-3  # and stays there
