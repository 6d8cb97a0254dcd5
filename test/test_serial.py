"""The driver in mode serial against the controller emulator, over real DDS and a real pty / TCP link."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

import vs6577_kinematics as kin
from vs6577_driver.bcap.codec import ERR_ESTOP, ERR_SPEED_LIMIT
from vs6577_driver.bcap.emulator import Controller, Faults, Server
from vs6577_driver.bcap.session import link_rate_hz
from vs6577_eval import bag as bags
from vs6577_eval.nodes import runner as experiment
from vs6577_kinematics.nodes.rosutil import STREAM_QOS

NAMES = [f"joint_{i}" for i in range(1, 7)]


def test_experiment_in_serial_mode_against_the_emulator(tmp_path, ros_domain):
    short = {"transition_s": 2.0, "circle_s": 4.0, "return_s": 2.0}
    rep = experiment.run(
        experiment.Settings(
            out_dir=tmp_path / "run",
            overrides={"trajectory_publisher": short},
            env=ros_domain,
            quiet=True,
            emulator_baud=115200,
        ),
        plots_too=False,
    )
    c = rep["phases"]["circle"]
    # sampled at what the emulated 115200 baud line carries (one slvMove round trip per joint
    # state: at most ~51 Hz), not 1024 Hz; however fast the machine streamed, every joint state
    # the controller reported during the circle became an output sample
    assert 0 < c["n"] <= 1.05 * link_rate_hz(115200) * short["circle_s"]
    a, b = rep["windows_ns"]["circle"]
    data = bags.load(tmp_path / "run" / "bag")
    js = data.joints
    assert js is not None
    # the phase is [a, b), and a sample after the circle's last reference stamp (the last ~1 ms,
    # which a 44 Hz stream hits in ~4 % of runs) is not compared across the boundary (metrics.reference_at)
    ref_t = data.reference.t
    last = ref_t[(ref_t >= a) & (ref_t < b)].max()
    assert c["n"] == int(((js.t >= a) & (js.t < b) & (js.t <= last)).sum())
    # like sim mode (servo lag 80 ms + 30 ms command delay), plus the serial link's own delay
    assert 0.11 < c["lag_s"] < 0.25
    assert c["rmse_compensated_m"]["3d"] < 0.002
    assert (tmp_path / "run" / "bag" / "metadata.yaml").exists()


def _diag(msgs) -> list:
    return [st for m in msgs for st in m.status]


def _no_jump(states, vmax_scale=1.0) -> float:
    """Largest joint speed between consecutive joint_states relative to the limits."""
    q = np.array([s.position for s in states])
    t = np.array([s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec for s in states])
    dt = np.maximum(np.diff(t), 1e-3)
    return float((np.abs(np.diff(q, axis=0)) / dt[:, None] / np.array(kin.VS6577.velocity)).max())


def test_serial_driver_survives_a_closed_link_a_controller_error_and_an_estop(ros):
    _, procs, probe = ros
    ctrl = Controller()
    faults = Faults()
    srv = Server(ctrl, crc=False, faults=faults)
    port = srv.start_tcp("127.0.0.1", 0)
    try:
        # velocity_scale 0.25: moves slow enough (J1 ~1.4 rad/s) that step 4 can disable one mid-way
        procs.start(
            "driver",
            "vs6577_driver.nodes.driver",
            mode="serial",
            port=f"socket://127.0.0.1:{port}",
            start_enabled=True,
            stream_hz=50.0,
            reconnect_s=0.2,
            velocity_scale=0.25,
        )
        pub = probe.node.create_publisher(JointState, "joint_command", STREAM_QOS)
        states = probe.collect(JointState, "joint_states")
        diags = probe.collect(DiagnosticArray, "diagnostics", 50)
        probe.spin_until(lambda: len(states) > 5 and pub.get_subscription_count() > 0, 20, "the serial driver")
        cmd = JointState()
        cmd.name = NAMES

        def drive(seconds: float, j1: float) -> None:
            end = time.time() + seconds
            while time.time() < end:
                cmd.position = [j1, 0.0, math.pi / 2, 0.0, 0.3, 0.0]
                pub.publish(cmd)
                probe.spin_for(0.02)

        drive(1.5, 0.3)
        assert abs(states[-1].position[0] - 0.3) < 1e-3  # followed the command
        # 1) the link closes mid-run: reported, then reconnected, and no jump on the way
        faults.close_after = srv.requests + 10
        n0 = len(states)
        drive(2.5, 0.5)
        probe.spin_until(
            lambda: any("b-CAP link" in st.message for st in _diag(diags)), 5, "the lost link on diagnostics"
        )
        drive(1.0, 0.5)
        assert len(states) > n0 + 20 and abs(states[-1].position[0] - 0.5) < 1e-3  # resumed
        # 2) a controller error (speed-limit-over, as if a set-point were too fast)
        with ctrl.lock:
            ctrl._fault(ERR_SPEED_LIMIT)
        drive(1.5, 0.2)
        assert abs(states[-1].position[0] - 0.2) < 1e-3  # ClearError on reconnect, resumed
        # 2b) a well-framed reply with the wrong content (how a worker bug would show): reported
        # as an ERROR, the session restarts, the stream resumes; the worker never dies
        faults.malformed_every = 25
        drive(1.0, 0.3)
        faults.malformed_every = 0
        probe.spin_until(
            lambda: any("b-CAP worker error" in st.message for st in _diag(diags)), 5, "the worker error on diagnostics"
        )
        drive(1.5, 0.25)
        assert abs(states[-1].position[0] - 0.25) < 1e-3
        assert _no_jump(states) <= 1.0 + 1e-6  # never faster than the joint limits, all along
        assert procs.alive("driver")
        # 3) e-stop: Robot_Halt on the controller, and nothing moves until enable
        assert probe.call(Trigger, "/driver/stop").success
        probe.spin_until(lambda: ctrl.error == ERR_ESTOP, 5, "Robot_Halt at the controller")
        n1 = len(states)
        drive(1.0, 0.6)
        assert len(states) - n1 <= 3  # the session is closed: no more set-points
        assert any(st.level == DiagnosticStatus.ERROR for st in _diag(diags))
        assert probe.call(Trigger, "/driver/enable").success
        drive(2.0, 0.6)
        assert abs(states[-1].position[0] - 0.6) < 1e-3
        # 4) disabled half-way to a far target, then enabled with no new command: it holds where
        # it stopped and does not resume toward the old target
        cmd.position = [-1.2, 0.0, math.pi / 2, 0.0, 0.3, 0.0]
        pub.publish(cmd)
        probe.spin_until(lambda: states[-1].position[0] < 0.3, 5, "the move toward -1.2")
        assert probe.call(Trigger, "/driver/disable").success
        # stopped: the measured J1 has settled (its last 10 samples, ~0.2 s, within 0.1 mrad)
        n_off = len(states)

        def settled() -> bool:
            last = [s.position[0] for s in states[-10:]]
            return len(states) >= n_off + 10 and max(last) - min(last) < 1e-4

        probe.spin_until(settled, 10, "the arm at rest")
        stopped = states[-1].position[0]
        assert -1.1 < stopped < 0.3
        assert probe.call(Trigger, "/driver/enable").success
        probe.spin_for(1.0)
        assert (
            abs(states[-1].position[0] - stopped) < 0.01
        )  # (the servo settling onto the held set-point; the old code moved on by 0.45 rad)
    finally:
        procs.stop_all()
        srv.close()


def test_full_speed_moves_stay_under_the_controllers_speed_check_when_it_answers_late(ros):
    """A controller that takes up some set-points late (here every 4th, 15 ms) sees the next one
    come sooner than the driver's own cycle says; the driver's steps must still be slow enough
    by the controller's clock, or it stops the arm with speed-limit-over."""
    _, procs, probe = ros
    ctrl = Controller()
    srv = Server(ctrl, crc=True, faults=Faults(late_every=4, late_s=0.015), baud=115200)
    path = srv.start_pty()
    try:
        procs.start("driver", "vs6577_driver.nodes.driver", mode="serial", port=path, baud=115200, start_enabled=True)
        pub = probe.node.create_publisher(JointState, "joint_command", STREAM_QOS)
        states = probe.collect(JointState, "joint_states")
        probe.spin_until(lambda: len(states) > 5 and pub.get_subscription_count() > 0, 20, "the serial driver")
        cmd = JointState()
        cmd.name = NAMES
        # J1 and J5 back and forth over 2 rad: each move runs at velocity_scale (0.9) of their limits
        for target in (1.2, -1.2, 1.2):
            cmd.position = [target, 0.0, math.pi / 2, 0.0, target, 0.0]
            end = time.monotonic() + 1.6
            while time.monotonic() < end:
                pub.publish(cmd)
                probe.spin_for(0.05)
        probe.spin_until(lambda: abs(states[-1].position[0] - 1.2) < 1e-3, 10, "J1 at 1.2 rad")
        faults = {k: v for k, v in ctrl.counts.items() if k.startswith("error_")}
        assert faults == {}, faults  # ERR_SPEED_LIMIT would be error_84201482
        assert srv.requests > 200 and procs.alive("driver")
    finally:
        procs.stop_all()
        srv.close()


