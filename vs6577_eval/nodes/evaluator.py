"""rmse_evaluator: tracking error online, and everything recorded to a rosbag2 bag.

Topics (in): reference_pose, fk_pose (geometry_msgs/PoseStamped), joint_command,
  joint_states (sensor_msgs/JointState), trajectory_phase, trajectory_windows,
  driver_status (std_msgs/String), diagnostics (diagnostic_msgs/DiagnosticArray)
Topics (out): tracking_error (geometry_msgs/Vector3Stamped): fk_pose - reference at the
  fk_pose stamp (reference interpolated, never extrapolated), metres, the fk_pose stamp
On shutdown (Ctrl-C, SIGTERM or end of run) writes report.json and report.md to
report_dir and closes the bag (MCAP, metadata v9) so that it stays readable. The phase
windows go into the bag's custom data (key vs6577_windows) and into report.json. The
report's `run` section (health.py) is computed by the same function `vs6577 analyze` uses,
from the same data the bag holds, so both give one verdict; stopped before "done" on
trajectory_phase, the run is reported as interrupted, with whatever it had.
"""

from __future__ import annotations

import bisect
import json
import sys
import time
from array import array
from collections import deque
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
from geometry_msgs.msg import Vector3Stamped
from rclpy.qos import QoSProfile

from vs6577_common import cdr
from vs6577_common.driver_status import DriverStatus, StatusError
from vs6577_common.nodes.base import VsNode
from vs6577_common.nodes.clock import NodeClock
from vs6577_common.nodes.messages import message_class
from vs6577_common.nodes.qos import STREAM_QOS, qos_profile
from vs6577_common.nodes.runtime import run_node
from vs6577_common.params import Param, ParameterError
from vs6577_common.topics import (
    DIAGNOSTICS,
    DRIVER_STATUS,
    FK_POSE,
    JOINT_COMMAND,
    JOINT_STATES,
    JOINT_TRAJECTORY,
    REFERENCE_POSE,
    ROBOT_DESCRIPTION,
    ROBOT_STATUS,
    STREAMS,
    TF,
    TF_STATIC,
    TOPIC_QOS,
    TOPIC_TYPES,
    TRACKING_ERROR,
    TRAJECTORY_PHASE,
    TRAJECTORY_WINDOWS,
)
from vs6577_eval import analyze, health, metrics, report
from vs6577_eval.bag.joint_log import JointLog, Joints
from vs6577_eval.bag.read import BagData
from vs6577_eval.bag.write import BagRecorder
from vs6577_kinematics import frames, urdf
from vs6577_kinematics.nodes.arm import ROBOT_MODEL, robot_model
from vs6577_kinematics.pose import matrix_to_quaternion


def _tf_messages(stamps_ns: Any, pairs: Any, transforms: Any) -> Any:
    """TFMessage CDR rows for (N, K, 4, 4) transforms."""
    T = np.asarray(transforms, dtype=float)
    quaternions = matrix_to_quaternion(T.reshape(-1, 4, 4)).reshape(T.shape[0], T.shape[1], 4)
    return cdr.pack_tf_messages(stamps_ns, pairs, T[..., :3, 3], quaternions)


