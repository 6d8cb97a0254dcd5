"""The driver over DDS follows a joint_trajectory a user sends, and refuses hostile ones while the arm holds."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vs6577_driver.joint_trajectory import NS

NAMES = [f"joint_{i}" for i in range(1, 7)]
HOME = [0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0]
W1 = [0.3, 0.1, 1.4, 0.2, 0.3, 0.1]
W2 = [0.5, -0.1, 1.6, 0.0, 0.5, -0.2]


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

    from vs6577_common.nodes.qos import qos_profile
    from vs6577_common.topics import NODES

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
    # arrives at the last one in time: the set-point comes to rest there at tk, so the arm is within
    # 1 mrad of it only then (plus the servo's lag)
    near = np.nonzero(np.abs(q - wk).max(axis=1) < 1e-3)[0]
    assert tk - 0.02 <= (int(t[near[0]]) - start) / NS <= tk + 0.3, (int(t[near[0]]) - start) / NS
    assert np.abs(q[-1] - wk).max() < 1e-3  # and stays there


def test_hostile_trajectories_are_refused_and_the_arm_holds(ros):
    # the cases, sent to the driver process over DDS: each is refused with its reason and
    # nothing moves; a trajectory that completes is followed by no watchdog warning
    from builtin_interfaces.msg import Duration
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from vs6577_common.nodes.qos import qos_profile
    from vs6577_common.topics import NODES

    _, procs, probe = ros
    procs.start("driver", NODES["driver"], start_enabled=True, rate_hz=250.0, max_trajectory_points=1000)
    states = probe.collect(JointState, "joint_states")
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos_profile("diagnostics"))
    pub = probe.node.create_publisher(JointTrajectory, "joint_trajectory", qos_profile("trajectory"))
    probe.spin_until(lambda: pub.get_subscription_count() > 0 and len(states) > 10, 30, "the driver")

    def point(t, q, v=()):
        sec = math.floor(t)
        return JointTrajectoryPoint(
            positions=list(q), velocities=list(v), time_from_start=Duration(sec=sec, nanosec=round((t - sec) * NS))
        )

    def refused(msg, fragment):
        n0 = len(states)
        pub.publish(msg)
        probe.spin_until(
            lambda: any(fragment in s.message or fragment in str(s.values) for m in diags for s in m.status),
            15,
            f"a refusal saying {fragment!r}",
        )
        probe.spin_for(0.3)
        q = np.array([s.position for s in states[n0:]])
        assert len(q) > 10 and np.abs(q - HOME).max() < 1e-9  # the arm held

    refused(
        JointTrajectory(joint_names=NAMES, points=[point(2.0, HOME, [50.0, 0, 0, 0, 0, 0])]),
        "joint_1 velocity 50 rad/s beyond its limit",
    )
    refused(
        JointTrajectory(joint_names=NAMES, points=[point(10.0, HOME, [1.7e308] * 6), point(20.0, HOME, [0.0] * 6)]),
        "velocity 1.7e+308 rad/s beyond its limit",
    )
    far = JointTrajectory(joint_names=NAMES, points=[point(1.0, W1)])
    far.header.stamp.sec = probe.node.get_clock().now().seconds_nanoseconds()[0] + 365 * 86400
    refused(far, "s ahead of this node's clock (command_horizon_s 1)")
    big = JointTrajectory(joint_names=NAMES, points=[point(0.001 * (k + 1), HOME) for k in range(1500)])
    refused(big, "it has 1500 points; at most 1000 are followed (max_trajectory_points)")
    # a trajectory followed to its end, then nothing: the arm holds and no watchdog trips
    n0 = len(states)
    pub.publish(JointTrajectory(joint_names=NAMES, points=[point(0.5, W1)]))
    probe.spin_until(lambda: len(states) > n0 and np.abs(np.array(states[-1].position) - W1).max() < 1e-6, 20, "W1")
    probe.spin_for(1.5)  # three times the watchdog's 0.5 s
    assert "refused (watchdog)" not in procs.log("driver"), procs.log("driver")
    assert np.abs(np.array(states[-1].position) - W1).max() < 1e-6


WAYPOINTS = [(1.0, W1), (2.0, W2)]


def _stamped_run(probe, wait_s: float):
    """WAYPOINTS sent to the driver stamped a second ahead, its joint_states until a second after
    their end: (the trajectory as the driver joins it from HOME at rest, its stamp, stamps, joints)."""
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from vs6577_common.nodes.qos import qos_profile
    from vs6577_driver.joint_trajectory import join, prepare
    from vs6577_kinematics.model import VS6577

    states = probe.collect(JointState, "joint_states")
    pub = probe.node.create_publisher(JointTrajectory, "joint_trajectory", qos_profile("trajectory"))
    probe.spin_until(lambda: pub.get_subscription_count() > 0 and len(states) > 10, wait_s, "the driver")
    msg = _trajectory(WAYPOINTS)
    start = probe.node.get_clock().now().nanoseconds + NS  # a second ahead: it starts at its stamp
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(start, NS)
    pub.publish(msg)
    stamp = lambda s: s.header.stamp.sec * NS + s.header.stamp.nanosec  # noqa: E731
    probe.spin_until(lambda: stamp(states[-1]) > start + 3 * NS, 30, "the trajectory's end")
    t = np.array([stamp(s) for s in states])
    q = np.array([s.position for s in states])
    times, points = [w[0] for w in WAYPOINTS], [w[1] for w in WAYPOINTS]
    return join(prepare(NAMES, times, points, None, VS6577), HOME, [0.0] * 6, 0, VS6577), start, t, q


def _largest_error(plan, begin: int, t: np.ndarray, q: np.ndarray) -> float:
    """The largest joint error against the trajectory started at ``begin``, from 0.2 s into it (the
    start's advance cannot be led) to 2.5 s."""
    moving = (t >= begin + 0.2 * NS) & (t <= begin + 2.5 * NS)
    return float(np.abs(q[moving] - np.array([plan.sample(int(x) - begin) for x in t[moving]])).max())


def test_with_feedforward_the_driver_shapes_a_trajectory_so_the_arm_follows_it_in_time(ros):
    # the trajectory's whole future is known: each set-point is shaped for the servo's own model,
    # so the arm is on the trajectory at each stamp, where unshaped it lags by tens of milliradians
    from vs6577_common.topics import NODES

    _, procs, probe = ros
    procs.start("driver", NODES["driver"], start_enabled=True, feedforward="own", command_delay_s=0.03)
    plan, start, t, q = _stamped_run(probe, 30)
    err = _largest_error(plan, int(t[t >= start][0]), t, q)  # from the servo cycle that started it
    print("largest joint error over the trajectory (rad):", err)
    assert err < 1e-3, err
    assert np.abs(q[-1] - W2).max() < 1e-6  # and it ends on its last point


def test_over_the_controller_link_a_shaped_trajectory_follows_from_the_step_that_starts_it(ros):
    # the emulator in Ethernet slave mode; the model is identify's of a run on it: its dead time
    # holds the link and the controller's buffer, so the set-point of each 8 ms step is shaped for
    # that step's time. A trajectory starts at the first step at or after its stamp
    from emulator_process import EmulatorProcess

    from vs6577_common.topics import NODES
    from vs6577_driver.bcap import rc

    model = Path(__file__).resolve().parents[1] / "data" / "identified_emulator_link.yaml"
    _, procs, probe = ros
    with EmulatorProcess() as emu:
        procs.start("driver", NODES["driver"], mode="serial", port=f"socket://127.0.0.1:{emu.port}",
                    start_enabled=True, command_delay_s=0.03, feedforward=str(model))  # fmt: skip
        plan, start, t, q = _stamped_run(probe, 60)
        assert emu.state().error == 0
    # where in the cycle after the stamp it started (to 0.25 ms): the error from there
    err = min(_largest_error(plan, start + k * 250_000, t, q) for k in range(rc.CYCLE_NS // 250_000 + 1))
    print(
        "largest joint error from the step that started it (rad):",
        err,
        "from the stamp:",
        _largest_error(plan, start, t, q),
    )
    assert err < 1e-3, err  # unshaped: 0.04 rad, the servo's and the link's lag
    assert np.abs(q[-1] - W2).max() < 1e-6
