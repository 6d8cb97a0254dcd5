"""The ROS pipeline at 1024 Hz against its floor: CPU, lost samples, latency.

    .venv/bin/python benchmarks/pipeline.py [--seconds 40] [--load N] [--runs bare5,bare1,project5,project1]
                                            [--repeat N]

In one run, one after the other on an isolated domain:
  bare5     five bare rclpy processes of the same topology, types, QoS, executor and rate
            doing no work (benchmarks/bare_chain.py): the floor of five processes
  bare1     the same five bare nodes in one process and executor
  project5  `vs6577 experiment --processes`: the five nodes in five processes
  project1  `vs6577 experiment` (its default): the same five nodes in one process
Each project run is the short profile stretched to --seconds; its bag stores every message with
its receive time, so latency = receive time - header stamp. CPU is user + system of every
node process while the trajectory (or the bare source) streams, in % of one core; the ratios
project/bare are the figures to quote; with --repeat N the sequence runs N times and each ratio
is the median of its per-round ratios. --load N runs N CPU-bound processes beside everything
(ended with the benchmark). Prints JSON records.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader

from vs6577_common import cdr
from vs6577_eval import experiment
from vs6577_eval.experiment.processes import process_cpu_s

TOPICS = ("/reference_pose", "/joint_command", "/joint_states", "/fk_pose")
# receipt - stamp spans one DDS hop on these (the project's command and fk_pose carry an upstream stamp)
ONE_HOP = ("reference_pose", "joint_states")
HERE = Path(__file__).resolve().parent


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


def bare_run(one_process: bool, seconds: float, rate: float, env: dict[str, str], tmp: Path) -> dict:
    """The bare chain: CPU of its processes while the source streams, the sink's counts and latencies."""
    count = round(seconds * rate)
    out = tmp / ("bare1.json" if one_process else "bare5.json")
    roles = ("all",) if one_process else ("sink", "fk", "driver", "ik", "source")
    procs: dict[str, subprocess.Popen] = {}
    parent = os.getpid()
    try:
        for r in roles:
            cmd = [sys.executable, str(HERE / "bare_chain.py"), "--role", r, "--count", str(count), "--rate", str(rate)]
            if r in ("sink", "all"):
                cmd += ["--out", str(out)]
            procs[r] = subprocess.Popen(
                cmd,
                env=env,
                stdout=subprocess.PIPE if r in ("source", "all") else subprocess.DEVNULL,
                text=True,
                preexec_fn=lambda: experiment.die_with_parent(parent),
            )
        src = procs["all" if one_process else "source"]
        assert src.stdout is not None
        if src.stdout.readline().strip() != "start":
            raise RuntimeError("the bare chain did not start")
        cpu0 = {r: process_cpu_s(p.pid) or 0.0 for r, p in procs.items()}
        t0 = time.time()
        if src.stdout.readline().strip() != "done":
            raise RuntimeError("the bare source did not finish")
        wall = time.time() - t0
        cpu = {r: (process_cpu_s(p.pid) or 0.0) - cpu0[r] for r, p in procs.items()}
        time.sleep(0.5)  # the last messages reach the sink
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    lat = json.loads(out.read_text())
    res: dict = {"cpu_pct": {r: 100.0 * c / wall for r, c in cpu.items()}, "samples": count}
    res["lost"] = {t: count - len(v) for t, v in lat.items()}
    res["latency_ms"] = {
        t: {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)), "max": float(max(v))}
        for t, v in lat.items()
        if v
    }
    return res


