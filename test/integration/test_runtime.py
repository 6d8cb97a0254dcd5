"""Nothing that can jam: parameters at run time, future-stamped commands, lossy serial links, bad servo files."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from conftest import REPO
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from ros_harness import set_param
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

import vs6577_kinematics as kin
from vs6577_common.nodes.base import node_class
from vs6577_common.nodes.qos import STATUS_QOS, STREAM_QOS, qos_profile
from vs6577_common.topics import NODES

HOME = list(kin.VS6577.home)
NAMES = [f"joint_{i}" for i in range(1, 7)]


def _cmd(q, stamp_ns: int = 0) -> JointState:
    m = JointState()
    m.name = list(NAMES)
    m.position = [float(v) for v in q]
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return m


def _pose(stamp_ns: int, T: np.ndarray, frame: str = "base_link", scale: float = 1.0) -> PoseStamped:
    m = PoseStamped()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in T[:3, 3])
    q = kin.matrix_to_quaternion(T) * scale
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = (float(v) for v in q)
    return m


def test_every_parameter_is_settable_or_refused_as_read_only(ros, tmp_path):
    """set_parameters never answers "successful" for a value the node would not use."""
    _, procs, probe = ros
    procs.start("rmse_evaluator", NODES["rmse_evaluator"], report_dir=str(tmp_path), record=False)
    for name in ("trajectory_publisher", "ik_solver", "driver", "fk_publisher"):
        procs.start(name, NODES[name], **({"autostart": False} if name == "trajectory_publisher" else {}))

    for node, module in NODES.items():
        for p in node_class(module).PARAMS:
            res = set_param(probe, node, p.name, p.default)
            if p.dynamic:
                assert res.successful, (node, p.name, res.reason)
            else:
                assert not res.successful and "read-only" in res.reason, (node, p.name, res.reason)
    assert all(procs.alive(n) for n in NODES)


def test_runtime_parameters_take_effect(ros, tmp_path):
    _, procs, probe = ros
    p1 = kin.pose_matrix((0.35, 0.0, 0.60), rpy=(0.0, math.pi, 0.0))
    seed = kin.solve_nearest(p1, HOME).tolist()
    procs.start("ik_solver", NODES["ik_solver"], seed_joints=seed)
    procs.start("fk_publisher", NODES["fk_publisher"])
    procs.start("rmse_evaluator", NODES["rmse_evaluator"], report_dir=str(tmp_path), record=False)
    ref = probe.node.create_publisher(PoseStamped, "reference_pose", STREAM_QOS)
    fk_in = probe.node.create_publisher(PoseStamped, "fk_pose", STREAM_QOS)
    js_pub = probe.node.create_publisher(JointState, "joint_states", STREAM_QOS)
    cmds = probe.collect(JointState, "joint_command")
    fks = probe.collect(PoseStamped, "fk_pose")
    errs = probe.collect(Vector3Stamped, "tracking_error")
    status = probe.collect(String, "driver_status", STATUS_QOS)
    diags = probe.collect(DiagnosticArray, "/diagnostics", 100)
    probe.spin_until(
        lambda: (
            # joint_states: fk_publisher and the evaluator; fk_pose: fk_publisher and this probe
            ref.get_subscription_count() >= 2
            and js_pub.get_subscription_count() >= 2
            and probe.node.count_publishers("fk_pose") >= 2
            and all(probe.node.count_publishers(t) >= 1 for t in ("joint_command", "tracking_error"))
        ),
        30,
        "the nodes",
    )
    t = time.time_ns()

    def refused(key: str) -> int:
        """ik_solver's count of refusals for key, from its latest diagnostics (once a second)."""
        for d in reversed(diags):
            for st in d.status:
                if "ik_solver" in st.name:
                    return next((int(kv.value) for kv in st.values if kv.key == f"refused_{key}"), 0)
        return 0

    def refuse(pose: PoseStamped, key: str, n: int) -> None:
        # waits for the node to say it refused, so no fixed wait decides whether nothing came
        ref.publish(pose)
        probe.spin_until(lambda: refused(key) == n, 10, f"ik_solver refusing ({key})")
        assert len(cmds) == taken

    def take(pose: PoseStamped) -> None:
        nonlocal taken
        ref.publish(pose)
        taken += 1
        probe.spin_until(lambda: len(cmds) == taken, 10, "a joint_command")
        assert cmds[-1].header.stamp == pose.header.stamp

    taken = 0
    # ik frame_id: a pose in another frame is refused until frame_id names it
    refuse(_pose(t, p1, frame="tool_plate"), "frame", 1)
    assert set_param(probe, "ik_solver", "frame_id", "tool_plate").successful
    take(_pose(t + 1, p1, frame="tool_plate"))
    # ik max_step_rad: a pose 0.3 rad of J1 away is refused with 0.1, taken with 0
    far = kin.forward(np.array(seed) + np.array([0.3, 0, 0, 0, 0, 0]))
    assert set_param(probe, "ik_solver", "max_step_rad", 0.1).successful
    refuse(_pose(t + 2, far, frame="tool_plate"), "jump", 1)
    assert set_param(probe, "ik_solver", "max_step_rad", 0.0).successful
    take(_pose(t + 3, far, frame="tool_plate"))
    # ik quaternion_tolerance: |q| = 1.01 refused at 1e-3, taken at 0.05
    refuse(_pose(t + 4, far, frame="tool_plate", scale=1.01), "quaternion", 1)
    assert set_param(probe, "ik_solver", "quaternion_tolerance", 0.05).successful
    take(_pose(t + 5, far, frame="tool_plate", scale=1.01))
    # fk frame_id: the published poses carry the new frame
    # sent again on every spin until the pose comes: a sample written before fk_publisher's
    # reader has matched this writer is dropped by DDS (the writer's side can match first)
    js = JointState(name=NAMES, position=HOME)
    probe.spin_until(lambda: js_pub.publish(js) or (fks and fks[-1].header.frame_id == "base_link"), 10, "an fk_pose")
    assert set_param(probe, "fk_publisher", "frame_id", "world").successful
    probe.spin_until(lambda: js_pub.publish(js) or fks[-1].header.frame_id == "world", 10, "an fk_pose in world")

    # evaluator publish_error: tracking_error stops when it is set false
    def pair(k: int) -> int:
        s = t + 10_000_000 * (10 + k)
        ref.publish(_pose(s, p1))
        fk_in.publish(_pose(s, p1))
        return s

    for k in range(5):
        pair(k)
    probe.spin_until(lambda: len(errs) >= 3, 10, "tracking_error")
    assert set_param(probe, "rmse_evaluator", "publish_error", False).successful
    quiet = {pair(k) for k in range(5, 15)}
    # and on again: the pair after it comes out, and none of those sent while it was off
    assert set_param(probe, "rmse_evaluator", "publish_error", True).successful
    pair(15)
    pair(16)  # the error of a pair goes out once the reference covers its stamp
    last = t + 10_000_000 * 25
    probe.spin_until(lambda: any(_ns(e.header.stamp) == last for e in errs), 10, "tracking_error again")
    assert not quiet & {_ns(e.header.stamp) for e in errs}
    # driver watchdog_s: with 5 s no trip after 1 s without commands; with 0.2 s it trips
    # (started only now: its joint_states would give the evaluator a second fk_pose stream)
    procs.start("driver", NODES["driver"], start_enabled=True, rate_hz=100.0)
    drive = probe.node.create_publisher(JointState, "joint_command", STREAM_QOS)
    probe.spin_until(lambda: drive.get_subscription_count() >= 1, 10, "the driver")

    def trips() -> int:
        return len(json.loads(status[-1].data)["watchdog_trips_ns"]) if status else -1

    probe.spin_until(lambda: trips() >= 0, 10, "driver_status")
    n0 = trips()
    assert set_param(probe, "driver", "watchdog_s", 5.0).successful
    drive.publish(_cmd(HOME))
    probe.spin_for(1.2)
    assert trips() == n0
    assert set_param(probe, "driver", "watchdog_s", 0.2).successful
    probe.spin_until(lambda: trips() == n0 + 1, 5, "a watchdog trip")


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _j1(states: list) -> float:
    return states[-1].position[0]


