"""`vs6577 learn`: iterative learning - the path run again and again, each run's error correcting
the next run's commands; the correction, a convergence table and plot. Offline (the default), or
each run a real ROS experiment (`--ros`: the simulated driver; `--emulator LINK`: the controller
emulator), learning from each run's bag as from a robot's."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from .common import (
    command_delay_arg,
    emulator_args,
    feedforward_filter_arg,
    load_reference,
    profile_args,
    runner_call,
)


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser("learn", help="iterative learning: a per-sample joint correction, run after run")
    profile_args(sp)
    sp.add_argument("--iterations", type=int, default=5, metavar="N", help="runs after the first (default 5)")
    sp.add_argument("--servo", metavar="FILE", help="the servo the runs use (a servo YAML; default the driver's)")
    sp.add_argument("--model", metavar="FILE", help="the servo model the update inverts (default the driver's)")
    sp.add_argument("--gain", type=float, default=1.0, help="learning gain (default 1)")
    sp.add_argument("--q-cutoff", type=float, default=10.0, metavar="HZ", help="Q-filter cutoff (default 10 Hz)")
    sp.add_argument("--no-feedforward", action="store_true", help="start from unshaped commands")
    feedforward_filter_arg(sp, "; the correction records it")
    command_delay_arg(sp)
    sp.add_argument("--ros", action="store_true", help="each run the ROS experiment on the simulated driver")
    emulator_args(sp, "each run the ROS experiment against the robot (--model: identify's model of a run on it)")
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
    if args.feedforward_filter_hz and args.no_feedforward:
        raise ValueError("--feedforward-filter smooths the reference the shaping inverts: leave out --no-feedforward")
    traj = load_reference(args)
    s = learn.LearnSettings(
        iterations=args.iterations,
        gain=args.gain,
        q_cutoff_hz=args.q_cutoff,
        model=load_servo_file(args.model) if args.model else ServoParams(),
        robot=load_servo_file(args.servo) if args.servo else ServoParams(),
        command_delay_s=args.command_delay_s,
        feedforward=not args.no_feedforward,
        feedforward_filter_hz=args.feedforward_filter_hz,
    )
    t0 = time.perf_counter()
    if args.ros and args.emulator:
        raise ValueError("--ros runs the simulated driver, --emulator the emulated robot: give one")
    if args.ros or args.emulator:
        result, code = runner_call("learn", lambda: _over_ros(args, traj, s))
        if result is None:
            return code
    else:
        if args.emulator_servo:
            raise ValueError("--emulator-servo is the emulated robot's servo: it needs --emulator")
        result = learn.learn(traj, s)
    files = learn.save(Path(args.out), traj, result, s)
    print(learn.table(result.history, result.floor))
    print(f"{result.stopped}; the correction of run {result.best} kept ({time.perf_counter() - t0:.1f} s)")
    print("\n".join(str(f) for f in files))
    return 0


def _over_ros(args: argparse.Namespace, traj: Any, s: Any) -> Any:
    """Each run `vs6577 experiment` with the correction so far (and the model's shaping)."""
    from vs6577_driver.feedforward import stream_shaping

    from .. import experiment, learn, offline

    if args.ros and args.servo:
        raise ValueError("--servo is the offline runs' servo; over ROS set it with the driver (or use --emulator)")
    if s.feedforward and not args.model:
        raise ValueError("over ROS the shaping needs --model FILE (a servo YAML), or --no-feedforward")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    driver: dict[str, Any] = {"command_delay_s": args.command_delay_s}
    if s.feedforward:
        driver["feedforward"] = str(Path(args.model).resolve())
    if s.feedforward_filter_hz:
        driver["feedforward_filter_hz"] = s.feedforward_filter_hz
    # the inverse the update takes: as the driver shapes in that mode, at its servo rate
    how = stream_shaping(s.model, 1.0 / offline.DRIVER_RATE_HZ, args.command_delay_s, link=bool(args.emulator))
    runs = experiment.learning_runs(
        out,
        driver,
        profile=args.profile or ("" if args.path else "short"),
        path=str(Path(args.path).resolve()) if args.path else "",
        emulator=args.emulator,
        emulator_servo=str(Path(args.emulator_servo).resolve()) if args.emulator_servo else "",
        one_process=not args.emulator,
    )

    def run(k: int, correction: Path | None) -> tuple[dict[str, Any], Path]:
        print(f"run {k}{' with ' + str(correction) if correction else ''}", flush=True)
        return runs(k, correction)

    return learn.learn_over_ros(traj, s, run, how, out)
