"""driver: runs the arm (mode sim: simulated servos) from joint_command and publishes joint_states.

Topics
  joint_command  sensor_msgs/JointState  (in) joint_1..joint_6 in any order, rad
  joint_trajectory  trajectory_msgs/JointTrajectory  (in) waypoints with time_from_start, checked
                 whole against the limits, followed from the present set-point (vs6577_driver/
                 joint_trajectory.py); a joint_command or a new trajectory takes over
  joint_states   sensor_msgs/JointState  (out) position + velocity at rate_hz, stamped
                                          with the servo cycle's time on this node's clock
  diagnostics    diagnostic_msgs/DiagnosticArray  state, refusals by reason
  driver_status  std_msgs/String (latched, JSON)  whether it accepts commands, its cycle, refusals,
                                          watchdog trips, and each accepted command's lateness
                                          (arrival - stamp): once a second and on every change
Services (std_srvs/Trigger, private: /driver/enable ...)
  enable   accept commands (holds first: the set-point is the present position)
  disable  ignore commands and hold position
  stop     e-stop: velocity to zero at once, disabled until enable
Safety: a command with unknown or missing joints, NaN or outside the joint limits
is refused; motion never exceeds the velocity and acceleration limits, so a command
that jumps is approached smoothly; with no command for watchdog_s the arm holds.
Starts disabled unless start_enabled is true.
"""

from __future__ import annotations

import bisect
import json
import sys
import threading
from array import array
from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

import vs6577_kinematics as kin
from vs6577_driver.joint_trajectory import Plan, TrajectoryError, plan
from vs6577_driver.nodes.serial_link import SerialLink
from vs6577_driver.servo import SERVO_KEYS, ServoConfigError, ServoModel, ServoParams, load_servo_file
from vs6577_eval.bag import cdr
from vs6577_eval.topics import DRIVER_STATUS, JOINT_COMMAND, JOINT_STATES, JOINT_TRAJECTORY
from vs6577_kinematics.model import JOINT_NAMES, RobotModel
from vs6577_kinematics.nodes.rosutil import (
    ROBOT_MODEL,
    STATUS_QOS,
    STREAM_QOS,
    Diagnostics,
    JointStream,
    NodeClock,
    Param,
    ParameterError,
    declare,
    qos_profile,
    robot_model,
    run_node,
)

PARAMS = (
    Param("mode", "sim", "sim: simulated servos; serial: a controller over b-CAP (port)", choices=("sim", "serial")),
    Param("port", "/dev/ttyUSB0", "serial mode: device path or pyserial URL (socket://host:5007 = b-CAP over TCP)"),
    Param("baud", 38400, "serial mode: baud rate", 1200, 921600),
    Param("parity", "N", "serial mode: parity", choices=("N", "E", "O")),
    Param("stopbits", 1, "serial mode: stop bits", 1, 2),
    Param(
        "link_timeout_s",
        0.0,
        "serial mode: reply time-out per attempt (s); 0 = twice the slvMove round trip at this baud + 20 ms, "
        "so a lost reply is retried well inside the controller's 0.25 s buffer underrun",
        0.0,
        10.0,
    ),
    Param("retries", 3, "serial mode: attempts per call on a serial link", 1, 7),
    Param("stream_hz", 0.0, "serial mode: slvMove rate; 0 = what the link sustains (baud / 2260)", 0.0, 125.0),
    Param("velocity_scale", 0.9, "serial mode: fraction of the joint speed limits the set-points may use", 0.05, 1.0),
    Param(
        "reconnect_s", 1.0, "serial mode: wait before reconnecting after a lost link or a controller error", 0.05, 60.0
    ),
    Param("rate_hz", 1024.0, "servo cycle and joint_states rate (Hz)", 10.0, 4000.0),
    Param("start_enabled", False, "accept commands from the start (else call the enable service)"),
    Param("watchdog_s", 0.5, "hold position when no command arrived for this long (s)", 0.01, 60.0, dynamic=True),
    Param(
        "command_horizon_s",
        1.0,
        "refuse a command stamped more than this far in the future (beyond command_delay_s): it would hold "
        "back every later command",
        0.001,
        60.0,
        dynamic=True,
    ),
    Param(
        "command_delay_s",
        0.0,
        "0: use each command as soon as it arrives; > 0: apply it at its header stamp + this delay "
        "(a jitter buffer: transport delays below it do not change the motion)",
        0.0,
        1.0,
    ),
    Param("initial_joints", list(kin.VS6577.home), "where the simulated arm starts (rad)"),
    ROBOT_MODEL,
    Param(
        "servo_config",
        "",
        "YAML file with servo parameters (keys of ServoParams, one value or six per joint, as `vs6577 identify` "
        "writes); '' = the parameters below",
    ),
    Param("natural_hz", 4.0, "servo position-loop bandwidth (Hz)", 0.1, 200.0),
    Param("damping", 1.0, "servo damping ratio", 0.1, 10.0),
    Param("dead_time_s", 0.0, "command dead time (s)", 0.0, 1.0),
    Param("backlash_rad", 0.0, "gear backlash (rad)", 0.0, 0.1),
    Param("encoder_counts", 0, "encoder counts per joint revolution (0 = no quantisation)", 0, 2**31 - 1),
    Param("noise_rad", 0.0, "std of measurement noise (rad)", 0.0, 0.1),
    Param("seed", 0, "noise seed", 0, 2**31 - 1),
)


