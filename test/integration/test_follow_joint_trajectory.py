"""The driver's FollowJointTrajectory action over DDS, with the real control_msgs types: goals
followed within tolerances, refused with their codes, cancelled, preempted, aborted on a path
tolerance, slowed by speed scaling; robot_status and reset_error after a controller fault."""

from __future__ import annotations

import json
import math
import time

import numpy as np
from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Duration

# from a ROS install, or built for the tests by test/interfaces/build (scripts/test runs it)
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTolerance
from emulator_process import EmulatorProcess
from rclpy.action import ActionClient
from ros_harness import set_param
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

import vs6577_kinematics as kin
from vs6577_common.nodes.qos import qos_profile
from vs6577_driver.joint_trajectory import NS

NAMES = [f"joint_{i}" for i in range(1, 7)]
HOME = list(kin.VS6577.home)
W1 = [0.3, 0.1, 1.4, 0.2, 0.3, 0.1]
W2 = [0.5, -0.1, 1.6, 0.0, 0.5, -0.2]
W3 = [0.2, 0.0, 1.5, -0.1, 0.2, 0.0]
ACTION = "vs6577_arm_controller/follow_joint_trajectory"
AMAX = np.array(kin.VS6577.acceleration)
RATE = 250.0


def _duration(t: float) -> Duration:
    sec = math.floor(t)
    return Duration(sec=sec, nanosec=round((t - sec) * NS))


def _goal(points, names=NAMES, path_tol=None, goal_tol=None, goal_time=0.0) -> FollowJointTrajectory.Goal:
    g = FollowJointTrajectory.Goal()
    g.trajectory = JointTrajectory(joint_names=list(names))
    for t, q in points:
        g.trajectory.points.append(JointTrajectoryPoint(positions=list(q), time_from_start=_duration(t)))
    g.path_tolerance = [JointTolerance(name=n, position=x) for n, x in (path_tol or {}).items()]
    g.goal_tolerance = [JointTolerance(name=n, position=x) for n, x in (goal_tol or {}).items()]
    g.goal_time_tolerance = _duration(goal_time)
    return g


class Client:
    def __init__(self, probe) -> None:
        self.probe = probe
        self.ac = ActionClient(probe.node, FollowJointTrajectory, ACTION)
        probe.spin_until(self.ac.server_is_ready, 30, "the action server")
        self.feedback: list = []  # (arrival s, feedback)

    def send(self, goal):
        fut = self.ac.send_goal_async(
            goal, feedback_callback=lambda m: self.feedback.append((time.monotonic(), m.feedback))
        )
        self.probe.spin_until(fut.done, 20, "the goal response")
        handle = fut.result()
        assert handle.accepted
        return handle

    def result(self, handle, timeout: float = 30.0):
        fut = handle.get_result_async()
        self.probe.spin_until(fut.done, timeout, "the result")
        return fut.result()


def _sim_driver(procs, probe, **params):
    procs.start("driver", "vs6577_driver.nodes.driver", start_enabled=True, rate_hz=RATE, **params)
    states = probe.collect(JointState, "joint_states")
    probe.spin_until(lambda: len(states) > 10, 30, "joint_states")
    return states


def _t(states) -> np.ndarray:
    return np.array([s.header.stamp.sec + s.header.stamp.nanosec / NS for s in states])


def _accel(states) -> np.ndarray:
    """Per-joint acceleration from the measured velocities (rad/s^2), each sample."""
    t, v = _t(states), np.array([s.velocity for s in states])
    return np.abs(np.diff(v, axis=0) / np.diff(t)[:, None])