def project_run(one_process: bool, seconds: float, rate: float, env: dict[str, str], tmp: Path, keep: str) -> dict:
    trans = 5.0
    circle = max(1.0, seconds - 2 * trans)
    # lead_s 0: each sample goes out at its stamp, so receipt - stamp is the transport latency
    tp = {"transition_s": trans, "circle_s": circle, "return_s": trans, "rate_hz": rate, "lead_s": 0.0}
    name = "project1" if one_process else "project5"
    out = Path(keep) / name if keep else tmp / name
    rep = experiment.run(
        experiment.Settings(
            out_dir=out,
            profile="short",
            overrides={"trajectory_publisher": tp, "driver": {"rate_hz": rate}},
            env=env,
            quiet=True,
            one_process=one_process,
        ),
        plots_too=False,
    )
    expected = round((2 * trans + circle) * rate) + 1
    res = analyse(out / "bag", rate)
    res["lost"]["reference_pose"] = expected - res["samples"]
    wall = rep["runner"]["wall_s"]
    res["cpu_pct"] = {n: 100.0 * c / wall for n, c in sorted(rep["runner"]["cpu_s"].items())}
    res["circle_rmse_3d_mm"] = 1e3 * rep["phases"]["circle"]["rmse_m"]["3d"]
    res["run"] = rep["run"]
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=40.0, help="streaming time of each run (default 40)")
    ap.add_argument("--rate", type=float, default=1024.0)
    ap.add_argument("--runs", default="bare5,bare1,project5,project1", help="which runs, comma-separated")
    ap.add_argument("--load", type=int, default=0, help="CPU-bound processes beside the runs (default 0)")
    ap.add_argument("--executor", default="events", choices=("events", "single", "multi"))
    ap.add_argument("--out", default="", help="keep the project runs here (default: a temporary directory)")
    ap.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="run the whole sequence this many times, one round after the other; each ratio is then "
        "taken per round (a noisy neighbour slows both runs of a round alike) and their median printed",
    )
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error(f"--repeat must be at least 1, got {args.repeat}")
    runs = [r for r in args.runs.split(",") if r]
    bad = set(runs) - {"bare5", "bare1", "project5", "project1"}
    if bad:
        ap.error(f"--runs: unknown {sorted(bad)}; choose from bare5, bare1, project5, project1")
    env = dict(os.environ, VS6577_EXECUTOR=args.executor, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env["ROS_DOMAIN_ID"] = env.get("VS6577_BENCH_DOMAIN", str(200 + os.getpid() % 30))
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    tmp = Path(tempfile.mkdtemp(prefix="vs6577_bench_"))
    parent = os.getpid()
    hogs = [
        subprocess.Popen(
            [sys.executable, "-c", "while True: pass"], preexec_fn=lambda: experiment.die_with_parent(parent)
        )
        for _ in range(args.load)
    ]
    tag = {"executor": args.executor, "rate_hz": args.rate, "seconds": args.seconds, "load": args.load}
    rounds: list[dict[str, dict]] = []
    try:
        for k in range(args.repeat):
            where = tmp / f"round{k}" if args.repeat > 1 else tmp  # each round's runs in their own directories
            where.mkdir(exist_ok=True)
            keep = str(Path(args.out) / f"round{k}") if args.out and args.repeat > 1 else args.out
            rounds.append(one_round(runs, args, env, where, keep, dict(tag, round=k) if args.repeat > 1 else tag))
        for proj, bare in (("project5", "bare5"), ("project1", "bare1"), ("project1", "bare5")):
            ratios = [cpu_total(rd[proj]) / cpu_total(rd[bare]) for rd in rounds if proj in rd and bare in rd]
            if ratios:
                target = {"bare5": "<= 1.1", "bare1": "<= 1.3"}[bare] if proj[-1] == bare[-1] else ""
                per_round = {"per_round": [round(x, 4) for x in ratios]} if len(ratios) > 1 else {}
                emit(f"{proj}_cpu_over_{bare}", statistics.median(ratios), "x", target=target, **per_round, **tag)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    return 0


def cpu_total(res: dict) -> float:
    return float(sum(res["cpu_pct"].values()))


def one_round(
    runs: list[str], args: argparse.Namespace, env: dict[str, str], tmp: Path, keep: str, tag: dict
) -> dict[str, dict]:
    results: dict[str, dict] = {}
    for r in runs:
        if r.startswith("bare"):
            results[r] = bare_run(r == "bare1", args.seconds, args.rate, env, tmp)
        else:
            results[r] = project_run(r == "project1", args.seconds, args.rate, env, tmp, keep)
        res = results[r]
        emit(
            f"{r}_cpu",
            cpu_total(res),
            "% of one core",
            per_process={k: round(v, 1) for k, v in res["cpu_pct"].items()},
            **tag,
        )
        emit(f"{r}_lost", sum(v for v in res["lost"].values()), "samples", per_topic=res["lost"], **tag)
        lat = res["latency_ms"]
        hop = max(lat[t]["p99"] for t in ONE_HOP if t in lat)
        emit(f"{r}_hop_latency_p99", hop, "ms", topics=list(ONE_HOP), **tag)
        for t, q in lat.items():
            emit(f"{r}_latency_{t}_p99", q["p99"], "ms", p50=round(q["p50"], 3), max=round(q["max"], 2), **tag)
        if "ref_to_fk_ms" in res:
            q = res["ref_to_fk_ms"]
            emit(f"{r}_ref_to_fk_latency_p99", q["p99"], "ms", max=round(q["max"], 2), **tag)
        if "run" in res:
            run = res["run"]
            emit(f"{r}_circle_rmse_3d", res["circle_rmse_3d_mm"], "mm", **tag)
            emit(f"{r}_run_valid", int(run["valid"]), "bool", reasons=run["reasons"], **tag)
    return results


if __name__ == "__main__":
    sys.exit(main())
