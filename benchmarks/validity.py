"""How often a run is valid: `vs6577 experiment` (1024 Hz, the experiment config) run N times.

    .venv/bin/python benchmarks/validity.py [--runs 10] [--seconds 30] [--load K] [--processes] [--stall NODE]

Each run is the CLI in a subprocess, as a user starts it, in its own DDS domain: its default
deployment (the five nodes in one process), or with --processes one process per node. --load K
runs K CPU-bound processes beside it; --stall NODE stops that node's process with SIGSTOP
for 0.5 s one second into the circle, then SIGCONT (trajectory_publisher, ik_solver,
driver, fk_publisher, rmse_evaluator or any: these imply --processes; experiment_nodes: the
one process). Prints one JSON record per run and a summary.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from vs6577_common import topics
from vs6577_eval.experiment import die_with_parent

NODES = topics.NODES  # executable -> module, matched in each process's command line
ONE_NAME, ONE_MODULE = topics.ONE_PROCESS


def emit(name: str, value: float, unit: str, **extra: object) -> None:
    print(json.dumps({"name": name, "value": value, "unit": unit, **extra}), flush=True)


def node_pid(cli_pid: int, module: str) -> int | None:
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            if ppid == cli_pid and module in (d / "cmdline").read_text():
                return int(d.name)
        except (OSError, ValueError, IndexError):
            pass
    return None


def one_run(out: Path, seconds: float, stall: str | None, domain: int, processes: bool) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    trans = min(5.0, seconds / 6)
    cmd = [
        sys.executable,
        "-m",
        "vs6577_eval.cli",
        "experiment",
        "--out",
        str(out),
        "--no-plots",
        "--set",
        f"trajectory_publisher.transition_s={trans}",
        "--set",
        f"trajectory_publisher.return_s={trans}",
        "--set",
        f"trajectory_publisher.circle_s={seconds - 2 * trans}",
        "--processes" if processes else "--one-process",
    ]
    me = os.getpid()
    p = subprocess.Popen(
        cmd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=lambda: die_with_parent(me),
    )
    assert p.stdout is not None
    stalled = None
    try:
        for line in p.stdout:
            if stall and "phase: circle" in line and stalled is None:
                time.sleep(1.0)
                name = random.choice(list(NODES)) if stall == "any" else stall
                stalled = node_pid(p.pid, ONE_MODULE if name == ONE_NAME else NODES[name])
                if stalled:
                    os.kill(stalled, signal.SIGSTOP)
                    time.sleep(0.5)
                    os.kill(stalled, signal.SIGCONT)
        code = p.wait(600)
    finally:
        if p.poll() is None:
            p.kill()
    rep = json.loads((out / "report.json").read_text()) if (out / "report.json").exists() else {}
    run = rep.get("run", {})
    late = run.get("late_commands") or {}
    return {
        "exit": code,
        "valid": run.get("valid"),
        "reasons": run.get("reasons"),
        "late_count": late.get("count"),
        "late_max_ms": late.get("max_ms"),
        "delivery_max_ms": run.get("delivery_max_ms"),
        "circle_rmse_3d_mm": round(1e3 * rep["phases"]["circle"]["rmse_m"]["3d"], 4) if rep.get("phases") else None,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=30.0, help="trajectory length (default 30: the short profile)")
    ap.add_argument("--load", type=int, default=0, help="CPU-bound processes beside the runs")
    ap.add_argument("--processes", action="store_true", help="one process per node (the CLI's --processes)")
    ap.add_argument(
        "--stall", choices=(*NODES, "any", ONE_NAME), help="SIGSTOP this node's process for 0.5 s mid-circle"
    )
    args = ap.parse_args(argv)
    if args.stall == ONE_NAME and args.processes:
        ap.error(f"--stall {ONE_NAME} is the one-process deployment; drop --processes")
    processes = args.processes or (args.stall is not None and args.stall != ONE_NAME)
    me = os.getpid()
    hogs = [
        subprocess.Popen([sys.executable, "-c", "while True: pass"], preexec_fn=lambda: die_with_parent(me))
        for _ in range(args.load)
    ]
    tag = {"seconds": args.seconds, "load": args.load, "stall": args.stall, "processes": processes}
    valid = 0
    try:
        with tempfile.TemporaryDirectory(prefix="vs6577_validity_") as tmp:
            for i in range(args.runs):
                r = one_run(Path(tmp) / f"run{i}", args.seconds, args.stall, 150 + (os.getpid() + i) % 60, processes)
                valid += bool(r["valid"])
                emit("validity_run", bool(r["valid"]), "valid", run=i, **tag, **r)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    emit("validity_valid_runs", valid, f"of {args.runs}", **tag)
    return 0


if __name__ == "__main__":
    sys.exit(main())