def test_a_three_waypoint_goal_is_followed_within_its_tolerances(ros):
    _, procs, probe = ros
    states = _sim_driver(procs, probe)
    c = Client(probe)
    tol = {n: 0.3 for n in NAMES}
    h = c.send(
        _goal([(1.0, W1), (2.0, W2), (3.0, W3)], path_tol=tol, goal_tol={n: 0.002 for n in NAMES}, goal_time=3.0)
    )
    r = c.result(h)
    assert r.status == GoalStatus.STATUS_SUCCEEDED and r.result.error_code == 0, r.result.error_string
    probe.spin_for(0.3)  # the joint states sent meanwhile
    assert np.abs(np.array(states[-1].position) - W3).max() < 0.002
    # feedback at >= 50 Hz while it ran, desired - actual = error, joints named
    times = np.array([t for t, _ in c.feedback])
    moving = times[(times > times[0] + 0.1) & (times < times[0] + 2.9)]
    assert len(moving) / (moving[-1] - moving[0]) >= 50.0, len(moving) / (moving[-1] - moving[0])
    fb = c.feedback[len(c.feedback) // 2][1]
    assert list(fb.joint_names) == NAMES
    assert np.allclose(np.array(fb.desired.positions) - fb.actual.positions, fb.error.positions)
    assert 0.5 < fb.desired.time_from_start.sec + fb.desired.time_from_start.nanosec / NS < 3.0


def test_goals_with_an_unknown_joint_or_a_point_past_j3s_limit_are_refused_with_their_codes(ros):
    _, procs, probe = ros
    states = _sim_driver(procs, probe)
    c = Client(probe)
    n0 = len(states)
    r = c.result(c.send(_goal([(1.0, W1)], names=[*NAMES[:5], "joint_7"])))
    assert r.status == GoalStatus.STATUS_ABORTED and r.result.error_code == FollowJointTrajectory.Result.INVALID_JOINTS
    assert "joint_7" in r.result.error_string
    past = [*W1[:2], kin.VS6577.upper[2] + 0.1, *W1[3:]]
    r = c.result(c.send(_goal([(1.0, W1), (2.0, past)])))
    assert r.status == GoalStatus.STATUS_ABORTED and r.result.error_code == FollowJointTrajectory.Result.INVALID_GOAL
    assert "point 1" in r.result.error_string and "joint_3" in r.result.error_string, r.result.error_string
    r = c.result(c.send(_goal([(1.0, W1)], path_tol={"joint_2": -2.0})))
    assert r.result.error_code == FollowJointTrajectory.Result.INVALID_GOAL and "-1 (none)" in r.result.error_string
    probe.spin_for(0.3)
    assert np.abs(np.array([s.position for s in states[n0:]]) - HOME).max() < 1e-9  # nothing moved


def test_cancel_mid_motion_decelerates_within_the_limits_and_holds(ros):
    _, procs, probe = ros
    states = _sim_driver(procs, probe)
    c = Client(probe)
    far = [1.2, *HOME[1:]]
    h = c.send(_goal([(2.0, far)]))
    probe.spin_until(lambda: states[-1].position[0] > 0.4, 10, "J1 half-way")
    n_cancel = len(states)
    fut = h.cancel_goal_async()
    probe.spin_until(fut.done, 10, "the cancel response")
    r = c.result(h)
    assert r.status == GoalStatus.STATUS_CANCELED

    def at_rest() -> bool:
        v = np.array([s.velocity for s in states[-25:]])
        return len(states) > n_cancel + 25 and np.abs(v).max() < 1e-4

    probe.spin_until(at_rest, 10, "the arm at rest")
    stopped = np.array(states[-1].position)
    assert 0.4 < stopped[0] < 1.2 - 0.05  # stopped short of the goal, past where it was cancelled
    assert (_accel(states[n_cancel - 5 :]).max(axis=0) <= AMAX * 1.02).all(), _accel(states[n_cancel - 5 :]).max(axis=0)
    probe.spin_for(0.5)
    assert np.abs(np.array(states[-1].position) - stopped).max() < 1e-6  # and holds there


def test_a_new_goal_preempts_the_running_one_without_a_jump(ros):
    _, procs, probe = ros
    states = _sim_driver(procs, probe)
    c = Client(probe)
    first = c.send(_goal([(3.0, W1)]))
    probe.spin_until(lambda: abs(states[-1].position[0] - HOME[0]) > 0.1, 10, "the first goal moving")
    n0 = len(states)
    second = c.send(_goal([(2.0, W2)], goal_tol={n: 0.002 for n in NAMES}))
    r1 = c.result(first)
    assert r1.status == GoalStatus.STATUS_ABORTED and "preempted" in r1.result.error_string
    r2 = c.result(second)
    assert r2.status == GoalStatus.STATUS_SUCCEEDED, r2.result.error_string
    probe.spin_for(0.3)
    assert np.abs(np.array(states[-1].position) - W2).max() < 0.002
    assert (_accel(states[n0 - 5 :]).max(axis=0) <= AMAX * 1.02).all()  # joined at its speed: no jump


def test_speed_scaling_half_takes_twice_the_time_along_the_same_path(ros):
    _, procs, probe = ros
    _sim_driver(procs, probe)
    c = Client(probe)
    statuses = probe.collect(String, "robot_status", qos_profile("latched"))
    pub = probe.node.create_publisher(Float64, "/driver/speed_scaling_input", 10)

    def run() -> tuple[float, np.ndarray]:
        c.feedback.clear()
        h = c.send(_goal([(1.0, W1), (2.0, W2)]))
        assert c.result(h).status == GoalStatus.STATUS_SUCCEEDED
        q = np.array([f.desired.positions for _, f in c.feedback])
        t = np.array([f.header.stamp.sec + f.header.stamp.nanosec / NS for _, f in c.feedback])
        moving = np.nonzero(np.abs(np.diff(q, axis=0)).max(axis=1) > 1e-7)[0]
        return t[moving[-1] + 1] - t[moving[0]], q

    full, path_full = run()
    assert c.result(c.send(_goal([(2.0, HOME)]))).status == GoalStatus.STATUS_SUCCEEDED
    probe.spin_until(lambda: pub.get_subscription_count() > 0, 10, "the speed scaling input")
    pub.publish(Float64(data=0.5))
    probe.spin_until(lambda: statuses and json.loads(statuses[-1].data)["speed_scaling"] == 0.5, 10, "scaling 0.5")
    half, path_half = run()
    assert 1.9 <= half / full <= 2.1, (full, half)
    # the same path: every set-point of the slow run lies on the fast run's (within its sampling)
    seg = np.abs(np.diff(path_full, axis=0)).max()
    gap = [np.abs(path_full - q).max(axis=1).min() for q in path_half]
    assert max(gap) <= seg + 1e-9, (max(gap), seg)
    pub.publish(Float64(data=1.5))  # refused: out of range, the factor stays
    probe.spin_for(0.5)
    assert json.loads(statuses[-1].data)["speed_scaling"] == 0.5


def test_a_stalled_joint_aborts_the_goal_on_its_path_tolerance(ros):
    _, procs, probe = ros
    with EmulatorProcess(stall=(0, 0.5)) as emu:  # J1 blocks half a second after the motors go on
        try:
            port = f"socket://127.0.0.1:{emu.port}"
            procs.start("driver", "vs6577_driver.nodes.driver", mode="serial", port=port, start_enabled=True)
            states = probe.collect(JointState, "joint_states")
            probe.spin_until(lambda: len(states) > 20, 30, "the serial driver")
            c = Client(probe)
            probe.spin_for(1.0)  # the stall begins
            # the default path tolerance, set at run time, is what the goal (which gives none) runs under
            assert set_param(probe, "driver", "path_tolerance_rad", [0.05] * 6).successful
            h = c.send(_goal([(2.0, [0.5, *HOME[1:]])]))
            r = c.result(h)
            assert r.status == GoalStatus.STATUS_ABORTED
            assert r.result.error_code == FollowJointTrajectory.Result.PATH_TOLERANCE_VIOLATED, r.result.error_string
            assert "joint_1 position error" in r.result.error_string
            assert not emu.state().errors(), emu.state().counts  # no limit was crossed
        finally:
            procs.stop_all()


def test_reset_error_clears_a_controller_fault_and_rearms_the_driver(ros):
    from vs6577_driver.bcap import rc

    _, procs, probe = ros
    with EmulatorProcess() as emu:
        try:
            port = f"socket://127.0.0.1:{emu.port}"
            procs.start("driver", "vs6577_driver.nodes.driver", mode="serial", port=port, start_enabled=True)
            statuses = probe.collect(String, "robot_status", qos_profile("latched"))
            probe.spin_until(
                lambda: statuses and json.loads(statuses[-1].data)["motion_possible"], 30, "motion possible"
            )
            c = Client(probe)
            emu.fault(rc.BUFFER_EMPTY)

            def status() -> dict:
                return json.loads(statuses[-1].data)

            probe.spin_until(lambda: status()["in_error"], 10, "the fault on robot_status")
            s = status()
            assert not s["motion_possible"] and "0x84201482" in s["error_text"], s
            assert s["error_code"] == 0x84201482, s  # the controller's own code (@ERROR_CODE)
            r = c.result(c.send(_goal([(1.0, [0.2, *HOME[1:]])])))  # refused while motion is not possible
            assert r.status == GoalStatus.STATUS_ABORTED and "motion is not possible" in r.result.error_string
            res = probe.call(Trigger, "/driver/reset_error")
            assert res.success and "0x84201482" in res.message
            probe.spin_until(lambda: status()["motion_possible"] and not status()["in_error"], 15, "re-armed")
            assert status()["error_code"] == 0
            r = c.result(c.send(_goal([(1.0, [0.2, *HOME[1:]])], goal_tol={"joint_1": 0.002})))
            assert r.status == GoalStatus.STATUS_SUCCEEDED, r.result.error_string
            st = emu.state()
            assert st.slave_mode != 0 and st.error == 0
            # a fault while a goal runs ends it with the controller's error, not as superseded
            states = probe.collect(JointState, "joint_states")
            h = c.send(_goal([(3.0, [-0.4, *HOME[1:]])]))
            probe.spin_until(lambda: states and states[-1].position[0] < 0.1, 10, "the goal under way")
            emu.fault(rc.BUFFER_EMPTY)
            r = c.result(h)
            assert r.status == GoalStatus.STATUS_ABORTED and "0x84201482" in r.result.error_string, r.result
        finally:
            procs.stop_all()
