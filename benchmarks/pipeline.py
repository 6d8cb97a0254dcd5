"""The ROS pipeline at 1024 Hz: lost samples per hop, latency, CPU per node.

    .venv/bin/python benchmarks/pipeline.py [--seconds 60] [--executor events|single]

Runs `vs6577 experiment` (five node processes over DDS, an isolated domain) with
the short profile stretched to --seconds, then reads the bag: the evaluator
stores every message with its receive time, so latency = receive time - header
stamp, as seen by a subscriber in another process. Prints JSON records.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader

from vs6577_eval.bag import cdr
from vs6577_eval.nodes import runner as experiment

TOPICS = ("/reference_pose", "/joint_command", "/joint_states", "/fk_pose")


def emit(name: str, value: float, unit: str, **extra: object) -> None:
    print(json.dumps({"name": name, "value": round(float(value), 4), "unit": unit, **extra}), flush=True)


def analyse(bag: Path, rate_hz: float) -> dict:
    rx: dict[str, list[tuple[int, int]]] = {t: [] for t in TOPICS}
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic in TOPICS]
        for conn, t_rx, raw in reader.messages(connections=conns):
            rx[conn.topic].append((t_rx, cdr.stamp_ns(raw)))
    a = {t: np.array(sorted(v, key=lambda r: r[1]), dtype=np.int64) for t, v in rx.items()}
    ref = a["/reference_pose"]
    t_first, t_last = ref[0, 1], ref[-1, 1]
    n_expected = len(ref)  # checked against the trajectory's own sample count below
    period = 1e9 / rate_hz
    res: dict = {"samples": n_expected}
    # loss per hop, inside the trajectory's time span
    js = a["/joint_states"]
    js_in = js[(js[:, 1] >= t_first) & (js[:, 1] <= t_last)]
    expected_cycles = round((t_last - t_first) / period)
    fk = a["/fk_pose"]
    fk_stamps = set(fk[:, 1].tolist())
    res["lost"] = {
        "reference_pose": None,  # filled by the caller from the trajectory's sample count
        "joint_command": int(len(ref) - len(a["/joint_command"])),
        "joint_states": int(max(0, expected_cycles - len(js_in))),
        "fk_pose": int(sum(1 for s in js_in[:, 1].tolist() if s not in fk_stamps)),
    }
    res["latency_ms"] = {}
    for t in TOPICS:
        lat = (a[t][:, 0] - a[t][:, 1]) / 1e6
        if t == "/joint_states" or t == "/fk_pose":
            m = (a[t][:, 1] >= t_first) & (a[t][:, 1] <= t_last)
            lat = lat[m]
        res["latency_ms"][t.strip("/")] = {
            "p50": float(np.percentile(lat, 50)),
            "p99": float(np.percentile(lat, 99)),
            "max": float(lat.max()),
        }
    # reference -> fk_pose: for each fk_pose (stamp = servo cycle t), the newest reference
    # sample whose command had arrived by t; latency = fk_pose receipt - that reference's stamp.
    cmd = a["/joint_command"][np.argsort(a["/joint_command"][:, 0])]
    fk_in = fk[(fk[:, 1] >= t_first + 100_000_000) & (fk[:, 1] <= t_last)]
    idx = np.searchsorted(cmd[:, 0], fk_in[:, 1], side="right") - 1
    ok = idx >= 0
    newest_ref_stamp = np.maximum.accumulate(cmd[:, 1])[idx[ok]]
    e2e = (fk_in[ok, 0] - newest_ref_stamp) / 1e6
    res["ref_to_fk_ms"] = {
        "p50": float(np.percentile(e2e, 50)),
        "p99": float(np.percentile(e2e, 99)),
        "max": float(e2e.max()),
    }
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="trajectory duration (default 60)")
    ap.add_argument("--rate", type=float, default=1024.0)
    ap.add_argument("--executor", default="events", choices=("events", "single", "multi"))
    ap.add_argument("--out", help="keep the run here (default: a temporary directory)")
    args = ap.parse_args(argv)
    env = dict(os.environ, VS6577_EXECUTOR=args.executor, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env["ROS_DOMAIN_ID"] = env.get("VS6577_BENCH_DOMAIN", str(200 + os.getpid() % 30))
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    trans = 5.0
    circle = max(1.0, args.seconds - 2 * trans)
    # lead_s 0: each sample goes out at its stamp, so receipt - stamp is the transport latency
    tp = {"transition_s": trans, "circle_s": circle, "return_s": trans, "rate_hz": args.rate, "lead_s": 0.0}
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="vs6577_bench_")) / "run"
    rep = experiment.run(
        experiment.Settings(
            out_dir=out,
            profile="short",
            overrides={"trajectory_publisher": tp, "driver": {"rate_hz": args.rate}},
            env=env,
            quiet=True,
        ),
        plots_too=False,
    )
    expected = round((2 * trans + circle) * args.rate) + 1
    res = analyse(out / "bag", args.rate)
    res["lost"]["reference_pose"] = expected - res["samples"]
    tag = {"executor": args.executor, "rate_hz": args.rate, "seconds": 2 * trans + circle}
    for hop, n in res["lost"].items():
        emit(f"pipeline_lost_{hop}", n, "samples", **tag)
    for hop, q in res["latency_ms"].items():
        emit(f"pipeline_latency_{hop}_p50", q["p50"], "ms", **tag)
        emit(f"pipeline_latency_{hop}_p99", q["p99"], "ms", **tag)
    emit("pipeline_ref_to_fk_latency_p50", res["ref_to_fk_ms"]["p50"], "ms", **tag)
    emit(
        "pipeline_ref_to_fk_latency_p99",
        res["ref_to_fk_ms"]["p99"],
        "ms",
        max=round(res["ref_to_fk_ms"]["max"], 2),
        **tag,
    )
    wall = rep["runner"]["wall_s"]
    for node, cpu in sorted(rep["runner"]["cpu_s"].items()):
        emit(f"pipeline_cpu_{node}", 100.0 * cpu / wall, "% of one core", **tag)
    emit("pipeline_circle_rmse_3d", 1e3 * rep["phases"]["circle"]["rmse_m"]["3d"], "mm", **tag)
    run = rep["run"]
    emit("pipeline_run_valid", int(run["valid"]), "bool", reasons=run["reasons"], **tag)
    return 0


if __name__ == "__main__":
    sys.exit(main())
