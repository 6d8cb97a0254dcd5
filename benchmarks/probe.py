"""A listening node for the pipeline benchmark: receipt time minus header stamp, per topic."""

from __future__ import annotations

import time

import numpy as np
import rclpy
from rclpy.node import Node

from vs6577_eval import cdr
from vs6577_eval.evaluator_node import MSG_CLASSES
from vs6577_kinematics.rosutil import STREAM_QOS

TOPICS = ("reference_pose", "joint_command", "joint_states", "fk_pose", "tracking_error")


class Probe(Node):
    def __init__(self) -> None:
        super().__init__("vs6577_probe")
        from geometry_msgs.msg import Vector3Stamped

        classes = dict(MSG_CLASSES, tracking_error=Vector3Stamped)
        self.rx: dict[str, list[tuple[int, int]]] = {t: [] for t in TOPICS}
        for t in TOPICS:
            self.create_subscription(classes[t], t, self._cb(t), STREAM_QOS, raw=True)

    def _cb(self, topic: str):
        store = self.rx[topic]

        def cb(raw: bytes) -> None:
            store.append((time.time_ns(), cdr.stamp_ns(raw)))

        return cb

    def summary(self) -> dict:
        out = {}
        for t, rows in self.rx.items():
            if not rows:
                out[t] = {"n": 0}
                continue
            a = np.array(rows, dtype=np.int64)
            lat = (a[:, 0] - a[:, 1]) / 1e6
            out[t] = {"n": len(rows), "latency_ms_p50": float(np.percentile(lat, 50)), "latency_ms_p99": float(np.percentile(lat, 99)), "latency_ms_max": float(lat.max())}
        return out


def spin_probe(seconds: float) -> dict:
    from rclpy.experimental import EventsExecutor

    rclpy.init()
    node = Probe()
    ex = EventsExecutor()
    ex.add_node(node)
    end = time.time() + seconds
    try:
        while time.time() < end:
            ex.spin_once(timeout_sec=0.05)
    finally:
        s = node.summary()
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown()
    return s


if __name__ == "__main__":
    import json
    import sys

    print(json.dumps(spin_probe(float(sys.argv[1]) if len(sys.argv) > 1 else 15.0), indent=1))