@pytest.mark.parametrize("bad", ["/dev/does-not-exist", "socket://127.0.0.1:1"])
def test_serial_driver_reports_an_unreachable_controller_and_keeps_running(ros, bad):
    _, procs, probe = ros
    procs.start("driver", "vs6577_driver.nodes.driver", mode="serial", port=bad, reconnect_s=0.2)
    diags = probe.collect(DiagnosticArray, "diagnostics", 50)
    probe.spin_until(
        lambda: any(st.level == DiagnosticStatus.ERROR and "b-CAP link" in st.message for st in _diag(diags)),
        15,
        "the error",
    )
    assert procs.alive("driver")


def test_a_serial_worker_that_ends_is_reported_and_replaced(ros_domain):
    """The driver's own check: if the b-CAP worker thread ever ends while the driver runs, say so and start another.

    No real fault reaches that path any more (the worker catches every exception, see above),
    so the thread is ended from outside, in a driver in this process on a real TCP link.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from vs6577_driver.nodes.driver import Driver

    srv = Server(Controller(), crc=False, faults=Faults())
    port = srv.start_tcp("127.0.0.1", 0)
    rclpy.init(
        args=[
            "driver",
            "--ros-args",
            "-p",
            "mode:=serial",
            "-p",
            f"port:=socket://127.0.0.1:{port}",
            "-p",
            "start_enabled:=true",
        ]
    )
    node = Driver()
    ex = SingleThreadedExecutor()
    ex.add_node(node)

    def spin_until(cond, timeout: float) -> bool:
        end = time.time() + timeout
        while not cond() and time.time() < end:
            ex.spin_once(timeout_sec=0.02)
        return cond()

    try:
        link = node.serial_link
        assert link is not None
        assert spin_until(lambda: link.connected, 10)
        first = link.thread
        errors = node.diag.errors
        link._stop.set()  # the worker leaves its loop and ends, as a crash would end it
        first.join(5)
        assert not first.is_alive()
        assert spin_until(lambda: link.thread is not first and link.connected, 10)
        assert node.diag.errors == errors + 1
        assert "worker thread died" in node.diag.values["last_error"]
    finally:
        node.on_shutdown()
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown()
        srv.close()
