"""`vs6577 offline`: the experiment without ROS (the numpy pipeline), printing the RMSE table."""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from .common import command_delay, command_delay_arg, feedforward_filter_arg, load_reference, profile_args


class _Deprecated(argparse.Action):
    """An old spelling of an option: it still works, and says which one replaced it."""

    def __call__(self, parser: Any, namespace: Any, values: Any, option_string: Any = None) -> None:
        print(f"vs6577 offline: {option_string} is deprecated: write --command-delay", file=sys.stderr)
        setattr(namespace, self.dest, values)


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser("offline", help="the same experiment without ROS (numpy pipeline), printing the RMSE table")
    profile_args(sp)
    sp.add_argument("--no-lag", action="store_true", help="skip the lag estimation (faster)")
    command_delay_arg(sp)
    sp.add_argument("--latency", dest="command_delay_s", type=command_delay, action=_Deprecated, help=argparse.SUPPRESS)
    sp.add_argument(
        "--servo", metavar="FILE", help="servo YAML (as the driver's servo_config; `vs6577 identify --out` writes one)"
    )
    sp.add_argument(
        "--feedforward",
        metavar="FILE|own",
        help="shape the commands for a servo model (a servo YAML as `vs6577 identify` writes, or own: the servo "
        "this run simulates) so that its output follows the reference",
    )
    feedforward_filter_arg(sp, "")
    sp.add_argument("--correction", metavar="FILE", help="add a learned correction (`vs6577 learn` writes it)")
    sp.add_argument("--json", action="store_true", help="also print the per-phase figures as JSON")
    return sp


def run(args: argparse.Namespace) -> int:
    from .. import offline, report

    traj = load_reference(args)
    t0 = time.perf_counter()
    from vs6577_driver.servo_params import ServoParams, load_servo_file

    # ServoConfigError and FeedforwardError are ValueErrors: one line, exit 2
    servo = load_servo_file(args.servo) if args.servo else ServoParams()
    ff = None
    if args.feedforward_filter_hz and not args.feedforward:
        raise ValueError("--feedforward-filter smooths the reference the feedforward inverts: it needs --feedforward")
    if args.feedforward:
        ff = servo if args.feedforward == "own" else load_servo_file(args.feedforward)
    correction, cutoff = None, args.feedforward_filter_hz
    if args.correction:
        from ..learn import load_correction

        correction, learned_on, cutoff = load_correction(args.correction, traj)
        if args.feedforward:
            raise ValueError("--correction brings the shaping it was learned with; leave --feedforward out")
        ff = learned_on
    res = offline.run(
        traj,
        servo=servo,
        command_delay_s=args.command_delay_s,
        estimate_lags=not args.no_lag,
        feedforward=ff,
        feedforward_filter_hz=cutoff,
        correction=correction,
    )
    print(report.table(res.report))  # with where the commands saturated, if they did
    print(
        f"offline pipeline: {len(res.trajectory)} reference samples, {len(res.out_t)} servo cycles in "
        f"{time.perf_counter() - t0:.2f} s"
    )
    if args.json:
        print(json.dumps(res.report["phases"]))
    return 0
