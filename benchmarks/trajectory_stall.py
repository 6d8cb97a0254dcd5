"""The simulated driver's joint_states while it receives a large joint_trajectory: the longest gap
between two joint_states arriving at a subscriber, before and while the trajectory is read and
checked (on the driver's planner thread), and how long until it starts to move.

    .venv/bin/python benchmarks/trajectory_stall.py [--points 20000 100000]

Prints one JSON record per line. The driver runs in its own process over DDS (an isolated domain,
localhost only), at 1024 Hz, as `vs6577 experiment` runs it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from common import stop_node

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, nargs="+", default=[2_000, 20_000, 100_000])
    args = ap.parse_args(argv)
    domain = str(100 + os.getpid() % 100)
    env = dict(os.environ, ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.update(ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    import numpy as np
    import rclpy
    from builtin_interfaces.msg import Duration
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from vs6577_common.nodes.qos import STREAM_QOS, qos_profile

    limit = max(args.points)
    cmd = [sys.executable, "-m", "vs6577_driver.nodes.driver", "--ros-args", "-p", "start_enabled:=true"]
    cmd += ["-p", f"max_trajectory_points:={limit}"]
    driver = subprocess.Popen(cmd, env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rclpy.init()
    node = rclpy.create_node("vs6577_stall_bench")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    arrivals: list[int] = []
    positions: list[float] = []

    def on_state(msg: JointState) -> None:
        arrivals.append(time.monotonic_ns())
        positions.append(msg.position[0])

    node.create_subscription(JointState, "joint_states", on_state, STREAM_QOS)
    pub = node.create_publisher(JointTrajectory, "joint_trajectory", qos_profile("trajectory"))

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.005)

    try:
        end = time.monotonic() + 30
        while (pub.get_subscription_count() == 0 or len(arrivals) < 100) and time.monotonic() < end:
            spin(0.1)
        home = [0.0, 0.0, np.pi / 2, 0.0, 0.0, 0.0]
        for n in args.points:
            spin(1.0)
            k0 = len(arrivals)
            spin(2.0)
            base = np.diff(arrivals[k0:]).max() / 1e6
            t = np.arange(1, n + 1) * (10.0 / n)
            swing = 0.3 * (1 - np.cos(np.pi * t / 10.0)) / 2
            msg = JointTrajectory(joint_names=[f"joint_{i}" for i in range(1, 7)])
            msg.points = [
                JointTrajectoryPoint(
                    positions=[home[0] + s, *home[1:]],
                    time_from_start=Duration(sec=int(tk), nanosec=round((tk % 1) * 1e9)),
                )
                for tk, s in zip(t.tolist(), swing.tolist())
            ]
            raw = serialize_message(msg)  # serialised beforehand: the subscriber here measures the driver
            spin(0.5)
            k1 = len(arrivals)
            sent = time.monotonic_ns()
            pub.publish(raw)
            spin(4.0)
            during = np.diff(arrivals[k1 - 1 :]).max() / 1e6
            q = np.array(positions[k1:])
            moved = np.nonzero(np.abs(q - q[0]) > 1e-9)[0]
            start_ms = (arrivals[k1 + int(moved[0])] - sent) / 1e6 if moved.size else float("nan")
            for name, value in (("gap_before", base), ("gap_during", during), ("start_after", start_ms)):
                rec = {"name": f"trajectory_{name}_{n}", "value": round(float(value), 3), "unit": "ms", "points": n}
                print(json.dumps(rec), flush=True)
            spin(7.0)  # to its end, and back home for the next size
            back = JointTrajectory(
                joint_names=msg.joint_names,
                points=[JointTrajectoryPoint(positions=home, time_from_start=Duration(sec=3))],
            )
            pub.publish(back)
            spin(3.5)
    finally:
        node.destroy_node()
        rclpy.shutdown()
        stop_node(driver)
    return 0


if __name__ == "__main__":
    sys.exit(main())
