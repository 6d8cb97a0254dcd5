"""The floor under the pipeline: bare rclpy nodes of the experiment's topology doing no work.

    python benchmarks/bare_chain.py --role source|ik|driver|fk|sink|all --count N --out FILE

source publishes N PoseStamped on reference_pose at --rate; ik, driver and fk each relay what
they receive (reference_pose -> joint_command -> joint_states -> fk_pose, the experiment's
message types, the header stamp carried along); sink subscribes all four raw, as a recorder
does, and writes per topic the count and the (receipt - stamp) latencies to --out. The same
QoS and executor as the package's nodes. ``--role all`` runs the five in one process and
one executor. benchmarks/pipeline.py starts these and measures their CPU beside the project's.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from typing import Any

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState

from vs6577_common import cdr
from vs6577_common.nodes.qos import STREAM_QOS
from vs6577_common.nodes.runtime import make_executor, spin_slice
from vs6577_common.topics import FK_POSE, JOINT_COMMAND, JOINT_STATES, REFERENCE_POSE
from vs6577_eval.experiment.graph import REQUIRED
from vs6577_kinematics.model import JOINT_NAMES

ROLES = ("source", "ik", "driver", "fk", "sink")
SINK_TOPICS = (REFERENCE_POSE, JOINT_COMMAND, JOINT_STATES, FK_POSE)


def _joints(stamp: Any) -> JointState:
    m = JointState()
    if stamp is not None:
        m.header.stamp = stamp
    m.name = list(JOINT_NAMES)
    m.position = [0.0, 0.0, 1.5708, 0.0, 0.0, 0.0]
    return m


def _pose(stamp: Any) -> PoseStamped:
    m = PoseStamped()
    if stamp is not None:
        m.header.stamp = stamp
    m.header.frame_id = "base_link"
    m.pose.position.x = 0.4
    m.pose.orientation.w = 1.0
    return m


class Source(Node):
    def __init__(self, count: int, rate: float) -> None:
        super().__init__("bare_source")
        self.pub = self.create_publisher(PoseStamped, REFERENCE_POSE, STREAM_QOS)
        self.left = count
        self.done = False
        self.started = False
        self.ready_at: float | None = None
        self.timer = self.create_timer(1.0 / rate, self._tick)

    def _tick(self) -> None:
        if not self.started:
            # the whole chain is matched, as the experiment runner waits for it
            if self.ready_at is None:
                if all(self.count_subscribers(t) >= n for t, n in REQUIRED.items()):
                    self.ready_at = time.monotonic()
                return
            # as the runner does: a second more for the publishers' side of discovery
            self.started = time.monotonic() - self.ready_at >= 1.0
            if not self.started:
                return
            print("start", flush=True)  # the launcher's CPU window opens here and closes at "done"
        if self.left <= 0:
            self.done = True
            self.timer.cancel()
            print("done", flush=True)
            return
        self.pub.publish(_pose(self.get_clock().now().to_msg()))
        self.left -= 1


class Relay(Node):
    """Receives one stream, publishes the next with the same stamp: the least an ik/driver/fk does."""

    def __init__(self, name: str, kind_in: Any, topic_in: str, kind_out: Any, topic_out: str, make: Any) -> None:
        super().__init__(name)
        self.pub = self.create_publisher(kind_out, topic_out, STREAM_QOS)
        self.out = make(None)  # one message, its stamp replaced: no work beyond the hop itself
        self.create_subscription(kind_in, topic_in, self._on, STREAM_QOS)

    def _on(self, msg: Any) -> None:
        self.out.header.stamp = msg.header.stamp
        self.pub.publish(self.out)


class Sink(Node):
    def __init__(self) -> None:
        super().__init__("bare_sink")
        self.lat_ms: dict[str, list[float]] = {t: [] for t in SINK_TOPICS}
        for t in SINK_TOPICS:
            kind = PoseStamped if t in (REFERENCE_POSE, FK_POSE) else JointState
            self.create_subscription(kind, t, self._recorder(t), STREAM_QOS, raw=True)

    def _recorder(self, topic: str) -> Any:
        out = self.lat_ms[topic]
        now = time.time_ns

        def on(raw: bytes) -> None:
            out.append((now() - cdr.stamp_ns(raw)) / 1e6)

        return on


def build(role: str, count: int, rate: float) -> Node:
    if role == "source":
        return Source(count, rate)
    if role == "ik":
        return Relay("bare_ik", PoseStamped, REFERENCE_POSE, JointState, JOINT_COMMAND, _joints)
    if role == "driver":
        return Relay("bare_driver", JointState, JOINT_COMMAND, JointState, JOINT_STATES, _joints)
    if role == "fk":
        return Relay("bare_fk", JointState, JOINT_STATES, PoseStamped, FK_POSE, _pose)
    return Sink()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--role", required=True, choices=(*ROLES, "all"))
    ap.add_argument("--count", type=int, default=10240)
    ap.add_argument("--rate", type=float, default=1024.0)
    ap.add_argument("--out", default="", help="the sink's counts and latencies (JSON)")
    args = ap.parse_args(argv)
    stop = {"flag": False}

    def on_signal(signum: int, frame: Any) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    rclpy.init(args=[sys.argv[0]], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    nodes = [build(r, args.count, args.rate) for r in (ROLES if args.role == "all" else (args.role,))]
    executor = make_executor()
    for n in nodes:
        executor.add_node(n)
    try:
        while rclpy.ok() and not stop["flag"]:
            spin_slice(executor)  # the package's own loop: the floor is rclpy's, not a slower loop's
    finally:
        for n in nodes:
            if isinstance(n, Sink) and args.out:
                with open(args.out, "w") as f:
                    json.dump({t: n.lat_ms[t] for t in SINK_TOPICS}, f)
            executor.remove_node(n)
            n.destroy_node()
        executor.shutdown()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
