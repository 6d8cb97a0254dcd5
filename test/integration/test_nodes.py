"""Each node against bad input over real DDS: it refuses with a reason, keeps running, the arm never jumps."""

from __future__ import annotations

import contextlib
import math
import signal
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rosbags.rosbag2 import Reader
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

import vs6577_kinematics as kin
from vs6577_common.nodes.qos import LATCHED_QOS, STREAM_QOS
from vs6577_eval import reference

HOME = list(kin.VS6577.home)
NAMES = [f"joint_{i}" for i in range(1, 7)]


def _diag_values(msgs: list) -> dict[str, str]:
    out: dict[str, str] = {}
    for m in msgs:
        for st in m.status:
            for kv in st.values:
                out[kv.key] = kv.value
    return out


def _pose(stamp_ns: int, xyz, quat, frame="base_link") -> PoseStamped:
    m = PoseStamped()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = xyz
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = quat
    return m


def _wait_matched(probe, pub, n: int = 1, timeout: float = 20.0) -> None:
    probe.spin_until(lambda: pub.get_subscription_count() >= n, timeout, f"a subscriber on {pub.topic_name}")
    probe.spin_for(0.5)


def test_ik_solver_refuses_bad_poses_and_keeps_going(ros):
    _, procs, probe = ros
    p1 = (0.35, 0.0, 0.60)
    down = (0.0, 1.0, 0.0, 0.0)  # rpy (0, 180 deg, 0)
    seed = kin.solve_nearest(kin.pose_matrix(p1, quaternion=down), HOME)
    procs.start("ik_solver", "vs6577_kinematics.nodes.ik_solver", max_step_rad=0.3, seed_joints=seed.tolist())
    pub = probe.node.create_publisher(PoseStamped, "reference_pose", STREAM_QOS)
    got = probe.collect(JointState, "joint_command")
    diags = probe.collect(DiagnosticArray, "diagnostics", 50)
    _wait_matched(probe, pub)
    yawed = tuple(kin.matrix_to_quaternion(kin.rpy_to_matrix((0.0, math.pi, math.pi / 2))))
    cases = [
        ("ok", p1, down, "base_link"),
        ("nan", (float("nan"), 0.0, 0.6), down, "base_link"),
        ("quaternion", p1, (0.0, 2.0, 0.0, 0.0), "base_link"),
        ("unreachable", (3.0, 0.0, 0.6), down, "base_link"),
        ("frame", p1, down, "tool0"),
        ("ok", (0.351, 0.0, 0.60), down, "base_link"),
        ("jump", (0.351, 0.0, 0.60), yawed, "base_link"),  # J6 would turn 90 deg in one sample
        ("ok", (0.352, 0.0, 0.60), down, "base_link"),
    ]
    for i, (_, xyz, q, frame) in enumerate(cases):
        pub.publish(_pose(10**9 + i, xyz, q, frame))
    ok = [10**9 + i for i, c in enumerate(cases) if c[0] == "ok"]
    probe.spin_until(lambda: len(got) >= len(ok), 10, "the valid commands")
    probe.spin_until(lambda: "refused_jump" in _diag_values(diags), 10, "diagnostics")
    probe.spin_for(0.5)
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got] == ok  # exactly the valid ones
    v = _diag_values(diags)
    for kind in ("nan", "quaternion", "unreachable", "frame", "jump"):
        assert v[f"refused_{kind}"] == "1", (kind, v)
    assert procs.alive("ik_solver")
    log = procs.log("ik_solver")
    assert "out of reach" in log and "|q| = 2" in log and "'tool0'" in log and "max_step_rad" in log
    # the command after the refused jump continues from the last accepted one
    assert np.abs(np.array(got[-1].position) - np.array(got[-2].position)).max() < 0.01