@pytest.mark.parametrize("horizon", [1.0, 10.0])
def test_a_command_stamped_in_the_future_never_blocks_later_ones(ros, horizon):
    _, procs, probe = ros
    procs.start(
        "driver", NODES["driver"], start_enabled=True, rate_hz=200.0, command_delay_s=0.03, command_horizon_s=horizon
    )
    pub = probe.node.create_publisher(JointState, "joint_command", STREAM_QOS)
    states = probe.collect(JointState, "joint_states")
    status = probe.collect(String, "driver_status", STATUS_QOS)
    probe.spin_until(lambda: pub.get_subscription_count() and len(states) > 5 and status, 20, "the driver")
    future = HOME.copy()
    future[0] = -0.4
    pub.publish(_cmd(future, time.time_ns() + 5_000_000_000))  # 5 s ahead: a wrong clock
    good = HOME.copy()
    good[0] = 0.3
    end = time.time() + 2.0
    while time.time() < end:
        pub.publish(_cmd(good, time.time_ns()))
        probe.spin_for(0.02)
    probe.spin_until(lambda: abs(_j1(states) - 0.3) < 0.01, 10, "the good commands followed")
    if horizon < 5.0:
        probe.spin_until(lambda: json.loads(status[-1].data)["refused"].get("future") == 1, 10, "the refusal")
    else:  # inside the horizon it is taken, and applied at its time: after the good ones
        probe.spin_until(lambda: _j1(states) < -0.39, 10, "the future command, at its time")
        assert "future" not in json.loads(status[-1].data)["refused"]