def servo_params_from(cfg: dict[str, Any], model: RobotModel) -> ServoParams:
    """The servo from servo_config (a servo YAML) or, when that is '', from the parameters."""
    try:
        if cfg["servo_config"]:
            return load_servo_file(cfg["servo_config"], model)
        return ServoParams(
            **{k: cfg[k] for k in SERVO_KEYS}, velocity_limit=model.velocity, acceleration_limit=model.acceleration
        )
    except ServoConfigError as exc:
        raise ParameterError(f"servo_config {exc}" if cfg["servo_config"] else str(exc)) from None


class Driver(Node):
    def __init__(self) -> None:
        super().__init__("driver")
        self.cfg = declare(self, PARAMS)
        self.clock_ns = NodeClock(self)
        self.model = robot_model(self.cfg)
        q0 = [float(v) for v in self.cfg["initial_joints"]]
        if len(q0) != 6 or not self.model.within_limits(q0):
            raise ParameterError(f"initial_joints must be 6 joint angles (rad) within the joint limits, got {q0}")
        try:
            params = servo_params_from(self.cfg, self.model)
            self.servo = ServoModel(params, 1.0 / self.cfg["rate_hz"], q0, self.model.lower, self.model.upper)
        except ServoConfigError as exc:
            raise ParameterError(str(exc)) from None
        self.lower, self.upper = self.model.lower, self.model.upper
        self.diag = Diagnostics(self, "driver")
        self.enabled = bool(self.cfg["start_enabled"])
        self.estopped = False
        self.command = self.servo.target
        self.last_command_ns: int | None = None
        self.watchdog_tripped = False
        self.watchdog_trips_ns: list[int] = []
        self.delay_ns = round(self.cfg["command_delay_s"] * 1e9)
        # (apply at, command) sorted by apply time, for command_delay_s > 0. The serial worker
        # thread takes from it while executor callbacks add and clear: `lock` guards it and `command`.
        self.queue: list[tuple[int, list[float]]] = []
        self.follow: Plan | None = None  # a joint trajectory being followed (replaces streamed commands)
        self.lock = threading.Lock()
        # stamps and lateness (arrival - stamp, ns) of the commands accepted since the last status
        self._late_stamps = array("q")
        self._late_ns = array("q")
        self.accepted = 0
        self.trajectories = 0
        self.published_any = False
        self.pub = self.create_publisher(JointState, JOINT_STATES, STREAM_QOS)
        self.status_pub = self.create_publisher(String, DRIVER_STATUS, STATUS_QOS)
        # raw in and out: commands read and joint states written straight as CDR bytes
        self.create_subscription(JointState, JOINT_COMMAND, self._on_command, STREAM_QOS, raw=True)
        self.read_command = JointStream()
        self.writer = cdr.JointStateWriter(JOINT_NAMES, velocities=True)
        self.create_subscription(JointTrajectory, JOINT_TRAJECTORY, self._on_trajectory, qos_profile("trajectory"))
        self.create_service(Trigger, "~/enable", self._srv_enable)
        self.create_service(Trigger, "~/disable", self._srv_disable)
        self.create_service(Trigger, "~/stop", self._srv_stop)
        self.period_ns = round(1e9 / self.cfg["rate_hz"])
        self.t0_ns = self.get_clock().now().nanoseconds
        self.cycles = 0
        self.mode = self.cfg["mode"]
        self.serial_link: SerialLink | None = None
        self.timer: Any = None
        if self.mode == "sim":
            self.cycle_hz = float(self.cfg["rate_hz"])
            self.timer = self.create_timer(min(0.001, 1.0 / self.cfg["rate_hz"]), self._tick)
        else:
            self.serial_link = SerialLink(self)
            self.cycle_hz = self.serial_link.rate_hz
            self.create_timer(0.05, self._serial_watchdog)
        self.create_timer(1.0, self.publish_status)
        self._update_diag()  # publishes the first status too
        how = (
            f"sim at {self.cfg['rate_hz']:g} Hz"
            if self.mode == "sim"
            else f"serial on {self.cfg['port']} at {self.cycle_hz:.1f} Hz"
        )
        self.get_logger().info(f"mode {how}; {'enabled' if self.enabled else 'disabled: call the enable service'}")

    # -- commands -----------------------------------------------------------
    def _on_command(self, raw: bytes) -> None:
        now = self.clock_ns()
        try:
            stamp, q, why = self.read_command(raw)
        except cdr.CdrError as exc:
            q, why = None, f"unreadable joint_command: {exc}"
        if q is None:
            self.diag.refuse("malformed", why)
            return
        for j, v in enumerate(q):
            if not (self.lower[j] - 1e-9 <= v <= self.upper[j] + 1e-9):
                lo, hi = self.lower[j], self.upper[j]
                self.diag.refuse("limits", f"{JOINT_NAMES[j]} = {v:.4f} rad outside [{lo:.4f}, {hi:.4f}]")
                return
        if not self.enabled:
            self.diag.refuse("disabled", "command while disabled (call the enable service)")
            return
        ahead = stamp - now
        if ahead > self.cfg["command_horizon_s"] * 1e9:
            self.diag.refuse(
                "future",
                f"command stamped {ahead / 1e9:.3f} s ahead of this node's clock (command_horizon_s "
                f"{self.cfg['command_horizon_s']:g})",
            )
            return
        q = [min(max(v, lo), hi) for v, lo, hi in zip(q, self.lower, self.upper)]
        with self.lock:
            self.follow = None  # a streamed command takes over from a trajectory
            if self.delay_ns:
                item = (stamp + self.delay_ns, q)
                if self.queue and item[0] < self.queue[-1][0]:
                    bisect.insort(self.queue, item, key=lambda x: x[0])  # out of order: keep apply-time order
                else:
                    self.queue.append(item)
            else:
                self.command = q
        self.servo.release()
        self.accepted += 1
        self._late_stamps.append(stamp)
        self._late_ns.append(now - stamp)
        # buffered commands are still to come: the stream has stopped only when the newest is due
        self.last_command_ns = max(now, stamp + self.delay_ns) if self.delay_ns else now
        if self.watchdog_tripped:
            self.watchdog_tripped = False
            self.get_logger().info("commands resumed")
            self._update_diag()
        if self.timer is not None:
            # The cycles due go out now, in the same burst of callbacks as the command, and the
            # timer starts its period again: while commands stream at least as fast as it, it
            # never fires. A timer event costs this process a wake-up of its own (~5 % of a core
            # at 1 kHz in rclpy's EventsExecutor), more than the cycle it runs.
            self._tick()
            self.timer.reset()

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        now = self.get_clock().now().nanoseconds
        if not self.enabled:
            self.diag.refuse("disabled", "trajectory while disabled (call the enable service)")
            return
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        start = stamp if stamp > now else now  # a stamp of 0 (or past): start now
        points = [
            (p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec, list(p.positions), list(p.velocities))
            for p in msg.points
        ]
        with self.lock:
            here = self.follow.sample(now) if self.follow is not None else list(self.command)
            try:
                follow = plan(list(msg.joint_names), points, here, start, self.model)
            except TrajectoryError as exc:
                self.diag.refuse("trajectory", f"trajectory refused, nothing moves: {exc}")
                return
            self.queue.clear()
            self.follow = follow
            self.command = here
        self.servo.release()
        self.trajectories += 1
        self.last_command_ns = follow.end_ns  # the watchdog counts from the trajectory's end
        self.get_logger().info(
            f"following a trajectory of {len(points)} points over {(follow.end_ns - start) / 1e9:.3f} s"
        )

    def take_due(self, t_ns: int) -> None:
        """The set-point due at t_ns: the trajectory's sample, or the newest queued command due by then."""
        follow = self.follow
        if follow is not None:
            with self.lock:
                self.command = follow.sample(t_ns)
                if t_ns >= follow.end_ns and self.follow is follow:
                    self.follow = None
            return
        queue = self.queue
        if queue and queue[0][0] <= t_ns:
            with self.lock:
                k = 0
                while k < len(queue) and queue[k][0] <= t_ns:
                    k += 1
                if k:
                    self.command = queue[k - 1][1]
                    del queue[:k]

    # -- services -------------------------------------------------------------
    def _srv_enable(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        # Hold the present position until the first new command: never resume toward one
        # given before the disable (or queued by command_delay_s).
        with self.lock:
            self.queue.clear()
            self.follow = None
            if self.serial_link is not None and self.serial_link.q is not None:
                self.command = self.serial_link.q[:]
        if not self.enabled:
            self.servo.brake()  # come to rest (if still moving) and hold there until the first command
        self.enabled = True
        self.estopped = False
        self.last_command_ns = None
        self.diag.clear_error()
        res.success, res.message = True, "enabled"
        self._update_diag()
        return res

    def _srv_disable(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self.enabled = False
        with self.lock:
            self.queue.clear()
            self.follow = None
        self.servo.brake()
        res.success, res.message = True, "disabled: braking to a stop, then holding"
        self._update_diag()
        return res

    def _srv_stop(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        if self.serial_link is not None:
            self.serial_link.estop = True
        self.servo.halt()
        with self.lock:
            self.queue.clear()
            self.follow = None
        self.enabled = False
        self.estopped = True
        self.diag.error("e-stop: halted; call enable to resume")
        res.success, res.message = True, "stopped"
        self._update_diag()
        return res

    # -- servo cycle ------------------------------------------------------------
    def _tick(self) -> None:
        now = self.clock_ns()
        due = (now - self.t0_ns) // self.period_ns
        if due - self.cycles > 2048:  # far behind (suspended process): resynchronise, do not fast-forward
            self.diag.refuse("overrun", f"{due - self.cycles} servo cycles late; skipped")
            self.cycles = due - 1
        self._check_watchdog(now)
        pack = self.writer.pack
        while self.cycles < due:
            self.cycles += 1
            stamp = self.t0_ns + self.cycles * self.period_ns
            if self.delay_ns or self.follow is not None:
                self.take_due(stamp)
            self.servo.step(self.command if self.enabled else self.servo.target)
            self.pub.publish(pack(stamp, self.servo.measured(), self.servo.vel))
            self.published_any = True

    def _serial_watchdog(self) -> None:
        self._check_watchdog(self.get_clock().now().nanoseconds)
        link = self.serial_link
        if link is not None and not link.thread.is_alive() and not link.closing:
            # the worker must never die; if it did, say so, hold (nothing is sent) and start a new one
            self.diag.error(f"b-CAP worker thread died ({link.crash or 'no reason'}); holding, restarting it")
            link.start()
            self._update_diag()

    def _check_watchdog(self, now: int) -> None:
        """Report once when commands stop for watchdog_s.

        The set-point stays the last command: the arm settles there and holds.
        (Resetting it to the present position while moving would overshoot.)
        """
        if (
            self.enabled
            and self.last_command_ns is not None
            and not self.watchdog_tripped
            and now - self.last_command_ns > self.cfg["watchdog_s"] * 1e9
        ):
            self.watchdog_tripped = True
            self.watchdog_trips_ns.append(now)
            self.diag.refuse(
                "watchdog", f"no command for {self.cfg['watchdog_s']:g} s: holding the last commanded position"
            )
            self._update_diag()

    @property
    def accepting(self) -> bool:
        link_ok = self.serial_link is None or self.serial_link.connected
        return self.enabled and not self.estopped and link_ok

    def publish_status(self) -> None:
        """driver_status: the state a run's validity depends on, and the lateness of new commands."""
        stamps, late = self._late_stamps, self._late_ns
        self._late_stamps, self._late_ns = array("q"), array("q")
        s0 = stamps[0] if stamps else 0
        status = {
            "stamp_ns": self.get_clock().now().nanoseconds,
            "mode": self.mode,
            "accepting": self.accepting,
            "enabled": self.enabled,
            "estop": self.estopped,
            "publishing": self.published_any if self.serial_link is None else self.serial_link.connected,
            "cycle_hz": self.cycle_hz,
            "regular_stamps": self.mode == "sim",
            "command_delay_s": self.cfg["command_delay_s"],
            "command_horizon_s": self.cfg["command_horizon_s"],
            "accepted": self.accepted,
            "refused": {k: v for k, v in self.diag.counts.items() if k not in ("watchdog", "overrun")},
            "watchdog_trips_ns": self.watchdog_trips_ns[-100:],
            # microseconds keep the JSON small: ~1024 pairs a second at the experiment's rate
            "lateness": {
                "stamp0_ns": s0,
                "stamps_us": [(t - s0) // 1000 for t in stamps],
                "late_us": [v // 1000 for v in late],
            },
        }
        self.status_pub.publish(String(data=json.dumps(status, separators=(",", ":"))))

    def on_shutdown(self) -> None:
        if self.serial_link is not None:
            self.serial_link.close()
        self.publish_status()

    def _update_diag(self) -> None:
        v = self.diag.values
        v["mode"] = self.mode
        v["enabled"] = str(self.enabled)
        v["estop"] = str(self.estopped)
        v["watchdog_tripped"] = str(self.watchdog_tripped)
        if hasattr(self, "status_pub"):
            self.publish_status()  # a change of state goes out at once, not at the next second


NODE = Driver  # the class `experiment_nodes` hosts beside the others (nodes/together.py)


def main(argv: list[str] | None = None) -> int:
    return run_node(Driver, argv)


if __name__ == "__main__":
    sys.exit(main())