def test_ik_solver_publishes_valid_poses_with_their_stamps(ros):
    _, procs, probe = ros
    procs.start("ik_solver", "vs6577_kinematics.nodes.ik_solver", seed_joints=HOME)
    pub = probe.node.create_publisher(PoseStamped, "reference_pose", STREAM_QOS)
    got = probe.collect(JointState, "joint_command")
    _wait_matched(probe, pub)
    traj = reference.generate(reference.profile("short", transition_s=1.0, circle_s=1.0, return_s=1.0, rate_hz=100.0))
    quat = kin.matrix_to_quaternion(traj.poses)
    bad_at = {50, 120, 200}
    for i in range(len(traj)):
        if i in bad_at:
            pub.publish(_pose(10**9 + i, (float("nan"), 0.0, 0.0), (0, 0, 0, 1)))  # bad samples in between
        pub.publish(_pose(10**9 + i, traj.positions[i], quat[i]))
    probe.spin_until(lambda: len(got) >= len(traj), 20, "all commands")
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got] == [10**9 + i for i in range(len(traj))]
    assert all(list(m.name) == NAMES for m in got)
    q = np.array([m.position for m in got])
    np.testing.assert_allclose(q, traj.q, atol=1e-9)


def _driver(procs, **params):
    base = dict(start_enabled=True, watchdog_s=0.3, rate_hz=200.0)
    base.update(params)
    return procs.start("driver", "vs6577_driver.nodes.driver", **base)


def _cmd(q, names=NAMES) -> JointState:
    m = JointState()
    m.name = list(names)
    m.position = [float(v) for v in q]
    return m


def test_driver_refuses_bad_commands_and_never_jumps(ros):
    _, procs, probe = ros
    _driver(procs)
    pub = probe.node.create_publisher(JointState, "joint_command", STREAM_QOS)
    states = probe.collect(JointState, "joint_states")
    diags = probe.collect(DiagnosticArray, "diagnostics", 50)
    _wait_matched(probe, pub)
    probe.spin_until(lambda: len(states) > 20, 10, "joint_states")
    bad = [
        _cmd(HOME, names=["j1", "j2", "j3", "j4", "j5", "j6"]),  # unknown names
        _cmd(HOME[:5], names=NAMES[:5]),  # wrong length
        _cmd([0.0, float("nan"), 1.5, 0.0, 0.0, 0.0]),  # NaN
        _cmd([0.0, 0.0, 1.5, 0.0, math.radians(150), 0.0]),  # J5 beyond 120 deg
    ]
    m = _cmd(HOME)
    m.position = HOME[:3]
    bad.append(m)  # names and positions of different lengths
    for b in bad:
        pub.publish(b)

    def refused(key: str) -> int:
        return int(_diag_values(diags).get(key, 0))

    probe.spin_until(lambda: refused("refused_malformed") + refused("refused_limits") >= 5, 20, "5 refusals reported")
    v = _diag_values(diags)
    assert int(v.get("refused_malformed", 0)) == 4 and int(v.get("refused_limits", 0)) == 1, v
    q = np.array([s.position for s in states])
    assert np.abs(q - HOME).max() < 1e-12  # nothing moved
    # a far target: approached within the velocity and acceleration limits
    n0 = len(states)
    target = HOME.copy()
    target[0] = 1.0
    for _ in range(3):
        pub.publish(_cmd(target))
        probe.spin_for(0.1)
    # commands stop: the watchdog holds the arm where it is, then a burst after the pause
    probe.spin_until(lambda: refused("refused_watchdog") >= 1, 20, "the watchdog to trip")
    target2 = HOME.copy()
    target2[0] = -0.5
    for _ in range(20):
        pub.publish(_cmd(target2))
    probe.spin_until(lambda: states[-1].position[0] < 0.0, 20, "the arm passing 0 toward the second target")
    assert procs.alive("driver")
    q = np.array([s.position for s in states[n0:]])
    dq = np.diff(q, axis=0) * 200.0  # rad/s at 200 Hz
    vmax = np.array(kin.VS6577.velocity)
    assert np.all(np.abs(dq) <= vmax * (1 + 1e-9))
    acc = np.diff(dq, axis=0) * 200.0
    assert np.all(np.abs(acc) <= np.array(kin.VS6577.acceleration) * (1 + 1e-6) + 1e-6)
    assert q[:, 0].max() > 0.05  # it did move toward the first target before the watchdog held it
    assert q[-1, 0] < 0.0, (q[::20, 0].round(3).tolist(), procs.log("driver"))  # and then toward the second