def test_a_serial_line_at_115200_baud_refuses_slave_mode_and_moves_through_via_points(ros):
    """Too slow for the 8 ms cycle: the link opens and the joints are read; enabled, the commands
    move the arm through via-points the controller interpolates, never faster than its limits."""
    from ros_harness import start_emulator

    _, procs, probe = ros
    emu, port = start_emulator("--pty", "--baud", "115200")
    try:
        assert port.startswith("/dev/"), port
        procs.start("driver", NODES["driver"], mode="serial", port=port, baud=115200, start_enabled=False)
        states = probe.collect(JointState, "joint_states")
        probe.spin_until(lambda: len(states) > 10, 30, "the joints read over the serial line")
        assert np.abs(np.array(states[-1].position) - HOME).max() < 1e-6
        res = probe.call(Trigger, "/driver/enable")
        assert res.success, res.message
        pub = probe.node.create_publisher(JointState, "joint_command", STREAM_QOS)
        probe.spin_until(lambda: pub.get_subscription_count() > 0, 10, "the command subscription")
        n0 = len(states)
        end = time.monotonic() + 4.0
        while time.monotonic() < end:
            pub.publish(_cmd([0.3, *HOME[1:]], time.time_ns()))
            probe.spin_for(0.02)
        probe.spin_until(lambda: abs(states[-1].position[0] - 0.3) < 0.01, 10, "J1 at 0.3 rad")
        q = np.array([m.position for m in states[n0:]])
        t = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in states[n0:]])
        speed = np.abs(np.diff(q[:, 0])) / np.maximum(np.diff(t), 1e-3)
        assert speed.max() <= kin.VS6577.velocity[0]  # a step command, ramped by the controller
        assert procs.alive("driver")
    finally:
        emu.terminate()
        emu.wait(10)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("natural_hz: [6", "not valid YAML"),
        ("- 1\n- 2\n", "must hold a mapping"),
        ("natrual_hz: 6\n", "unknown servo parameter"),
        ("natural_hz: fast\n", "natural_hz"),
    ],
)
def test_a_malformed_servo_config_exits_2_with_a_message(ros, tmp_path, text, fragment):
    _, procs, _ = ros
    f = tmp_path / "servo.yaml"
    f.write_text(text)
    p = procs.start("driver", NODES["driver"], servo_config=str(f))
    assert p.wait(30) == 2
    log = procs.log("driver")
    assert fragment in log and str(f) in log and "Traceback" not in log, log


