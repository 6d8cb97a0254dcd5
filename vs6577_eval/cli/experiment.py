"""`vs6577 experiment`: the paper's experiment over DDS, once or --repeat N times."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .common import (
    emulator_args,
    feedforward_filter_arg,
    load_reference,
    parse_set,
    profile_args,
    run_name,
    runner_call,
    utf8_path,
)


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser("experiment", help="run the paper's experiment: five nodes over DDS, bag + report + plots")
    profile_args(sp)
    sp.add_argument(
        "--feedforward",
        metavar="FILE|own",
        help="the driver shapes the commands for a servo model so that its output follows the reference: a servo "
        "YAML (with --emulator, `vs6577 identify`'s of an earlier run on it), or own (sim: its simulated servo); "
        "the driver's feedforward parameter",
    )
    feedforward_filter_arg(sp, "; the driver's feedforward_filter_hz")
    sp.add_argument(
        "--correction",
        metavar="FILE",
        help="add a learned joint correction (`vs6577 learn`'s correction.npz) to the commands; with the "
        "--feedforward it was learned on (the driver's correction parameter)",
    )
    sp.add_argument("--out", help="output directory (default out/experiment_<profile>_<time>)")
    sp.add_argument(
        "--set", action="append", default=[], metavar="NODE.PARAM=VALUE", help="override a node parameter (repeatable)"
    )
    sp.add_argument(
        "--settle", type=float, default=1.0, help="seconds to keep recording after the trajectory ends (default 1)"
    )
    emulator_args(sp, "drive the robot")
    sp.add_argument(
        "--repeat",
        type=int,
        default=1,
        metavar="N",
        help="run N times (OUT/run_i): mean ± 95%% CI and tracking accuracy and repeatability over them",
    )
    sp.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    how = sp.add_mutually_exclusive_group()
    how.add_argument(
        "--one-process",
        dest="one_process",
        action="store_true",
        default=None,
        help="the five nodes in one process and executor (experiment_nodes); the default, but with --emulator",
    )
    how.add_argument(
        "--processes",
        dest="one_process",
        action="store_false",
        help="each node in its own process (the default with --emulator: the serial driver's b-CAP worker "
        "never waits for the other nodes' Python)",
    )
    return sp


def one_process(args: argparse.Namespace) -> bool:
    """The deployment: one process unless --processes, or --emulator without --one-process (the
    serial driver keeps a process of its own). One process costs about a third of five on two
    cores (docs/benchmarks.md, "ROS pipeline")."""
    return not args.emulator if args.one_process is None else bool(args.one_process)


def run(args: argparse.Namespace) -> int:
    from datetime import datetime
    from pathlib import Path

    from .. import experiment

    traj = load_reference(args)  # refuse an unknown profile or a path that cannot run before starting anything
    out = Path(args.out) if args.out else Path("out") / f"experiment_{run_name(args)}_{datetime.now():%Y%m%d_%H%M%S}"
    utf8_path(out)
    given = parse_set(args.set)
    if args.emulator_servo and not args.emulator:
        raise ValueError("--emulator-servo is the emulated robot's servo: it needs --emulator")
    if args.feedforward == "own" and args.emulator:
        raise ValueError("--feedforward own is the simulated servo's model; with --emulator give identify's YAML")
    if args.emulator_servo:
        from vs6577_driver.servo_params import load_servo_file

        load_servo_file(args.emulator_servo)  # a bad file: one line, exit 2, before anything starts
    if args.feedforward:
        ff = args.feedforward if args.feedforward == "own" else str(Path(args.feedforward).resolve())
        given.setdefault("driver", {})["feedforward"] = ff
    if args.feedforward_filter_hz:
        if not args.feedforward:
            raise ValueError(
                "--feedforward-filter smooths the reference the feedforward inverts: it needs --feedforward"
            )
        given.setdefault("driver", {})["feedforward_filter_hz"] = args.feedforward_filter_hz
    if args.correction:
        _check_correction(args, traj)
        given.setdefault("driver", {})["correction"] = str(Path(args.correction).resolve())
    try:
        overrides = experiment.check_overrides(given)
    except experiment.SettingsError as exc:
        print(f"vs6577 experiment: {exc}", file=sys.stderr)
        return 2
    if args.repeat < 1:
        raise ValueError(f"--repeat takes a number of runs >= 1, got {args.repeat}")
    reps: list[dict[str, Any]] = []
    for i in range(args.repeat):
        settings = experiment.Settings(
            out_dir=out / f"run_{i + 1}" if args.repeat > 1 else out,
            profile=args.profile or ("" if args.path else "short"),
            path=str(Path(args.path).resolve()) if args.path else "",
            step=args.step,
            overrides=overrides,
            settle_s=args.settle,
            emulator=args.emulator,
            emulator_servo=str(Path(args.emulator_servo).resolve()) if args.emulator_servo else "",
            one_process=one_process(args),
        )
        rep, code = runner_call("experiment", lambda s=settings: experiment.run(s, plots_too=not args.no_plots))
        if rep is None:
            return code
        if experiment.interrupted(rep):
            done = f"; the {i} runs before it are summarised" if i > 1 else ""
            print(f"vs6577 experiment: interrupted during run {i + 1} of {args.repeat}: no more runs{done}")
            if i > 1:
                _print_summary(out, reps)
            return 3
        reps.append(rep)
    if args.repeat > 1:
        _print_summary(out, reps)
    # 3: a run finished but its figures cannot be trusted (the banner above says why)
    return 0 if all(rep["run"]["valid"] for rep in reps) else 3


def _print_summary(out: Any, reps: list[dict[str, Any]]) -> None:
    from .. import repeat

    summary, text = repeat.summarise(out, reps)
    n = len(reps)
    print(f"\nover the {n} runs, mean ± 95 % CI (mm):\n{text}")
    print(
        f"on the {summary['phase']} phase at equal times: tracking accuracy "
        f"{1e3 * summary['tracking_accuracy_m']:.4f} mm, "
        f"tracking repeatability {1e3 * summary['tracking_repeatability_m']:.4f} mm"
    )
    invalid = [i + 1 for i, rep in enumerate(reps) if not rep["run"]["valid"]]
    if invalid:
        print(f"runs {invalid} are INVALID (see their reports): their figures are in these statistics")
    print(f"summary: {out / 'repeat.json'}, {out / 'repeat.md'}")


def _check_correction(args: argparse.Namespace, traj: Any) -> None:
    """ValueError unless the correction was learned on this reference (traj) and --feedforward is
    the shaping it was learned on top of."""
    from vs6577_driver.correction import Correction
    from vs6577_driver.servo_params import ServoParams, load_servo_file

    c = Correction.load(args.correction)
    why = c.fits(traj.name, len(traj))
    if why:
        raise ValueError(f"{args.correction}: {why}")
    given = None
    if args.feedforward:
        given = ServoParams() if args.feedforward == "own" else load_servo_file(args.feedforward)
    learned_on = c.feedforward_servo()
    if given != learned_on:
        raise ValueError(
            f"the correction {args.correction} was learned on {c.shaping()}; give the --feedforward it was learned "
            "with" + (" (or none)" if learned_on is None else "")
        )
    if args.feedforward_filter_hz != c.feedforward_filter_hz:
        cut = c.feedforward_filter_hz
        raise ValueError(
            f"the correction {args.correction} was learned on {c.shaping()}; "
            + (f"give --feedforward-filter {cut:g}" if cut else "leave --feedforward-filter out")
        )
