"""The longest time between two slave-mode set-points while the driver checks large trajectories.

    .venv/bin/python benchmarks/set_point_gap.py [--points 0 5000] [--seconds 20] [--load 2]

The driver in mode serial streams to `vs6577 emulator` (RC8, mode 0x202, over TCP, each in a
process of its own) while joint_trajectory messages of N points arrive every 0.25 s, each read and
checked on the driver's planner thread and followed (J1 0.05 rad out and back over 2 s); 0 points
sends none. --load starts that many CPU-bound processes beside it. The 3-slot buffer holds 24 ms:
a longer gap while the arm moves is an empty buffer (0x84201482). Prints one JSON record per N,
from the driver's own account as it leaves slave mode.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import stop_node

REPO = Path(__file__).resolve().parents[1]
LEFT = re.compile(r"slave mode left after (\d+) set-points; longest gap between two ([\d.]+) ms")


def trajectory(n: int, sign: float) -> object:
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    t = JointTrajectory()
    t.joint_names = [f"joint_{i}" for i in range(1, 7)]
    for i in range(n):
        s = (i + 1) / n
        p = JointTrajectoryPoint()
        p.positions = [sign * 0.05 * math.sin(math.pi * s) ** 2, 0.0, math.pi / 2, 0.0, 0.0, 0.0]
        ns = round(2e9 * s)
        p.time_from_start = Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        t.points.append(p)
    return t


def one(points: int, seconds: float, env: dict[str, str], log: Path) -> dict[str, object]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger
    from trajectory_msgs.msg import JointTrajectory

    from vs6577_common.nodes.qos import qos_profile

    emu = subprocess.Popen([sys.executable, "-m", "vs6577_eval.cli", "emulator", "--tcp", "127.0.0.1:0"],
                           stdout=subprocess.PIPE, text=True, cwd=REPO)  # fmt: skip
    assert emu.stdout is not None
    where = emu.stdout.readline().strip()
    cmd = [sys.executable, "-m", "vs6577_driver.nodes.driver", "--ros-args", "-p", "mode:=serial"]
    cmd += ["-p", f"port:=socket://{where}", "-p", "start_enabled:=true", "-p", "max_trajectory_points:=100000"]
    with open(log, "w") as out:
        driver = subprocess.Popen(cmd, env=env, cwd=REPO, stdout=out, stderr=subprocess.STDOUT)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("vs6577_gap_bench", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        pub = node.create_publisher(JointTrajectory, "joint_trajectory", qos_profile("trajectory"))
        disable = node.create_client(Trigger, "/driver/disable")
        end = time.monotonic() + 60
        while (pub.get_subscription_count() == 0 or not disable.service_is_ready()) and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        msgs = [trajectory(points, s) for s in (1.0, -1.0)] if points else []
        sent = 0
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if msgs:
                pub.publish(msgs[sent % 2])
                sent += 1
            stop = time.monotonic() + 0.25
            while time.monotonic() < stop:
                ex.spin_once(timeout_sec=0.01)
        future = disable.call_async(Trigger.Request())
        ex.spin_until_future_complete(future, timeout_sec=10)
        end = time.monotonic() + 10
        while not LEFT.search(log.read_text()) and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.1)
    finally:
        stop_node(driver)
        emu.terminate()
        emu.wait(10)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    text = log.read_text()
    m = LEFT.search(text)
    return {
        "name": "set_point_gap_max",
        "value": float(m.group(2)) if m else float("nan"),
        "unit": "ms",
        "points": points,
        "trajectories": sent,
        "set_points": int(m.group(1)) if m else 0,
        "controller_errors": text.count("controller error"),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, nargs="+", default=[0, 5000])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--load", type=int, default=0, help="CPU-bound processes beside it")
    args = ap.parse_args(argv)
    domain = str(100 + os.getpid() % 100)
    env = dict(os.environ, ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.update(ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for n in args.points:
                rec = one(n, args.seconds, env, Path(tmp) / f"driver_{n}.log")
                print(json.dumps({**rec, "load": args.load, "seconds": args.seconds}), flush=True)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
