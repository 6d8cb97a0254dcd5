"""`vs6577 learn`: iterative learning offline - the path run again and again, each run's error
correcting the next run's commands; the correction, a convergence table and plot."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from .common import command_delay_arg, load_reference, profile_args


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser("learn", help="iterative learning offline: a per-sample joint correction, run after run")
    profile_args(sp)
    sp.add_argument("--iterations", type=int, default=5, metavar="N", help="runs after the first (default 5)")
    sp.add_argument("--servo", metavar="FILE", help="the servo the runs use (a servo YAML; default the driver's)")
    sp.add_argument("--model", metavar="FILE", help="the servo model the update inverts (default the driver's)")
    sp.add_argument("--gain", type=float, default=1.0, help="learning gain (default 1)")
    sp.add_argument("--q-cutoff", type=float, default=10.0, metavar="HZ", help="Q-filter cutoff (default 10 Hz)")
    sp.add_argument("--no-feedforward", action="store_true", help="start from unshaped commands")
    command_delay_arg(sp)
    sp.add_argument("--out", required=True, help="output directory")
    return sp


def run(args: argparse.Namespace) -> int:
    from vs6577_driver.servo_params import ServoParams, load_servo_file

    from .. import learn

    if not 1 <= args.iterations <= 100:
        raise ValueError(f"--iterations takes 1 to 100, got {args.iterations}")
    if not 0.0 < args.gain <= 2.0:
        raise ValueError(f"--gain must be in (0, 2], got {args.gain}")
    if not 0.1 <= args.q_cutoff <= 500.0:
        raise ValueError(f"--q-cutoff must be in [0.1, 500] Hz, got {args.q_cutoff}")
    traj = load_reference(args)
    s = learn.LearnSettings(
        iterations=args.iterations,
        gain=args.gain,
        q_cutoff_hz=args.q_cutoff,
        model=load_servo_file(args.model) if args.model else ServoParams(),
        robot=load_servo_file(args.servo) if args.servo else ServoParams(),
        command_delay_s=args.command_delay_s,
        feedforward=not args.no_feedforward,
    )
    t0 = time.perf_counter()
    result = learn.learn(traj, s)
    files = learn.save(Path(args.out), traj, result, s)
    print(learn.table(result.history))
    print(f"{result.stopped}; the correction of run {result.best} kept ({time.perf_counter() - t0:.1f} s)")
    print("\n".join(str(f) for f in files))
    return 0
