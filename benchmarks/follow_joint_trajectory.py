"""The driver's FollowJointTrajectory action from a client over DDS: how soon a goal is answered,
how often feedback comes, how soon a cancel ends a goal, and what a large goal does to joint_states.

    eval "$(test/interfaces/build)"    # control_msgs, where no ROS install has it
    .venv/bin/python benchmarks/follow_joint_trajectory.py [--goals 10] [--load N]

The simulated driver runs in its own process at 1024 Hz (an isolated domain, localhost only), as
`vs6577 experiment` runs it. Per goal (1 s, one joint 0.3 rad and back): the goal response
latency, the result's time after the trajectory's end (the servo settling into the goal
tolerance, 1 mrad, plus the server's 100 Hz tick), the feedback rate while it moves, and the
CANCELED result's latency after a cancel request. Then the longest gap between two joint_states
before and while a goal of 20000 points is checked. --load N runs N CPU-bound processes beside
everything (ended with the benchmark). Prints JSON records (median and max over the goals).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from common import stop_node

REPO = Path(__file__).resolve().parents[1]


def _record(name: str, values: list[float], unit: str) -> None:
    rec = {"name": name, "median": round(statistics.median(values), 3), "min": round(min(values), 3),
           "max": round(max(values), 3), "unit": unit,
           "n": len(values)}  # fmt: skip
    print(json.dumps(rec), flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--goals", type=int, default=10)
    ap.add_argument("--load", type=int, default=0)
    args = ap.parse_args(argv)
    domain = str(100 + os.getpid() % 100)
    env = dict(os.environ, ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.update(ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    import numpy as np
    import rclpy
    from builtin_interfaces.msg import Duration
    from control_msgs.action import FollowJointTrajectory
    from control_msgs.msg import JointTolerance
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from vs6577_common.nodes.qos import STREAM_QOS

    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    cmd = [sys.executable, "-m", "vs6577_driver.nodes.driver", "--ros-args", "-p", "start_enabled:=true"]
    driver = subprocess.Popen(cmd, env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rclpy.init()
    node = rclpy.create_node("vs6577_action_bench")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    arrivals: list[int] = []
    node.create_subscription(JointState, "joint_states", lambda _m: arrivals.append(time.monotonic_ns()), STREAM_QOS)
    client = ActionClient(node, FollowJointTrajectory, "vs6577_arm_controller/follow_joint_trajectory")
    names = [f"joint_{i}" for i in range(1, 7)]
    home = [0.0, 0.0, np.pi / 2, 0.0, 0.0, 0.0]

    def spin_until(cond, timeout: float) -> None:
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise SystemExit(f"timed out after {timeout} s")
            ex.spin_once(timeout_sec=0.002)

    def wait(seconds: float) -> None:
        end = time.monotonic() + seconds
        spin_until(lambda: time.monotonic() > end, seconds + 1)

    def goal(points) -> FollowJointTrajectory.Goal:
        g = FollowJointTrajectory.Goal()
        g.trajectory = JointTrajectory(joint_names=names)
        for t, q in points:
            g.trajectory.points.append(
                JointTrajectoryPoint(
                    positions=list(q), time_from_start=Duration(sec=int(t), nanosec=round(t % 1 * 1e9))
                )
            )
        g.goal_tolerance = [JointTolerance(name=n, position=1e-3) for n in names]
        return g

    def send(g, feedback: list | None = None):
        sent = time.monotonic()
        fut = client.send_goal_async(
            g, feedback_callback=(lambda _m: feedback.append(time.monotonic())) if feedback is not None else None
        )
        spin_until(fut.done, 10)
        return fut.result(), time.monotonic() - sent

    def result(handle):
        fut = handle.get_result_async()
        spin_until(fut.done, 30)
        return fut.result(), time.monotonic()

    try:
        spin_until(lambda: client.server_is_ready() and len(arrivals) > 100, 30)
        accept, after_end, rates, cancels = [], [], [], []
        for k in range(args.goals):
            target = [home[0] + (0.3 if k % 2 == 0 else 0.0), *home[1:]]
            fb: list[float] = []
            handle, latency = send(goal([(1.0, target)]), fb)
            start = time.monotonic() - latency
            accept.append(latency * 1e3)
            _, done = result(handle)
            after_end.append((done - start - 1.0) * 1e3)
            moving = [t for t in fb if start + 0.1 < t < start + 0.9]
            rates.append((len(moving) - 1) / (moving[-1] - moving[0]))
        for _ in range(args.goals):
            handle, _ = send(goal([(2.0, [home[0] + 0.5, *home[1:]])]))
            wait(0.5)
            asked = time.monotonic()
            spin_until(handle.cancel_goal_async().done, 10)
            _, done = result(handle)
            cancels.append((done - asked) * 1e3)
            handle, _ = send(goal([(1.5, home)]))
            result(handle)
        _record("action_goal_response", accept, "ms")
        _record("action_result_after_trajectory_end", after_end, "ms")
        _record("action_feedback_rate", rates, "Hz")
        _record("action_cancel_to_result", cancels, "ms")
        n = 20_000
        k0 = len(arrivals)
        spin_until(lambda: len(arrivals) > k0 + 2048, 10)
        before = float(np.diff(arrivals[k0:]).max() / 1e6)
        t = np.arange(1, n + 1) * (10.0 / n)
        swing = 0.3 * (1 - np.cos(np.pi * t / 10.0)) / 2
        big = goal([(tk, [home[0] + s, *home[1:]]) for tk, s in zip(t.tolist(), swing.tolist())])
        k1 = len(arrivals)
        handle, latency = send(big)
        wait(2.0)
        during = float(np.diff(arrivals[k1 - 1 :]).max() / 1e6)
        for name, value in (("gap_before", before), ("gap_during", during)):
            print(json.dumps({"name": f"action_joint_states_{name}_{n}", "value": round(value, 3), "unit": "ms"}))
        print(json.dumps({"name": f"action_goal_response_{n}", "value": round(latency * 1e3, 3), "unit": "ms"}))
        spin_until(handle.cancel_goal_async().done, 10)
    finally:
        node.destroy_node()
        rclpy.shutdown()
        stop_node(driver)
        for h in hogs:
            h.kill()
            h.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