def test_driver_services_enable_disable_stop(ros):
    _, procs, probe = ros
    procs.start("driver", "vs6577_driver.nodes.driver", rate_hz=200.0)  # starts disabled
    pub = probe.node.create_publisher(JointState, "joint_command", STREAM_QOS)
    states = probe.collect(JointState, "joint_states")
    diags = probe.collect(DiagnosticArray, "diagnostics", 50)
    _wait_matched(probe, pub)
    target = HOME.copy()
    target[1] = 0.5
    pub.publish(_cmd(target))
    probe.spin_until(lambda: int(_diag_values(diags).get("refused_disabled", 0)) >= 1, 20, "the refusal while disabled")
    assert abs(states[-1].position[1]) < 1e-12  # disabled: did not move
    assert probe.call(Trigger, "/driver/enable").success
    for _ in range(10):
        pub.publish(_cmd(target))
        probe.spin_for(0.05)
    probe.spin_until(lambda: states[-1].position[1] > 0.3, 20, "the enabled arm following")
    far = HOME.copy()
    far[1] = -0.9
    pub.publish(_cmd(far))
    probe.spin_until(lambda: states[-1].velocity[1] < -0.3, 5, "the arm moving toward the far target")
    res = probe.call(Trigger, "/driver/stop")
    assert res.success
    n = len(states)
    probe.spin_until(lambda: len(states) > n + 60, 20, "0.3 s of joint states after the stop")
    after = states[n + 5 :]  # a few may have been in flight when the stop was served
    assert after and all(s.velocity[1] == 0.0 for s in after)  # stopped at once
    assert (
        len({s.position[1] for s in after}) == 1 and after[0].position[1] > -0.9 + 0.05
    )  # and stays short of the target
    pub.publish(_cmd(target))
    m = len(states)
    probe.spin_until(lambda: len(states) > m + 100, 20, "0.5 s of joint states after the command")
    assert all(abs(s.velocity[1]) == 0.0 for s in states[n + 1 :])  # commands ignored after e-stop
    probe.spin_until(
        lambda: any(st.level == DiagnosticStatus.ERROR and "e-stop" in st.message for m in diags for st in m.status),
        5,
        "ERROR on diagnostics",
    )
    assert probe.call(Trigger, "/driver/enable").success and probe.call(Trigger, "/driver/disable").success


