"""Benchmarks: print one JSON record per line, {"name", "value", "unit", ...}.

    .venv/bin/python benchmarks/run.py            # everything
    .venv/bin/python benchmarks/run.py kinematics # one group

Timing, not asserting: numbers go to the README with this command beside them.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import vs6577_kinematics as kin
from vs6577_eval import reference


def emit(name: str, value: float, unit: str, **extra: object) -> None:
    print(json.dumps({"name": name, "value": round(value, 4), "unit": unit, **extra}), flush=True)


def per_call_us(fn: Callable[[int], object], n_inputs: int, reps: int = 20, inner: int = 200) -> tuple[float, float]:
    """Median and p90 per-call time (us) over ``reps`` rounds of ``inner`` calls on varying inputs."""
    rounds = []
    for r in range(reps):
        t0 = time.perf_counter()
        for i in range(inner):
            fn((r * inner + i) % n_inputs)
        rounds.append((time.perf_counter() - t0) / inner * 1e6)
    rounds.sort()
    return statistics.median(rounds), rounds[int(0.9 * (len(rounds) - 1))]


def paired_us(
    ours: Callable[[int], object], peer: Callable[[int], object], n_inputs: int, reps: int = 40, inner: int = 100
) -> tuple[float, float, float]:
    """Median us/call of each and the median of the per-round ratios, the two alternating round by
    round on the same inputs, so a noisy neighbour slows both alike instead of skewing the ratio."""
    a: list[float] = []
    b: list[float] = []
    for r in range(reps):
        for fn, acc in ((ours, a), (peer, b)):
            t0 = time.perf_counter()
            for i in range(inner):
                fn((r * inner + i) % n_inputs)
            acc.append((time.perf_counter() - t0) / inner * 1e6)
    return statistics.median(a), statistics.median(b), statistics.median(x / y for x, y in zip(a, b))


def best_rate(fn: Callable[[], object], n: int, repeat: int = 5) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n / best


def opw_peer(Tl: list[np.ndarray], Ql: list[list[float]], prev: list[list[float]]) -> None:
    """py-opw-kinematics (Rust, the same OPW parameters) on the same poses, in the same run: ratios."""
    try:
        import py_opw_kinematics as po
        from scipy.spatial.transform import RigidTransform
    except ImportError:
        emit("ik_peer", float("nan"), "", note="py-opw-kinematics not installed (requirements-dev.txt)")
        return

    def six(q: Any) -> tuple[float, float, float, float, float, float]:
        a, b, c, d, e, f = (float(x) for x in q)
        return a, b, c, d, e, f

    # the VS-6577 in OPW form: FK equals ours to ~4e-16 with these (a2 < 0: the elbow offset side)
    m = po.KinematicModel(a1=0.075, a2=-0.09, b=0.0, c1=0.335, c2=0.365, c3=0.405, c4=0.118)
    robot = po.Robot(m, degrees=False)
    assert max(float(np.abs(robot.forward(six(q)).as_matrix() - kin.forward(q)).max()) for q in Ql[:50]) < 1e-12
    poses = [RigidTransform.from_matrix(T) for T in Tl]
    ours_inv, peer_inv, r_inv = paired_us(lambda i: kin.inverse(Tl[i]), lambda i: robot.inverse(poses[i]), len(Tl))
    ours_near, peer_near, r_near = paired_us(
        lambda i: kin.solve_nearest(Tl[i], prev[i]), lambda i: robot.inverse(poses[i], six(prev[i])), len(Tl)
    )
    emit("ik_peer_inverse", peer_inv, "us/pose", note="py-opw-kinematics Robot.inverse, prebuilt RigidTransform")
    emit("ik_peer_inverse_ranked", peer_near, "us/pose", note="py-opw-kinematics Robot.inverse with current_joints")
    emit("ik_inverse_over_peer", r_inv, "x", ours_us=round(ours_inv, 3), target="<= 2.5")
    emit("ik_solve_nearest_over_peer", r_near, "x", ours_us=round(ours_near, 3), target="<= 3")
    Tb = np.stack(Tl * 100)
    batch = RigidTransform.from_matrix(Tb)
    peer_rate = best_rate(lambda: robot.batch_inverse(batch), len(Tb), repeat=3)
    ours_rate = best_rate(lambda: kin.inverse_batch(Tb), len(Tb), repeat=3)
    emit("ik_batch_over_peer_batch", ours_rate / peer_rate, "x", peer_poses_per_s=round(peer_rate), target=">= 6")


def kinematics() -> None:
    rng = np.random.default_rng(7)
    lo, hi = kin.VS6577.limits_array()
    Q = rng.uniform(lo, hi, (1000, 6))
    T = kin.forward_batch(Q)
    Tl = list(T)
    Ql = [q.tolist() for q in Q]
    prev = [q.tolist() for q in np.clip(Q + rng.normal(0, 0.01, Q.shape), lo, hi)]

    med, p90 = per_call_us(lambda i: kin.forward(Ql[i]), len(Ql))
    emit("fk_single", med, "us/pose", p90=round(p90, 3), note="median; pure Python, list input, returns a 4x4 ndarray")
    med, p90 = per_call_us(lambda i: kin.branches(Tl[i]), len(Tl))
    emit("ik_single_all_branches", med, "us/pose", p90=round(p90, 3), note="all 8 branches, validated input")
    med, p90 = per_call_us(lambda i: kin.solve_nearest(Tl[i], prev[i]), len(Tl))
    emit(
        "ik_single_solve_nearest",
        med,
        "us/pose",
        p90=round(p90, 3),
        note="all branches + 2pi copies + nearest selection",
    )
    med, p90 = per_call_us(lambda i: kin.inverse(Tl[i]), len(Tl), reps=10, inner=100)
    emit(
        "ik_single_inverse_all_copies",
        med,
        "us/pose",
        p90=round(p90, 3),
        note="every in-limit solution with J4/J6 copies, deduplicated",
    )
    opw_peer(Tl, Ql, prev)

    n = 1_000_000
    Qb = rng.uniform(lo, hi, (n, 6))
    emit("fk_batch", best_rate(lambda: kin.forward_batch(Qb), n), "poses/s", n=n)
    Tb = kin.forward_batch(Qb)
    emit(
        "ik_batch", best_rate(lambda: kin.inverse_batch(Tb), n), "poses/s", n=n, note="all 8 branches, validated input"
    )

    prof = reference.profile("paper")
    t0 = time.perf_counter()
    traj = reference.generate(prof)
    emit("paper_trajectory_generate_and_ik", time.perf_counter() - t0, "s", samples=len(traj), rate_hz=prof.rate_hz)


def analysis() -> None:
    """`vs6577 analyze` on a paper-length bag (~2.2 M messages), written once into a temp dir."""
    import subprocess

    from common import paper_bag

    from vs6577_eval.bag import bulk
    from vs6577_eval.bag import mcap_index as mcapscan

    bag = paper_bag()
    t0 = time.perf_counter()
    sc = mcapscan.scan(next(bag.glob("*.mcap")))
    t_scan = time.perf_counter() - t0
    t0 = time.perf_counter()
    n_dec = 0
    for top in sc.topics.values():
        if top.channel.msgtype == "geometry_msgs/msg/PoseStamped":
            bulk.pose_stamped(top.raw())
            n_dec += len(top)
    t_dec = time.perf_counter() - t0
    emit("bag_read_scan", sc.messages / t_scan, "messages/s", messages=sc.messages, seconds=round(t_scan, 3))
    emit(
        "bag_decode_bulk_pose",
        n_dec / t_dec,
        "messages/s",
        messages=n_dec,
        note="from per-message bytes; analyze decodes the scanned blocks directly",
    )
    out = bag.parent / "analysis"
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "vs6577_eval.cli", "analyze", str(bag), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
    )
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(proc.stderr)
    emit(
        "analyze_paper_bag",
        elapsed,
        "s",
        messages=sc.messages,
        note="whole command: read, metrics with lag, CSV, plots",
    )
    t0 = time.perf_counter()
    subprocess.run(
        [
            sys.executable,
            "-m",
            "vs6577_eval.cli",
            "analyze",
            str(bag),
            "--out",
            str(out) + "_np",
            "--quiet",
            "--no-plots",
        ],
        check=True,
        capture_output=True,
    )
    emit("analyze_paper_bag_no_plots", time.perf_counter() - t0, "s", messages=sc.messages)


def bcap() -> None:
    """slvMove round trips against the emulator: pty at 38400 / 115200 emulated baud, and TCP. In mode
    0x102 (one slot, overwritten, the reply at once): the link's own round trip, not the cycle's pace."""
    from vs6577_driver.bcap.client import BcapClient, open_link
    from vs6577_driver.bcap.controller import Controller
    from vs6577_driver.bcap.emulator import Server
    from vs6577_driver.bcap.session import BcapArm, link_rate_hz

    for label, baud in (("pty_38400", 38400), ("pty_115200", 115200), ("pty_unthrottled", 0), ("tcp", None)):
        ctrl = Controller()
        if baud is None:
            srv = Server(ctrl, crc=False)
            client = BcapClient(
                open_link(f"socket://127.0.0.1:{srv.start_tcp('127.0.0.1', 0)}"), crc=False, timeout=1.0
            )
        else:
            srv = Server(ctrl, crc=True, baud=baud)
            client = BcapClient(open_link(srv.start_pty(), baud or 115200), crc=True, timeout=1.0)
        arm = BcapArm(client, slave_mode=0x102, slave_timeout_s=1.0)  # a link slower than the cycle too
        q = arm.start()
        rtt = []
        t_end = time.perf_counter() + 3.0
        while time.perf_counter() < t_end:
            t0 = time.perf_counter()
            arm.move(q)
            rtt.append(time.perf_counter() - t0)
        arm.close()
        client.close()
        srv.close()
        rtt.sort()
        extra = {"link_budget_hz": round(link_rate_hz(baud), 2)} if baud else {}
        emit(f"bcap_slvmove_rate_{label}", len(rtt) / sum(rtt), "frames/s", **extra)
        emit(
            f"bcap_slvmove_rtt_{label}_p50",
            1e3 * rtt[len(rtt) // 2],
            "ms",
            p99=round(1e3 * rtt[int(0.99 * (len(rtt) - 1))], 3),
        )


def identify() -> None:
    """`vs6577 identify` on a paper-length run (430 s, step reference) of a servo known exactly."""
    import hashlib
    import os
    import subprocess
    import tempfile
    from pathlib import Path

    from vs6577_driver import servo as servo_model
    from vs6577_driver import servo_params
    from vs6577_eval.bag import synth

    servo = synth.known_servo()
    # the bag is kept between runs, under the hash of the code that made it: a bag the servo model
    # made before a change would test the new fit against the old model's truth
    code = b"".join(Path(str(m.__file__)).read_bytes() for m in (synth, servo_model, servo_params))
    made_by = hashlib.sha1(code).hexdigest()
    cache = Path(os.environ.get("VS6577_BENCH_DIR", tempfile.gettempdir())) / f"vs6577_identify_bag_{made_by[:12]}"
    bag = cache / "bag"
    if not (bag / "metadata.yaml").exists():
        bag.parent.mkdir(parents=True, exist_ok=True)
        synth.paper_bag(bag, "paper", servo=servo, step=True, tracking_error=False)
    out = bag.parent / "servo.yaml"
    cmd = [sys.executable, "-m", "vs6577_eval.cli", "identify", str(bag), "--quiet", "--json", "--out", str(out)]
    for _ in range(3):
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t0
        fit = json.loads(proc.stdout.strip().splitlines()[-1])
        errs = {}
        for j, jf in enumerate(fit["joints"]):
            if not jf["identified"] or "only the lag" in jf["note"]:
                continue
            for key, truth in (
                ("natural_hz", servo.joint("natural_hz")[j]),
                ("damping", servo.joint("damping")[j]),
                ("dead_time_s", servo.joint("dead_time_s")[j]),
            ):
                errs[f"J{j + 1}_{key}"] = round(100 * abs(jf[key] / truth - 1), 3)
        emit(
            "identify_paper_bag",
            wall,
            "s",
            fit_s=round(fit["seconds"], 2),
            worst_error_percent=max(errs.values()),
            errors_percent=errs,
            note="whole command: start, read the bag (joint topics), fit six joints; target <= 10 s",
            target_s=10,
        )


def trajectory() -> None:
    """The driver's trajectory follower: checking a trajectory (off the servo loop) and the set-point
    a servo cycle samples, against the number of points."""
    from vs6577_common import cdr
    from vs6577_driver.joint_trajectory import NS, join, prepare

    home = np.array(kin.VS6577.home)
    for n in (100, 2_000, 20_000):
        t = np.arange(1, n + 1) * (10.0 / n)  # 10 s, as the hostile example
        # from rest to rest: every joint 0.3 rad along a half cosine
        q = home + 0.3 * (1 - np.cos(np.pi * t[:, None] / 10.0)) / 2 * np.ones(6)
        raw = _trajectory_cdr(t, q)
        t0 = time.perf_counter()
        _stamp, names, count, off = cdr.joint_trajectory_head(raw)
        times, pos, vel, acc = cdr.joint_trajectory_points(raw, count, off)
        t1 = time.perf_counter()
        prep = prepare(names, times, pos, vel, kin.VS6577, acc, max_points=n)
        t2 = time.perf_counter()
        plan = join(prep, q[0], [0.0] * 6, 0, kin.VS6577)
        t2b = time.perf_counter()
        emit(f"trajectory_read_{n}", 1e3 * (t1 - t0), "ms", points=n, where="planner thread")
        emit(f"trajectory_check_{n}", 1e3 * (t2 - t1), "ms", points=n, where="planner thread")
        emit(f"trajectory_join_{n}", 1e3 * (t2b - t2), "ms", points=n, where="servo cycle, once at the start")
        step = NS // 1024
        stamps = list(range(0, round(10 * NS), step))
        t3 = time.perf_counter()
        for s_ in stamps:
            plan.sample(s_)
        per = (time.perf_counter() - t3) / len(stamps) * 1e6
        emit(f"trajectory_sample_{n}", per, "us", points=n, where="servo cycle, time moving forward")
        rng = np.random.default_rng(1)
        jumps = rng.integers(0, round(10 * NS), 20_000).tolist()
        t4 = time.perf_counter()
        for s_ in jumps:
            plan.sample(s_)
        emit(f"trajectory_sample_random_{n}", (time.perf_counter() - t4) / len(jumps) * 1e6, "us", points=n)


def feedforward() -> None:
    """What the driver does per streamed command with feedforward on: shape it (``StreamShaper``,
    for the emulated robot's servo on a controller link) and hold it inside the limits
    (``Saturator``), on the short profile's joint stream at 1024 Hz."""
    from vs6577_driver.feedforward import StreamShaper, stream_shaping
    from vs6577_driver.saturation import Saturator
    from vs6577_driver.servo_params import load_servo_file

    servo = load_servo_file(Path(__file__).resolve().parent.parent / "config" / "robot_servo_example.yaml")
    traj = reference.generate(reference.profile("short"))
    stamps = (10**9 + np.round(traj.t * 1e9).astype(np.int64)).tolist()
    rows = traj.q.tolist()
    rounds: dict[str, list[float]] = {"shape": [], "shape_filtered": [], "hold": []}
    for _ in range(5):
        # with the reference filtered at 20 Hz (feedforward_filter_hz), whose taps reach 28 samples either side
        filtered = StreamShaper(stream_shaping(servo, 1 / 1024, 0.03, link=True, filter_hz=20.0))
        t0 = time.perf_counter()
        for s_, q in zip(stamps, rows):
            filtered.push(s_, q)
        rounds["shape_filtered"].append((time.perf_counter() - t0) / len(rows) * 1e6)
        shaper = StreamShaper(stream_shaping(servo, 1 / 1024, 0.03, link=True))
        t0 = time.perf_counter()
        shaped = [c for s_, q in zip(stamps, rows) for c in shaper.push(s_, q)]
        rounds["shape"].append((time.perf_counter() - t0) / len(rows) * 1e6)
        sat = Saturator(servo)
        t0 = time.perf_counter()
        for s_, u in shaped:
            sat.push(s_, u)
        rounds["hold"].append((time.perf_counter() - t0) / len(shaped) * 1e6)
    n = len(rows)
    emit("feedforward_shape_per_command", statistics.median(rounds["shape"]), "us", commands=n, rounds=5)
    emit("feedforward_shape_filtered_per_command", statistics.median(rounds["shape_filtered"]), "us", filter_hz=20.0)
    emit("feedforward_hold_per_command", statistics.median(rounds["hold"]), "us", commands=n, held=sat.samples)


def _trajectory_cdr(t: np.ndarray, q: np.ndarray) -> bytes:
    from builtin_interfaces.msg import Duration
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=[f"joint_{i}" for i in range(1, 7)])
    msg.points = [
        JointTrajectoryPoint(positions=list(qk), time_from_start=Duration(sec=int(tk), nanosec=round((tk % 1) * 1e9)))
        for tk, qk in zip(t.tolist(), q.tolist())
    ]
    return bytes(serialize_message(msg))


GROUPS: dict[str, Callable[[], None]] = {
    "kinematics": kinematics,
    "trajectory": trajectory,
    "analysis": analysis,
    "bcap": bcap,
    "identify": identify,
    "feedforward": feedforward,
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("groups", nargs="*", choices=[*sorted(GROUPS), []], help="groups to run (default: all)")
    args = ap.parse_args(argv)
    emit(
        "machine",
        float(__import__("os").cpu_count() or 0),
        "cpus",
        python=platform.python_version(),
        numpy=np.__version__,
    )
    for name in args.groups or list(GROUPS):
        GROUPS[name]()
    return 0


if __name__ == "__main__":
    sys.exit(main())