def test_robot_model_is_the_arm_the_nodes_compute_with(ros, tmp_path):
    # fk_publisher with a model file whose tool sits 0.1 m out along the flange's z axis
    _, procs, probe = ros
    text = (REPO / "config" / "vs6577_model.yaml").read_text()
    assert "tool: {xyz: [0, 0, 0]" in text
    f = tmp_path / "with_tool.yaml"
    f.write_text(text.replace("tool: {xyz: [0, 0, 0]", "tool: {xyz: [0, 0, 0.1]"))
    procs.start("fk_publisher", NODES["fk_publisher"], robot_model=str(f))
    poses = probe.collect(PoseStamped, "fk_pose", STREAM_QOS)
    pub = probe.node.create_publisher(JointState, "joint_states", STREAM_QOS)
    probe.spin_until(lambda: pub.get_subscription_count() > 0, 20, "fk_publisher")
    q = [0.1, -0.2, 1.8, 0.3, 0.7, -0.4]
    probe.spin_until(lambda: pub.publish(JointState(name=NAMES, position=q)) or poses, 20, "an fk_pose")
    p = poses[-1].pose.position
    want = kin.forward(q, kin.load_model(f))[:3, 3]
    assert np.allclose((p.x, p.y, p.z), want, atol=1e-12)
    assert np.linalg.norm(want - kin.forward(q)[:3, 3]) == pytest.approx(0.1, abs=1e-12)


def test_a_bad_robot_model_exits_2_with_a_message(ros, tmp_path):
    _, procs, _ = ros
    f = tmp_path / "arm.yaml"
    f.write_text("robot:\n  name: x\n  dh: []\n")
    for name in ("ik_solver", "driver"):
        p = procs.start(name, NODES[name], robot_model=str(f))
        assert p.wait(30) == 2
        log = procs.log(name)
        assert "robot_model" in log and str(f) in log and "'dh' must be a list of 6 rows" in log, log
        assert "Traceback" not in log, log


def test_a_controller_port_no_socket_can_reach_exits_2_with_a_message(ros):
    _, procs, _ = ros
    p = procs.start("driver", NODES["driver"], mode="serial", port="socket://10.0.0.2:500700")
    assert p.wait(30) == 2
    log = procs.log("driver")
    assert "port 'socket://10.0.0.2:500700': the port must be a number 1 to 65535 (b-CAP's is 5007)" in log, log
    assert "Traceback" not in log, log


def test_diagnostics_is_absolute_and_names_the_namespace(ros):
    # under a namespace every topic moves except /diagnostics, where aggregators listen
    _, procs, probe = ros
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos_profile("diagnostics"))
    poses = probe.collect(PoseStamped, "/arm1/fk_pose", STREAM_QOS)
    procs.start("fk_publisher", NODES["fk_publisher"], namespace="/arm1")
    pub = probe.node.create_publisher(JointState, "/arm1/joint_states", STREAM_QOS)
    probe.spin_until(lambda: pub.get_subscription_count() > 0, 20, "fk_publisher in /arm1")
    probe.spin_until(lambda: pub.publish(JointState(name=NAMES, position=HOME)) or poses, 20, "/arm1/fk_pose")
    probe.spin_until(lambda: diags, 20, "a status on /diagnostics")
    assert {st.name for m in diags for st in m.status} == {"arm1/fk_publisher: fk"}


def test_the_parameter_file_applies_under_a_namespace(ros):
    # config/experiment.yaml keys its nodes /**/<node>: launched with namespace:=arm1 (or any),
    # the nodes still get its values, not their defaults
    from rcl_interfaces.srv import GetParameters

    _, procs, probe = ros
    cfg = str(REPO / "config" / "experiment.yaml")
    procs.start("driver", NODES["driver"], params_file=cfg, namespace="/arm1")
    res = probe.call(GetParameters, "/arm1/driver/get_parameters", GetParameters.Request(names=["command_delay_s"]))
    assert res.values[0].double_value == pytest.approx(0.03)
    from vs6577_driver.nodes.driver import Driver

    default = next(p.default for p in Driver.PARAMS if p.name == "command_delay_s")
    assert default != pytest.approx(0.03)  # not the default


def test_node_clock_follows_use_sim_time_set_at_run_time(ros_domain):
    """NodeClock reads the wall clock, or the ROS clock once use_sim_time is set (and back)."""
    import rclpy
    from rclpy.parameter import Parameter

    from vs6577_common.nodes.clock import NodeClock

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("clock_probe", context=context)
        now = NodeClock(node)
        assert abs(now() - time.time_ns()) < 1e9  # the wall clock
        assert node.set_parameters([Parameter("use_sim_time", value=True)])[0].successful
        # simulated time with no /clock message yet reads 0: what the node's own clock says
        assert now() == node.get_clock().now().nanoseconds == 0
        assert node.set_parameters([Parameter("use_sim_time", value=False)])[0].successful
        assert abs(now() - time.time_ns()) < 1e9
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