def test_fk_publisher_keeps_stamps_and_refuses_bad_joint_states(ros):
    _, procs, probe = ros
    procs.start("fk_publisher", "vs6577_kinematics.nodes.fk_publisher")
    pub = probe.node.create_publisher(JointState, "joint_states", STREAM_QOS)
    got = probe.collect(PoseStamped, "fk_pose")
    diags = probe.collect(DiagnosticArray, "diagnostics", 50)
    _wait_matched(probe, pub)
    q = [0.1, 0.2, 1.4, 0.3, 0.5, 0.6]
    shuffled = _cmd([q[i] for i in (5, 4, 3, 2, 1, 0)], names=NAMES[::-1])
    for i, m in enumerate([_cmd(q), _cmd(q[:5], NAMES[:5]), _cmd([float("inf"), *q[1:]]), shuffled]):
        m.header.stamp.sec = 100 + i
        pub.publish(m)
    probe.spin_until(lambda: len(got) >= 2, 10, "fk_pose")
    # the two refusals are counted after the last message was handled: nothing more is on its way
    probe.spin_until(lambda: int(_diag_values(diags).get("refused_joints", 0)) >= 2, 20, "2 refusals reported")
    assert [m.header.stamp.sec for m in got] == [100, 103]
    T = kin.forward(q)
    for m in got:
        p = m.pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], T[:3, 3], atol=1e-12)
        o = m.pose.orientation
        np.testing.assert_allclose(kin.quaternion_to_matrix((o.x, o.y, o.z, o.w)), T[:3, :3], atol=1e-12)
        assert m.header.frame_id == "base_link"
    assert int(_diag_values(diags)["refused_joints"]) == 2


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_evaluator_leaves_a_readable_bag_on_signal(ros, tmp_path, sig):
    _, procs, probe = ros
    bag = tmp_path / "bag"
    procs.start("rmse_evaluator", "vs6577_eval.nodes.evaluator", bag_path=str(bag), report_dir=str(tmp_path))
    ref = probe.node.create_publisher(PoseStamped, "reference_pose", STREAM_QOS)
    fk = probe.node.create_publisher(PoseStamped, "fk_pose", STREAM_QOS)
    win = probe.node.create_publisher(String, "trajectory_windows", LATCHED_QOS)
    _wait_matched(probe, ref)
    _wait_matched(probe, fk)
    t0 = time.time_ns()
    import json

    win.publish(
        String(data=json.dumps({"windows_ns": {"transition": [t0, t0 + 10**9], "circle": [t0 + 10**9, t0 + 10**10]}}))
    )
    n = 1500
    for i in range(n):
        t = t0 + i * 1_000_000
        ref.publish(_pose(t, (0.3 + 1e-5 * i, 0.0, 0.6), (0, 1, 0, 0)))
        fk.publish(_pose(t, (0.3 + 1e-5 * i + 0.001, 0.0, 0.6), (0, 1, 0, 0)))
        if i % 100 == 0:
            probe.spin_for(0.01)
    probe.spin_for(1.0)
    assert procs.stop("rmse_evaluator", sig) == 0
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts["/reference_pose"] == n and counts["/fk_pose"] == n
        assert sum(1 for _ in reader.messages()) == sum(counts.values())
    import json as _json

    rep = _json.loads((tmp_path / "report.json").read_text())
    assert rep["phases"]["circle"]["rmse_m"]["x"] == pytest.approx(0.001, abs=1e-9)


def _param(name: str, value: float) -> Parameter:
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))


def test_parameters_out_of_range_are_refused(ros):
    _, procs, probe = ros
    p = procs.start("driver_bad", "vs6577_driver.nodes.driver", rate_hz=99999.0)
    assert p.wait(30) == 2
    log = procs.log("driver_bad")
    assert "rate_hz" in log and "[10, 4000]" in log
    p = procs.start("tp_bad", "vs6577_eval.nodes.trajectory_publisher", profile="fast")
    assert p.wait(30) == 2
    assert "profile" in procs.log("tp_bad") and "paper" in procs.log("tp_bad")
    p = procs.start("tp_path", "vs6577_eval.nodes.trajectory_publisher", path="/nonexistent/square.yaml")
    assert p.wait(30) == 2
    assert "cannot read path file /nonexistent/square.yaml" in procs.log("tp_path")
    p = procs.start("tp_both", "vs6577_eval.nodes.trajectory_publisher", path="config/paths/square.yaml", circle_s=3.0)
    assert p.wait(30) == 2
    assert "['circle_s'] set the paper's experiment; with path, the file holds the path" in procs.log("tp_both")
    # at run time too: set_parameters answers with the reason
    procs.start("driver", "vs6577_driver.nodes.driver", rate_hz=100.0)
    req = SetParameters.Request(parameters=[_param("watchdog_s", -1.0)])
    res = probe.call(SetParameters, "/driver/set_parameters", req)
    assert not res.results[0].successful and "watchdog_s" in res.results[0].reason
    req = SetParameters.Request(parameters=[_param("watchdog_s", 2.0)])
    assert probe.call(SetParameters, "/driver/set_parameters", req).results[0].successful


