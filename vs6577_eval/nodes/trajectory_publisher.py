"""trajectory_publisher: publishes the reference pose (the paper's experiment or a path file) at its rate.

Topics
  reference_pose      geometry_msgs/PoseStamped   one message per sample (1024 Hz default),
                                                  stamped t0 + i / rate_hz on this node's clock
  trajectory_phase    std_msgs/String (latched)   each phase's name as it starts (the path's segments), then "done"
  trajectory_windows  std_msgs/String (latched)   JSON: each phase's [start, end] stamp (ns), rate, profile
  driver_status       std_msgs/String (in)        with wait_for_driver, the trajectory starts only when
                                                  the driver accepts commands and publishes joint_states
Services
  ~/start             std_srvs/Trigger            start the trajectory (when autostart is false)
Parameters: see PARAMS below (`--ros-args -p name:=value` or a --params-file).
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import String
from std_srvs.srv import Trigger

import vs6577_kinematics as kin
from vs6577_common import cdr
from vs6577_common.driver_status import DriverStatus, StatusError
from vs6577_common.nodes.base import VsNode
from vs6577_common.nodes.clock import NodeClock
from vs6577_common.nodes.qos import LATCHED_QOS, STREAM_QOS
from vs6577_common.nodes.runtime import run_node
from vs6577_common.params import Param, ParameterError
from vs6577_common.topics import DRIVER_STATUS, REFERENCE_POSE, TRAJECTORY_PHASE, TRAJECTORY_WINDOWS
from vs6577_kinematics.nodes.arm import ROBOT_MODEL, robot_model

from .. import reference
from ..paths import PathError, Trajectory


class TrajectoryPublisher(VsNode):
    NAME = "trajectory_publisher"
    PARAMS = (
        Param(
            "path",
            "",
            "a path file (config/paths/*.yaml: named segments, each a phase); empty: the paper's experiment, "
            "timed by profile",
        ),
        Param("path_profile", "", "with a path file: one of its named profiles (its durations); empty: its own"),
        Param(
            "profile", "short", "timing profile of the paper's experiment", choices=tuple(sorted(reference.PROFILES))
        ),
        Param("rate_hz", 1024.0, "sampling rate of the reference (Hz)", 1.0, 10000.0),
        Param("transition_s", 0.0, "transition duration (s); 0 keeps the profile's", 0.0, 3600.0),
        Param("circle_s", 0.0, "circle duration (s); 0 keeps the profile's", 0.0, 3600.0),
        Param("return_s", 0.0, "return duration (s); 0 keeps the profile's", 0.0, 3600.0),
        Param("radius_m", 0.05, "circle radius (m)", 0.001, 0.5),
        Param("step", False, "paper-style step reference in the point-to-point phases"),
        Param("circle_law", "trapezoid", "time law on the circle", choices=("trapezoid", "quintic", "constant")),
        Param("frame_id", "base_link", "frame of the reference poses", dynamic=True),
        Param(
            "autostart", True, "start by itself once wait_for_subscribers have matched (else call the start service)"
        ),
        Param("wait_for_subscribers", 1, "subscribers reference_pose must have before an autostart", 0, 100),
        Param(
            "start_delay_s", 0.5, "pause after the subscribers matched, so discovery settles before sample 0", 0.0, 60.0
        ),
        Param(
            "lead_s",
            0.0,
            "publish each sample this long before its stamp (look-ahead streaming): with the driver's "
            "command_delay_s, scheduling delays shorter than lead_s + command_delay_s change nothing",
            0.0,
            2.0,
        ),
        Param("exit_when_done", False, "shut the node down after the last sample"),
        Param(
            "wait_for_driver",
            True,
            "start only once the driver reports on driver_status that it accepts commands and publishes joint_states "
            "(false: for a driver that has no driver_status)",
        ),
        ROBOT_MODEL,
    )

    def __init__(self) -> None:
        super().__init__()
        self.clock_ns = NodeClock(self)
        model = robot_model(self.cfg)
        self.traj = self._reference(model)
        quat = kin.matrix_to_quaternion(self.traj.poses)
        # (px, py, pz, qx, qy, qz, qw) per sample as floats, as the CDR writer takes them
        self._pose = np.hstack([self.traj.positions, quat]).tolist()
        self.writer = cdr.PoseStampedWriter(self.cfg["frame_id"])
        self._period_ns = 1e9 / self.traj.rate_hz
        self._lead_ns = round(self.cfg["lead_s"] * 1e9)
        self.pub = self.create_publisher(PoseStamped, REFERENCE_POSE, STREAM_QOS)
        self.phase_pub = self.create_publisher(String, TRAJECTORY_PHASE, LATCHED_QOS)
        self.windows_pub = self.create_publisher(String, TRAJECTORY_WINDOWS, LATCHED_QOS)
        self.create_service(Trigger, "~/start", self._on_start)
        self.driver_ready = False
        self.driver_state = "no driver_status received yet"
        self._waiting_logged = -1e9
        self.create_subscription(String, DRIVER_STATUS, self._on_driver_status, LATCHED_QOS)
        self.t0_ns: int | None = None
        self.next_index = 0
        self.phase = -1
        self.finished = False
        self._matched_at: int | None = None
        self.timer = self.create_timer(0.001, self._tick)
        self.get_logger().info(
            f"{self.traj.name}: {len(self.traj)} samples at {self.traj.rate_hz:g} Hz "
            f"over {self.traj.duration_s:.3f} s; "
            + (
                "waiting for the start service"
                if not self.cfg["autostart"]
                else f"autostart after {self.cfg['wait_for_subscribers']} subscriber(s)"
            )
        )

    def _reference(self, model: kin.RobotModel) -> Trajectory:
        c = self.cfg
        paper = {k: c[k] for k in ("transition_s", "circle_s", "return_s") if c[k] > 0.0}
        defaults = {p.name: p.default for p in self.PARAMS}
        paper |= {k: c[k] for k in ("radius_m", "circle_law", "profile") if c[k] != defaults[k]}
        try:
            if c["path"]:
                if paper:
                    raise ParameterError(
                        f"{sorted(paper)} set the paper's experiment; with path, the file holds the path and its "
                        "timing (path_profile picks one of its profiles)"
                    )
                return reference.load(c["path"], c["path_profile"] or None, c["step"], model, c["rate_hz"])
            if c["path_profile"]:
                raise ParameterError("path_profile names a profile of the path file; path is empty")
            paper.pop("profile", None)
            return reference.load(None, c["profile"], c["step"], model, c["rate_hz"], **paper)
        except (reference.ProfileError, PathError, kin.NoSolutionError) as exc:
            raise ParameterError(str(exc)) from None

    def _on_driver_status(self, msg: String) -> None:
        try:
            st = DriverStatus.from_json(msg.data)
        except StatusError as exc:
            self.driver_ready = False
            self.driver_state = f"unreadable driver_status: {exc}"
            return
        self.driver_ready = st.accepting and st.publishing
        self.driver_state = (
            "ready"
            if self.driver_ready
            else ("disabled: call its enable service" if not st.enabled else "not streaming joint_states")
        )

    def _driver_blocks(self) -> str | None:
        """Why the trajectory must not start yet, or None."""
        if self.cfg["wait_for_driver"] and not self.driver_ready:
            return f"the driver is not ready ({self.driver_state})"
        return None

    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.t0_ns is not None:
            response.success = False
            response.message = "already started"
            return response
        blocked = self._driver_blocks()
        if blocked:
            response.success = False
            response.message = f"not started: {blocked}; or set wait_for_driver false"
            return response
        self._begin()
        response.success = True
        response.message = f"started: {len(self.traj)} samples"
        return response

    def _begin(self) -> None:
        # Sample 0 goes out now, stamped lead_s + one period ahead, so every stamp is in the future of its publication.
        self.t0_ns = self.get_clock().now().nanoseconds + int(self._period_ns) + round(self.cfg["lead_s"] * 1e9)
        windows = {
            name: [self.t0_ns + round(a * 1e9), self.t0_ns + round(b * 1e9)]
            for name, (a, b) in self.traj.windows.items()
        }
        tr = self.traj
        self.windows_pub.publish(
            String(
                data=json.dumps(
                    {
                        "t0_ns": self.t0_ns,
                        "rate_hz": tr.rate_hz,
                        "lead_s": self.cfg["lead_s"],
                        "samples": len(self.traj),
                        "windows_ns": windows,
                        "profile": {"name": tr.name, "step": tr.step, "path": self.cfg["path"]},
                        "durations_s": tr.durations(),
                    }
                )
            )
        )

    def _tick(self) -> None:
        if self.done:
            return
        now = self.clock_ns()
        if self.t0_ns is None:
            if not self.cfg["autostart"]:
                return
            if self.pub.get_subscription_count() < self.cfg["wait_for_subscribers"]:
                return
            blocked = self._driver_blocks()
            if blocked:
                self._matched_at = None
                if time.monotonic() - self._waiting_logged > 5.0:  # say it, but not at 1 kHz
                    self._waiting_logged = time.monotonic()
                    self.get_logger().warning(f"waiting to start: {blocked}")
                return
            if self._matched_at is None:
                self._matched_at = now
            if now - self._matched_at < self.cfg["start_delay_s"] * 1e9:
                return
            self._begin()
            return
        due = min(len(self.traj), int((now + self._lead_ns - self.t0_ns) / self._period_ns) + 1)
        if due <= self.next_index:
            return
        if self.writer.frame_id != self.cfg["frame_id"]:  # frame_id is set at run time
            self.writer = cdr.PoseStampedWriter(self.cfg["frame_id"])
        pack = self.writer.pack
        phases = self.traj.phase
        while self.next_index < due:
            i = self.next_index
            if phases[i] != self.phase:
                self.phase = int(phases[i])
                self.phase_pub.publish(String(data=self.traj.phases[self.phase]))
            # written straight as CDR bytes: no Python message per sample
            self.pub.publish(pack(self.t0_ns + round(i * self._period_ns), self._pose[i]))
            self.next_index += 1
        if self.next_index >= len(self.traj):
            self.phase_pub.publish(String(data="done"))
            self.get_logger().info(f"trajectory done: {len(self.traj)} samples published")
            self.timer.cancel()
            self.finished = True
            self.done = bool(self.cfg["exit_when_done"])  # run_node exits when set


def main(argv: list[str] | None = None) -> int:
    return run_node(TrajectoryPublisher, argv)


if __name__ == "__main__":
    sys.exit(main())