class Evaluator(VsNode):
    NAME = "rmse_evaluator"
    # its bag thread writes in bursts; a 1 kHz callback waits at most this long for the GIL
    SWITCH_INTERVAL_S = 0.0005
    PARAMS = (
        Param("bag_path", "", "bag directory to create ('' = vs6577_<date-time> in report_dir)"),
        Param("report_dir", ".", "where report.json and report.md go"),
        Param("storage", "mcap", "bag storage", choices=("mcap", "sqlite3")),
        Param("record", True, "write the bag (false: report only)"),
        Param("publish_error", True, "publish tracking_error", dynamic=True),
        ROBOT_MODEL,
    )

    def __init__(self) -> None:
        super().__init__()
        self.clock_ns = NodeClock(self)
        self.model = robot_model(self.cfg)
        self.report_dir = Path(self.cfg["report_dir"]).expanduser()
        try:
            self.report_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ParameterError(f"report_dir {self.report_dir}: {exc.strerror}") from None
        bag = self.cfg["bag_path"] or str(self.report_dir / f"vs6577_{datetime.now():%Y%m%d_%H%M%S}")
        self.bag: BagRecorder | None = None
        if self.cfg["record"]:
            try:
                self.bag = BagRecorder(Path(bag), self.cfg["storage"])
            except (OSError, ValueError) as exc:
                raise ParameterError(f"bag_path {bag}: {exc}") from None
        # Flat typed buffers, not lists of tuples: millions of small objects make each
        # full garbage collection take hundreds of ms, which stalled every callback.
        self.ref_t = array("q")
        self.ref_v = array("d")  # 7 per sample: position, quaternion
        self.out_t = array("q")
        self.out_v = array("d")
        # the joint streams as their bytes, decoded in bulk at the end (bag/joint_log.py)
        self.joint_logs = {JOINT_COMMAND: JointLog(), JOINT_STATES: JointLog()}
        # header stamp and receipt time of every pose stream message, for the run's health
        self.rx = {name: (array("q"), array("q")) for name in STREAMS if name not in self.joint_logs}
        self.driver_status: list[DriverStatus] = []
        self.windows: dict[str, Any] | None = None
        self.phase_log: list[tuple[int, str]] = []
        self.bad: dict[str, int] = {}
        self.pending: deque[tuple[int, tuple[float, ...]]] = deque()
        self._non_finite_told: set[str] = set()
        self.err_pub = self.create_publisher(Vector3Stamped, TRACKING_ERROR, STREAM_QOS)
        self.err_topic = self.err_pub.topic_name
        self._err_writer = cdr.Vector3StampedWriter(frames.BASE)
        if self.bag is not None:
            self.bag.add_topic(self.err_topic, TOPIC_TYPES[TRACKING_ERROR])
        self._subs = []
        handlers = {
            REFERENCE_POSE: self._on_reference,
            FK_POSE: self._on_fk,
            JOINT_COMMAND: None,  # kept by self.joint_logs
            JOINT_STATES: None,
            TRAJECTORY_PHASE: self._on_phase,
            TRAJECTORY_WINDOWS: self._on_windows,
            DRIVER_STATUS: self._on_driver_status,
            ROBOT_STATUS: None,
            DIAGNOSTICS: None,
            JOINT_TRAJECTORY: None,
        }
        for name, fn in handlers.items():
            # each topic's QoS from the one table; /diagnostics kept deeper here than published
            # (10), so a busy evaluator still records every status
            qos: QoSProfile | int = 100 if name == DIAGNOSTICS else qos_profile(TOPIC_QOS[name])
            kind = message_class(TOPIC_TYPES[name])
            sub = self.create_subscription(kind, name, self._recorder(name, fn), qos, raw=True)
            self._subs.append(sub)
            if self.bag is not None:
                self.bag.add_topic(sub.topic_name, TOPIC_TYPES[name])
        self._topic_of = {name: sub.topic_name for name, sub in zip(handlers, self._subs)}
        if self.bag is not None:
            self._record_description()
        self.finished = False
        self.get_logger().info(f"recording to {self.bag.path if self.bag else '(no bag)'}; report in {self.report_dir}")

    def _recorder(self, name: str, fn: Any) -> Any:
        rx = self.rx.get(name)
        log = self.joint_logs.get(name)
        bag, now_ns = self.bag, self.clock_ns

        def record(raw: bytes) -> int:
            now = now_ns()
            if bag is not None and not bag.closed:
                bag.write(self._topic_of[name], now, raw)
            return now

        def joints(raw: bytes) -> None:
            assert log is not None
            why = log.add(raw, record(raw))
            if why:
                self._unreadable(name, why)

        def callback(raw: bytes) -> None:
            now = record(raw)
            if fn is not None:
                try:
                    stamp = fn(raw)  # the stream handlers return the header stamp they decoded
                except (cdr.CdrError, ValueError, IndexError, KeyError) as exc:
                    self._unreadable(name, str(exc))
                    return
                if rx is not None:
                    rx[0].append(stamp)
                    rx[1].append(now)

        return joints if log is not None else callback

    def _unreadable(self, name: str, why: str, count: int = 1) -> None:
        self.bad[name] = self.bad.get(name, 0) + count
        self.get_logger().warning(f"unreadable {name} message: {why}", throttle_duration_sec=1.0)

    def _on_reference(self, raw: bytes) -> int:
        t, v = cdr.pose_stamped(raw)
        if self.ref_t and t <= self.ref_t[-1]:
            # out of order or repeated: keep sorted for the online interpolation
            i = bisect.bisect_left(self.ref_t, t)
            if i < len(self.ref_t) and self.ref_t[i] == t:
                return t
            self.ref_t.insert(i, t)
            self.ref_v[7 * i : 7 * i] = array("d", v)
            return t
        self.ref_t.append(t)
        self.ref_v.extend(v)
        self._flush_errors()
        return t

    def _on_fk(self, raw: bytes) -> int:
        t, v = cdr.pose_stamped(raw)
        self.out_t.append(t)
        self.out_v.extend(v)
        if self.cfg["publish_error"]:
            # Topics arrive in no fixed order: an fk_pose may come before the reference
            # sample after its stamp. Hold it until the reference covers it.
            self.pending.append((t, v))
            if len(self.pending) > 20000:
                self.pending.popleft()
                self.bad["tracking_error_dropped"] = self.bad.get("tracking_error_dropped", 0) + 1
            self._flush_errors()
        return t

    def _flush_errors(self) -> None:
        pending = self.pending
        if not pending or not self.ref_t:
            return
        if not self.cfg["publish_error"]:  # switched off at run time: nothing more goes out
            pending.clear()
            return
        last = self.ref_t[-1]
        while pending and pending[0][0] <= last:
            t, v = pending.popleft()
            if t >= self.ref_t[0]:
                self._publish_error(t, v)

    def _publish_error(self, t: int, v: tuple[float, ...]) -> None:
        i = bisect.bisect_left(self.ref_t, t)
        t1, v1 = self.ref_t[i], self.ref_v[7 * i : 7 * i + 3]
        r: Sequence[float] = v1
        if t1 != t:
            t0, v0 = self.ref_t[i - 1], self.ref_v[7 * i - 7 : 7 * i - 4]
            w = (t - t0) / (t1 - t0)
            r = [a + w * (b - a) for a, b in zip(v0, v1)]
        # serialised once, for the topic and the bag
        raw = self._err_writer.pack(t, (v[0] - r[0], v[1] - r[1], v[2] - r[2]))
        self.err_pub.publish(raw)
        if self.bag is not None and not self.bag.closed:
            self.bag.write(self.err_topic, self.clock_ns(), raw)

    def _joints(self, name: str) -> Joints:
        """The joint stream decoded; messages with NaN/Inf positions counted as unreadable, once."""
        got = self.joint_logs[name].decode()
        if got.non_finite and name not in self._non_finite_told:
            self._non_finite_told.add(name)
            self._unreadable(name, f"{got.non_finite} with NaN/Inf positions", got.non_finite)
        return got

    def _on_phase(self, raw: bytes) -> None:
        self.phase_log.append((self.get_clock().now().nanoseconds, cdr.string(raw)))

    def _on_driver_status(self, raw: bytes) -> None:
        try:
            self.driver_status.append(DriverStatus.from_json(cdr.string(raw)))
        except StatusError as exc:
            self._unreadable(DRIVER_STATUS, str(exc))

    def _on_windows(self, raw: bytes) -> None:
        self.windows = json.loads(cdr.string(raw))
        if self.bag is not None:
            self.bag.set_custom("vs6577_windows", self.windows)

    def compute_report(self) -> dict[str, Any]:
        """The report of what was recorded: analyze.analyse() on the same data the bag holds."""

        def track(t: array, v: array, width: int) -> metrics.Track:
            return metrics.Track.of(np.frombuffer(t, dtype=np.int64), np.frombuffer(v, dtype=float).reshape(-1, width))

        windows = {k: (int(a), int(b)) for k, (a, b) in self.windows["windows_ns"].items()} if self.windows else {}
        cmd, js = self._joints(JOINT_COMMAND), self._joints(JOINT_STATES)
        streams = {
            k: health.Stream.of(np.frombuffer(a, np.int64), np.frombuffer(b, np.int64)) for k, (a, b) in self.rx.items()
        }
        streams[JOINT_COMMAND] = health.Stream.of(cmd.stamps, cmd.received)
        streams[JOINT_STATES] = health.Stream.of(js.stamps, js.received)
        data = BagData(
            reference=track(self.ref_t, self.ref_v, 7),
            output=track(self.out_t, self.out_v, 7),
            command=metrics.Track.of(cmd.stamps, cmd.positions) if len(cmd.stamps) >= 2 else None,
            joints=metrics.Track.of(js.stamps, js.positions) if len(js.stamps) else None,
            windows_ns=windows,
            counts={},
            phases=self.phase_log,
            streams={k: streams[k] for k in STREAMS},
            trajectory=self.windows,
            driver=self.driver_status,
        )
        rep = analyze.analyse(data, partial=True)
        rep["counts"] = {
            REFERENCE_POSE: len(self.ref_t),
            FK_POSE: len(self.out_t),
            JOINT_COMMAND: len(cmd.stamps),
            JOINT_STATES: len(js.stamps),
        }
        if self.windows:
            rep["trajectory"] = {k: v for k, v in self.windows.items() if k != "windows_ns"}
        if self.bad:
            rep["unreadable_messages"] = self.bad
        return rep

    def _record_description(self) -> None:
        """/robot_description and /tf_static at the start of the bag, so a replay shows the arm."""
        assert self.bag is not None
        now = self.get_clock().now().nanoseconds
        for topic in (ROBOT_DESCRIPTION, TF_STATIC, TF):
            self.bag.add_topic(topic, TOPIC_TYPES[topic])
        try:
            text = urdf.urdf(model=self.model)
        except ImportError:  # xacro is an exec_depend; without it the bag still has the frames
            self.get_logger().warning("xacro is not installed: the bag gets no /robot_description")
        else:
            self.bag.write(ROBOT_DESCRIPTION, now, cdr.pack_string(text))
        static = frames.static_transforms(self.model)[None]
        self.bag.write(TF_STATIC, now, _tf_messages([now], frames.STATIC, static)[0].tobytes())

    def _record_tf(self) -> None:
        """/tf of every link at every joint state, computed in bulk when the run ends."""
        assert self.bag is not None
        js = self._joints(JOINT_STATES)
        if not len(js.stamps):
            return
        block = _tf_messages(js.stamps, frames.MOVING, frames.moving_transforms(js.positions, self.model))
        for t, row in zip(js.received.tolist(), block):
            self.bag.write(TF, t, row.tobytes())

    def on_shutdown(self) -> None:
        """Write the report, then close the bag; the bag is closed even if the report fails."""
        if self.finished:
            return
        self.finished = True
        t0 = time.perf_counter()
        try:
            rep = self.compute_report()
            if self.bag is not None:
                rep["bag"] = str(self.bag.path)
                self.bag.set_custom("vs6577_report", json.dumps({k: rep[k] for k in ("phases", "counts", "run")}))
            report.write(rep, self.report_dir)
            self.get_logger().info("report written:\n" + report.table(rep))
        except (metrics.MetricsError, analyze.AnalysisError) as exc:
            self.get_logger().error(f"no report: {exc}")
            (self.report_dir / "report_error.txt").write_text(str(exc) + "\n")
        finally:
            if self.bag is not None:
                try:
                    self._record_tf()
                finally:
                    self.bag.close()
                self.get_logger().info(
                    f"bag closed: {self.bag.path} ({sum(c.count for c in self.bag.connections.values())} messages) in "
                    f"{time.perf_counter() - t0:.2f} s"
                )


def main(argv: list[str] | None = None) -> int:
    return run_node(Evaluator, argv)


if __name__ == "__main__":
    sys.exit(main())