def test_a_node_reports_the_peers_each_of_its_endpoints_has_matched(ros):
    # what `vs6577 experiment` waits on before it starts a trajectory: each side's own match,
    # not the graph (which lists an endpoint before its peers have matched it)
    import json

    from vs6577_common.topics import NODES
    from vs6577_eval.experiment.graph import MATCHED, REQUIRED

    _, procs, probe = ros
    procs.start("driver", NODES["driver"])
    before = probe.call(Trigger, "/driver/matched")
    seen = json.loads(before.message)
    assert seen["sub"]["/joint_command"] == 0 and seen["pub"]["/joint_states"] == 0
    pub = probe.node.create_publisher(JointState, "joint_command", STREAM_QOS)
    got = probe.collect(JointState, "joint_states")

    def matched():
        seen.update(json.loads(probe.call(Trigger, "/driver/matched").message))
        return seen["sub"]["/joint_command"] == 1 and seen["pub"]["/joint_states"] == 1

    probe.spin_until(matched, 20, "the driver to match the probe's writer and reader")
    assert pub.get_subscription_count() == 1 and got is not None
    # the runner waits on every stream's writer and readers, both sides
    streams = {t for t in REQUIRED}
    assert {t for entries in MATCHED.values() for k, t, _ in entries if k == "pub"} == streams
    assert {t for entries in MATCHED.values() for k, t, _ in entries if k == "sub"} == streams
    for topic, n in REQUIRED.items():
        assert sum(c for entries in MATCHED.values() for k, t, c in entries if k == "pub" and t == topic) == n


@contextlib.contextmanager
def _driver_here(ros_domain):
    """The driver node itself, in this process, enabled; closed on the way out."""
    import os

    import rclpy

    from vs6577_driver.nodes.driver import Driver

    os.environ.update(ros_domain)
    context = rclpy.Context()
    rclpy.init(context=context, args=["--ros-args", "-p", "start_enabled:=true"])
    node = None
    try:
        node = Driver(context=context)
        yield node
    finally:
        if node is not None:
            node.planner.close()
            node.destroy_node()
        rclpy.shutdown(context=context)


def test_a_servo_state_that_is_not_finite_is_never_published(ros_domain):
    # its servo state poisoned by hand (no input can do it now), and the cycle that follows holds
    # at the last finite state, disabled, with an ERROR
    from vs6577_common import cdr

    with _driver_here(ros_domain) as node:
        published = []
        node.pub.publish = published.append  # the CDR bytes each cycle would send
        node._tick()
        good = list(node.servo.measured())
        node.servo.motor[2] = float("nan")
        node.servo.link[2] = float("nan")
        time.sleep(0.01)
        node._tick()
        assert published, "no cycle ran"
        for raw in published:
            _t, _names, pos, vel = cdr.joint_state(bytes(raw))
            assert all(math.isfinite(x) for x in (*pos, *vel))
        assert not node.enabled and "not finite" in (node.diag._error or "")
        assert node.servo.measured() == pytest.approx(good)


def test_the_driver_keeps_only_the_faults_its_status_reports(ros_domain):
    # a driver that runs for weeks and faults again and again holds the newest FAULTS_KEPT faults,
    # and driver_status gives those, newest last
    import json

    from vs6577_driver.nodes.driver import FAULTS_KEPT

    with _driver_here(ros_domain) as node:
        sent = []
        node.status_pub.publish = sent.append
        for k in range(3 * FAULTS_KEPT):
            node.fault(f"fault {k}")
        node.publish_status()
        faults = json.loads(sent[-1].data)["faults"]
        assert [what for _t, what in faults] == [f"fault {k}" for k in range(2 * FAULTS_KEPT, 3 * FAULTS_KEPT)]
        assert len(node.faults) == FAULTS_KEPT and not node.enabled
