"""`vs6577 virtual-to-real`: the paper's loop on the emulated robot: a robot run, its servo
identified, the simulation rerun with it, the two compared."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .. import reference
from .common import emulator_link, runner_call, utf8_path


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser(
        "virtual-to-real",
        help="the paper's loop: a run against the emulated robot, identify its servo, rerun the simulation, compare",
    )
    sp.add_argument(
        "--profile", default="short", choices=sorted(reference.PROFILES), help="timing profile (default: short)"
    )
    sp.add_argument(
        "--step", action="store_true", help="the paper's step reference in the point-to-point phases (default smooth)"
    )
    sp.add_argument(
        "--robot-servo",
        metavar="FILE",
        help="the emulated robot's servo YAML (default config/robot_servo_example.yaml)",
    )
    sp.add_argument(
        "--link",
        default="tcp",
        type=emulator_link,
        help="the robot side's link to the emulator: tcp (Ethernet slave mode, the default), udp, or a baud "
        "rate (serial, via-points)",
    )
    sp.add_argument("--out", default="out/virtual_to_real", help="output directory (default out/virtual_to_real)")
    sp.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    return sp


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .. import virtual_to_real
    from ..blas import one_blas_thread

    one_blas_thread()  # process-wide: this process fits
    reference.profile(args.profile)
    utf8_path(args.out)
    if args.robot_servo:
        from vs6577_driver.servo_params import load_servo_file

        load_servo_file(args.robot_servo)  # a bad file: one line, exit 2, before anything starts
    s = virtual_to_real.LoopSettings(
        out_dir=Path(args.out),
        profile=args.profile,
        step=args.step,
        robot_servo=args.robot_servo or "",
        link=args.link,
        plots=not args.no_plots,
    )
    try:
        res, code = runner_call("virtual-to-real", lambda: virtual_to_real.run(s))
    except (virtual_to_real.DisturbedRobotRunError, virtual_to_real.LoopInterruptedError) as exc:
        print(f"vs6577 virtual-to-real: {exc}", file=sys.stderr)
        return 3
    if res is None:
        return code
    return 0 if res[1] else 3
