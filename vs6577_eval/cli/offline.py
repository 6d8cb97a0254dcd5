"""`vs6577 offline`: the experiment without ROS (the numpy pipeline), printing the RMSE table."""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from .common import command_delay_arg, load_reference, profile_args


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
    sp.add_argument("--latency", dest="command_delay_s", type=float, action=_Deprecated, help=argparse.SUPPRESS)
    sp.add_argument(
        "--servo", metavar="FILE", help="servo YAML (as the driver's servo_config; `vs6577 identify --out` writes one)"
    )
    sp.add_argument("--json", action="store_true", help="also print the per-phase figures as JSON")
    return sp


def run(args: argparse.Namespace) -> int:
    from .. import offline, report

    traj = load_reference(args)
    t0 = time.perf_counter()
    servo = None
    if args.servo:
        from vs6577_driver.servo_params import load_servo_file

        servo = load_servo_file(args.servo)  # ServoConfigError is a ValueError: one line, exit 2
    res = offline.run(traj, servo=servo, command_delay_s=args.command_delay_s, estimate_lags=not args.no_lag)
    print(report.table(res.report))
    print(
        f"offline pipeline: {len(res.trajectory)} reference samples, {len(res.out_t)} servo cycles in "
        f"{time.perf_counter() - t0:.2f} s"
    )
    if args.json:
        print(json.dumps(res.report["phases"]))
    return 0
