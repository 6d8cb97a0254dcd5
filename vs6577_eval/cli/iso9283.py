"""`vs6577 iso9283`: the ISO 9283 path and pose tests in the largest (or a given) test cube."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from ..iso9283.run import TESTS
from .common import command_delay_arg, emulator_link, parse_set


def _triple(text: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z in metres, got {text!r}") from None
    return (x, y, z)


def _speeds(text: str) -> list[float]:
    try:
        out = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected percentages such as 10,50,100, got {text!r}") from None
    if not out or any(not 0.0 < v <= 100.0 for v in out):
        raise argparse.ArgumentTypeError(f"each speed is a percentage in (0, 100], got {text!r}")
    return out


def _tests(text: str) -> list[str]:
    out = [v for v in text.split(",") if v]
    wrong = sorted(set(out) - set(TESTS))
    if not out or wrong:
        raise argparse.ArgumentTypeError(f"choose from {','.join(TESTS)}, got {text!r}")
    return out


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser("iso9283", help="ISO 9283 path and pose tests (AT_p, RT_p, CR, CO, AV, RV, FV, AP, RP) offline")
    sp.add_argument(
        "--cube-center", type=_triple, metavar="X,Y,Z", help="the test cube's centre (m); default: the largest"
    )
    sp.add_argument("--cube-size", type=float, metavar="S", help="its edge (m), with --cube-center")
    sp.add_argument(
        "--speeds",
        type=_speeds,
        default=[10.0, 50.0, 100.0],
        metavar="P,P,P",
        help="path speeds in %% of --rated-speed (default 10,50,100)",
    )
    sp.add_argument(
        "--rated-speed", type=float, default=0.2, metavar="V", help="100 %% path speed in m/s (default 0.2)"
    )
    sp.add_argument("--repeat", type=int, default=5, metavar="N", help="runs of each path and of the poses (default 5)")
    sp.add_argument("--servo", metavar="FILE", help="servo YAML (`vs6577 identify` writes one); default the driver's")
    sp.add_argument(
        "--noise",
        type=float,
        default=None,
        metavar="RAD",
        help="measurement noise of the simulated servo (rad, each run its own seed), for a repeatability",
    )
    command_delay_arg(sp)
    sp.add_argument(
        "--ros", action="store_true", help="run each path over ROS as `vs6577 experiment --path` does (minutes a run)"
    )
    sp.add_argument(
        "--emulator",
        type=emulator_link,
        metavar="LINK",
        help="over ROS, the driver against the controller emulator: tcp, udp or a baud rate",
    )
    sp.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="over ROS, a node parameter (repeatable; driver.mode=serial driver.port=udp://HOST:5007 runs the arm)",
    )
    sp.add_argument(
        "--tests",
        type=_tests,
        default=list(TESTS),
        metavar="T,T",
        help=f"which tests (default all: {','.join(TESTS)})",
    )
    sp.add_argument("--out", required=True, help="output directory: report.json, report.md and the path files")
    sp.add_argument("--json", action="store_true", help="also print the report as JSON")
    return sp


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from vs6577_driver.servo_params import ServoParams, load_servo_file

    from ..iso9283 import cube as cubes
    from ..iso9283.run import IsoRunError, Offline, OverRos, Runner, table
    from ..iso9283.run import run as run_tests
    from ..outfile import write_text

    if args.repeat < 2:
        raise ValueError(f"--repeat takes at least 2 runs (a repeatability needs two), got {args.repeat}")
    if (args.cube_center is None) != (args.cube_size is None):
        raise ValueError("give --cube-center and --cube-size together, or neither (the largest cube is found)")
    if not 0.0 < args.rated_speed <= 2.0:
        raise ValueError(f"--rated-speed must be in (0, 2] m/s, got {args.rated_speed}")
    out = Path(args.out)
    runner: Runner
    if args.ros or args.emulator or args.set:
        from .. import experiment

        if args.servo:
            raise ValueError("--servo is for offline runs; over ROS set the driver's servo with its parameters")
        try:
            overrides = experiment.check_overrides(parse_set(args.set))
        except experiment.SettingsError as exc:
            print(f"vs6577 iso9283: {exc}", file=sys.stderr)
            return 2
        link = args.emulator or overrides.get("driver", {}).get("mode", "sim")
        runner, label = OverRos(out, args.emulator or "", args.noise or 0.0, overrides), f"over ROS, {link}"
    else:
        servo = load_servo_file(args.servo) if args.servo else ServoParams()
        if args.noise is not None:
            servo = replace(servo, noise_rad=args.noise)
        runner, label = Offline(servo, args.command_delay_s), "offline"
    t0 = time.perf_counter()
    if args.cube_center is None:
        cube = cubes.largest_cube()
        print(f"the largest test cube (tool down): centre {cube.centre} m, edge {cube.size:.3f} m")
    else:
        cube = cubes.Cube(args.cube_center, args.cube_size)
        if not cube.reachable():
            raise ValueError(
                f"the cube at {args.cube_center} with edge {args.cube_size} m leaves the reachable space (tool down, "
                "the wrist 5 deg clear of its singularity); leave both options out to find the largest"
            )
    try:
        report = run_tests(cube, args.speeds, args.rated_speed, args.repeat, out, runner, args.tests, label)
    except IsoRunError as exc:
        print(f"vs6577 iso9283: {exc}; no figures", file=sys.stderr)
        return 3
    text = table(report)
    write_text(out / "report.json", json.dumps(report, indent=2))
    write_text(out / "report.md", f"# ISO 9283 path and pose tests ({label})\n\n" + text)
    print(text)
    print(
        f"{len(report['paths'])} paths{' and the poses' if 'poses' in report else ''}, {args.repeat} runs each, "
        f"in {time.perf_counter() - t0:.1f} s; "
        f"report: {out / 'report.md'}"
    )
    if args.json:
        print(json.dumps(report))
    return 0
