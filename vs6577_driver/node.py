"""driver: runs the arm (mode sim: simulated servos) from joint_command and publishes joint_states.

Topics
  joint_command  sensor_msgs/JointState  (in) joint_1..joint_6 in any order, rad
  joint_states   sensor_msgs/JointState  (out) position + velocity at rate_hz, stamped
                                          with the servo cycle's time on this node's clock
  diagnostics    diagnostic_msgs/DiagnosticArray  state, refusals by reason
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

import sys
from collections import deque
from pathlib import Path

import yaml
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

import vs6577_kinematics as kin
from vs6577_driver.servo import ServoConfigError, ServoModel, ServoParams
from vs6577_kinematics.nodes.fk_publisher import joints_by_name
from vs6577_kinematics.rosutil import JOINT_NAMES, STREAM_QOS, Diagnostics, Param, ParameterError, declare, run_node

PARAMS = (
    Param("mode", "sim", "sim: simulated servos; serial: a controller over b-CAP (port)", choices=("sim", "serial")),
    Param("port", "/dev/ttyUSB0", "serial mode: device path or pyserial URL (socket://host:5007 = b-CAP over TCP)"),
    Param("baud", 38400, "serial mode: baud rate", 1200, 921600),
    Param("parity", "N", "serial mode: parity", choices=("N", "E", "O")),
    Param("stopbits", 1, "serial mode: stop bits", 1, 2),
    Param("link_timeout_s", 0.5, "serial mode: reply time-out per attempt (s)", 0.01, 10.0),
    Param("retries", 3, "serial mode: attempts per call on a serial link", 1, 7),
    Param("stream_hz", 0.0, "serial mode: slvMove rate; 0 = what the link sustains (baud / 2260)", 0.0, 125.0),
    Param("velocity_scale", 0.9, "serial mode: fraction of the joint speed limits the set-points may use", 0.05, 1.0),
    Param("reconnect_s", 1.0, "serial mode: wait before reconnecting after a lost link or a controller error", 0.05, 60.0),
    Param("rate_hz", 1024.0, "servo cycle and joint_states rate (Hz)", 10.0, 4000.0),
    Param("start_enabled", False, "accept commands from the start (else call the enable service)"),
    Param("watchdog_s", 0.5, "hold position when no command arrived for this long (s)", 0.01, 60.0),
    Param(
        "command_delay_s",
        0.0,
        "0: use each command as soon as it arrives; > 0: apply it at its header stamp + this delay "
        "(a jitter buffer: transport delays below it do not change the motion)",
        0.0,
        1.0,
    ),
    Param("initial_joints", list(kin.VS6577.home), "where the simulated arm starts (rad)"),
    Param("servo_config", "", "YAML file with servo parameters (keys of ServoParams); '' = the parameters below"),
    Param("natural_hz", 4.0, "servo position-loop bandwidth (Hz)", 0.1, 200.0),
    Param("damping", 1.0, "servo damping ratio", 0.1, 10.0),
    Param("dead_time_s", 0.0, "command dead time (s)", 0.0, 1.0),
    Param("backlash_rad", 0.0, "gear backlash (rad)", 0.0, 0.1),
    Param("encoder_counts", 0, "encoder counts per joint revolution (0 = no quantisation)", 0, 2**31 - 1),
    Param("noise_rad", 0.0, "std of measurement noise (rad)", 0.0, 0.1),
    Param("seed", 0, "noise seed", 0, 2**31 - 1),
)

SERVO_KEYS = ("natural_hz", "damping", "dead_time_s", "backlash_rad", "encoder_counts", "noise_rad", "seed")


def servo_params_from(cfg: dict) -> ServoParams:
    if cfg.get("servo_config"):
        path = Path(cfg["servo_config"])
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except OSError as exc:
            raise ParameterError(f"servo_config {path}: {exc.strerror}") from None
        data = data.get("servo", data)
        return ServoParams.from_dict(data)
    return ServoParams(**{k: cfg[k] for k in SERVO_KEYS})


class Driver(Node):
    def __init__(self) -> None:
        super().__init__("driver")
        self.cfg = declare(self, PARAMS)
        q0 = [float(v) for v in self.cfg["initial_joints"]]
        if len(q0) != 6 or not kin.VS6577.within_limits(q0):
            raise ParameterError(f"initial_joints must be 6 joint angles (rad) within the joint limits, got {q0}")
        try:
            self.servo = ServoModel(servo_params_from(self.cfg), 1.0 / self.cfg["rate_hz"], q0)
        except ServoConfigError as exc:
            raise ParameterError(str(exc)) from None
        self.lower, self.upper = kin.VS6577.lower, kin.VS6577.upper
        self.diag = Diagnostics(self, "driver")
        self.enabled = bool(self.cfg["start_enabled"])
        self.estopped = False
        self.command = self.servo.target
        self.last_command_ns: int | None = None
        self.watchdog_tripped = False
        self.delay_ns = round(self.cfg["command_delay_s"] * 1e9)
        self.queue: deque[tuple[int, list[float]]] = deque()  # (apply at, command), for command_delay_s > 0
        self.pub = self.create_publisher(JointState, "joint_states", STREAM_QOS)
        self.create_subscription(JointState, "joint_command", self._on_command, STREAM_QOS)
        self.create_service(Trigger, "~/enable", self._srv_enable)
        self.create_service(Trigger, "~/disable", self._srv_disable)
        self.create_service(Trigger, "~/stop", self._srv_stop)
        self.period_ns = round(1e9 / self.cfg["rate_hz"])
        self.t0_ns = self.get_clock().now().nanoseconds
        self.cycles = 0
        self.msg = JointState()
        self.msg.name = list(JOINT_NAMES)
        self.mode = self.cfg["mode"]
        self.serial_link: SerialLink | None = None
        if self.mode == "sim":
            self.timer = self.create_timer(min(0.001, 1.0 / self.cfg["rate_hz"]), self._tick)
        else:
            self.serial_link = SerialLink(self)
            self.create_timer(0.05, self._serial_watchdog)
        self._update_diag()
        how = f"sim at {self.cfg['rate_hz']:g} Hz" if self.mode == "sim" else f"serial on {self.cfg['port']} at {self.serial_link.rate_hz:.1f} Hz"  # type: ignore[union-attr]
        self.get_logger().info(f"mode {how}; {'enabled' if self.enabled else 'disabled: call the enable service'}")

    # -- commands -----------------------------------------------------------
    def _on_command(self, msg: JointState) -> None:
        q, why = joints_by_name(msg)
        if q is None:
            self.diag.refuse("malformed", why)
            return
        for j, v in enumerate(q):
            if not (self.lower[j] - 1e-9 <= v <= self.upper[j] + 1e-9):
                lo, hi = kin.VS6577.lower[j], kin.VS6577.upper[j]
                self.diag.refuse("limits", f"joint_{j + 1} = {v:.4f} rad outside [{lo:.4f}, {hi:.4f}]")
                return
        if not self.enabled:
            self.diag.refuse("disabled", "command while disabled (call the enable service)")
            return
        q = [min(max(v, lo), hi) for v, lo, hi in zip(q, self.lower, self.upper)]
        if self.delay_ns:
            self.queue.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec + self.delay_ns, q))
        else:
            self.command = q
        self.servo.release()
        self.last_command_ns = self.get_clock().now().nanoseconds
        if self.watchdog_tripped:
            self.watchdog_tripped = False
            self.get_logger().info("commands resumed")
            self._update_diag()

    # -- services -------------------------------------------------------------
    def _srv_enable(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        # Hold the present position until the first new command: never resume toward one
        # given before the disable (or queued by command_delay_s).
        self.queue.clear()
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
        self.queue.clear()
        self.servo.brake()
        res.success, res.message = True, "disabled: braking to a stop, then holding"
        self._update_diag()
        return res

    def _srv_stop(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        if self.serial_link is not None:
            self.serial_link.estop = True
        self.servo.halt()
        self.queue.clear()
        self.enabled = False
        self.estopped = True
        self.diag.error("e-stop: halted; call enable to resume")
        res.success, res.message = True, "stopped"
        self._update_diag()
        return res

    # -- servo cycle ------------------------------------------------------------
    def _tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        due = (now - self.t0_ns) // self.period_ns
        if due - self.cycles > 2048:  # far behind (suspended process): resynchronise, do not fast-forward
            self.diag.refuse("overrun", f"{due - self.cycles} servo cycles late; skipped")
            self.cycles = due - 1
        self._check_watchdog(now)
        msg = self.msg
        queue = self.queue
        while self.cycles < due:
            self.cycles += 1
            stamp = self.t0_ns + self.cycles * self.period_ns
            while queue and queue[0][0] <= stamp:
                self.command = queue.popleft()[1]
            self.servo.step(self.command if self.enabled else self.servo.target)
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            msg.position = self.servo.measured()
            msg.velocity = self.servo.vel[:]
            self.pub.publish(msg)

    def _serial_watchdog(self) -> None:
        self._check_watchdog(self.get_clock().now().nanoseconds)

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
            self.diag.refuse("watchdog", f"no command for {self.cfg['watchdog_s']:g} s: holding the last commanded position")
            self._update_diag()

    def on_shutdown(self) -> None:
        if self.serial_link is not None:
            self.serial_link.close()

    def _update_diag(self) -> None:
        v = self.diag.values
        v["mode"] = self.mode
        v["enabled"] = str(self.enabled)
        v["estop"] = str(self.estopped)
        v["watchdog_tripped"] = str(self.watchdog_tripped)


def main(argv: list[str] | None = None) -> int:
    return run_node(Driver, argv)



class SerialLink:
    """The serial-mode worker: a thread that owns the b-CAP link and streams set-points.

    The executor thread only hands it commands (Driver.command, enabled, estop); the
    thread limits each set-point (StepLimiter), sends slvMove, publishes the joints the
    controller reports, and on a lost link or a controller error reports it, holds (sends
    nothing), reconnects and re-seeds from the measured joints so nothing jumps.
    """

    def __init__(self, node: Driver) -> None:
        import threading

        from vs6577_driver.bcap_arm import link_rate_hz

        self.node = node
        cfg = node.cfg
        link = link_rate_hz(cfg["baud"]) if not str(cfg["port"]).startswith("socket://") else 125.0
        self.rate_hz = min(link, cfg["stream_hz"]) if cfg["stream_hz"] > 0 else link
        self.estop = False
        self.connected = False
        self.reconnects = 0
        self.q: list[float] | None = None  # the newest set-point sent (rad)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="bcap-link", daemon=True)
        self.thread.start()

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=10.0)

    def _run(self) -> None:
        import time as _time

        import serial

        from vs6577_driver.bcap_arm import BcapArm, StepLimiter
        from vs6577_driver.bcap_client import BcapClient
        from vs6577_driver.bcap_codec import BcapError

        n, cfg = self.node, self.node.cfg
        period = 1.0 / self.rate_hz
        msg = JointState()
        msg.name = list(JOINT_NAMES)
        while not self._stop.is_set():
            arm = None
            if n.estopped:  # after an e-stop nothing reconnects (or clears errors) until enable
                self._stop.wait(0.1)
                continue
            try:
                client = BcapClient.connect(cfg["port"], cfg["baud"], cfg["parity"], cfg["stopbits"], cfg["link_timeout_s"], cfg["retries"])
                arm = BcapArm(client)
                q = arm.start()
                limiter = StepLimiter(q, velocity_scale=cfg["velocity_scale"])
                # hold where the arm is until the next command: never jump to a stale one
                n.command = q[:]
                n.servo.reset(q)
                self.connected = True
                n.diag.clear_error()
                n.diag.values["link"] = f"connected ({self.reconnects} reconnects)"
                n.get_logger().info(f"b-CAP session open on {cfg['port']}; streaming at {self.rate_hz:.1f} Hz")
                last = _time.monotonic()
                while not self._stop.is_set():
                    if self.estop:
                        self.estop = False
                        arm.stop()
                        n.diag.values["link"] = "e-stopped: closed until enable"
                        break
                    now = _time.monotonic()
                    dt = max(now - last, 1e-3)
                    last = now
                    if n.delay_ns:  # command_delay_s: apply each queued command at its stamp + delay
                        t_ns = n.get_clock().now().nanoseconds
                        while n.queue and n.queue[0][0] <= t_ns:
                            n.command = n.queue.popleft()[1]
                    target = n.command if n.enabled else limiter.q
                    self.q = limiter.step(target, dt)
                    q_meas = arm.move(self.q)
                    msg.header.stamp = n.get_clock().now().to_msg()
                    msg.position = q_meas
                    msg.velocity = limiter.v[:]
                    n.pub.publish(msg)
                    _time.sleep(max(0.0, period - (_time.monotonic() - now)))
            except (BcapError, serial.SerialException, OSError) as exc:
                self.connected = False
                self.reconnects += 1
                n.diag.error(f"b-CAP link: {exc}; holding, reconnecting in {cfg['reconnect_s']:g} s")
                n.diag.values["link"] = "lost"
                if arm is not None:
                    arm.close()
                    arm.c.close()
                self._stop.wait(cfg["reconnect_s"])
                continue
            arm.close()
            arm.c.close()


if __name__ == "__main__":
    sys.exit(main())
