"""What several subcommands share: option types and checks, and the runner's errors as exit codes."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from typing import Any

from .. import reference
from ..paths import Trajectory


def profile_args(sp: argparse.ArgumentParser) -> None:
    """--path, --profile and --step, as the experiment, offline and trajectory take them."""
    sp.add_argument(
        "--path",
        metavar="FILE",
        help="a path file of named segments, each a phase (config/paths/*.yaml); default: the paper's experiment",
    )
    sp.add_argument(
        "--profile",
        help=f"timing profile: of the paper's experiment ({', '.join(sorted(reference.PROFILES))}; default short), "
        "or with --path one of the file's (default: its own durations)",
    )
    sp.add_argument("--step", action="store_true", help="paper-style step reference in the joint moves")


def command_delay_arg(sp: argparse.ArgumentParser) -> None:
    """--command-delay, as the offline pipelines take it."""
    sp.add_argument(
        "--command-delay",
        dest="command_delay_s",
        type=command_delay,
        default=0.03,
        metavar="S",
        help="how long each command waits before the servo follows it, as the driver's command_delay_s "
        "(default 0.03, as config/experiment.yaml)",
    )


def command_delay(text: str) -> float:
    """`--command-delay` (s): what the driver's command_delay_s takes."""
    from vs6577_driver.command_path import COMMAND_DELAY_MAX_S

    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not 0.0 <= v <= COMMAND_DELAY_MAX_S:  # NaN too
        raise argparse.ArgumentTypeError(
            f"takes seconds in [0, {COMMAND_DELAY_MAX_S:g}], as the driver's command_delay_s, got {text!r}"
        )
    return v


def feedforward_filter_arg(sp: argparse.ArgumentParser, where: str) -> None:
    """--feedforward-filter, as the driver's feedforward_filter_hz takes it."""
    from vs6577_driver.reference_filter import FILTER_HZ

    sp.add_argument(
        "--feedforward-filter",
        dest="feedforward_filter_hz",
        type=feedforward_filter,
        default=0.0,
        metavar="HZ",
        help=f"smooth the reference the feedforward inverts by a zero-phase Gaussian of this cutoff "
        f"({FILTER_HZ[0]:g}-{FILTER_HZ[1]:g} Hz; for a path with corners or noise, as a TUM file's poses){where}",
    )


def feedforward_filter(text: str) -> float:
    """`--feedforward-filter` (Hz): 0 (off) or a cutoff ``reference_filter.cutoff_error`` takes."""
    from vs6577_driver.reference_filter import FILTER_HZ, cutoff_error

    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if v != 0.0 and cutoff_error(v):  # NaN too
        raise argparse.ArgumentTypeError(
            f"takes a cutoff in [{FILTER_HZ[0]:g}, {FILTER_HZ[1]:g}] Hz, or 0 (off), got {text!r}"
        )
    return v


def load_reference(args: argparse.Namespace, rate_hz: float | None = None) -> Trajectory:
    """The reference the options name, checked whole (PathError / ProfileError: exit 2)."""
    return reference.load(args.path, args.profile, args.step, rate_hz=rate_hz)


def run_name(args: argparse.Namespace) -> str:
    """What a run's output directory is named after: the path file, or the paper's profile."""
    from pathlib import Path

    return Path(args.path).stem + (f"_{args.profile}" if args.profile else "") if args.path else args.profile or "short"


def parse_set(items: Sequence[str]) -> dict[str, dict[str, object]]:
    out: dict[str, dict[str, object]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        node, dot, param = key.partition(".")
        if not sep or not dot or not node or not param:
            raise ValueError(f"--set takes NODE.PARAM=VALUE (e.g. driver.natural_hz=6.0), got {item!r}")
        try:
            parsed: object = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        out.setdefault(node, {})[param] = parsed
    return out


def runner_call(who: str, fn: Any) -> tuple[Any, int]:
    """fn()'s result, or None and the exit status for the runner's errors: 130 killed, 1 not made."""
    from .. import experiment as runner

    try:
        return fn(), 0
    except runner.KilledError as exc:
        print(f"vs6577 {who}: {exc}", file=sys.stderr)
        return None, 130
    except runner.ExperimentError as exc:
        print(f"vs6577 {who}: {exc}", file=sys.stderr)
        return None, 1


def emulator_args(sp: Any, what: str) -> None:
    """--emulator [LINK] and --emulator-servo FILE: the driver in serial mode against the emulator."""
    sp.add_argument(
        "--emulator",
        nargs="?",
        const="tcp",
        default="",
        metavar="LINK",
        type=emulator_link,
        help=f"{what}: the controller emulator (driver mode serial) in slave mode over TCP (LINK tcp, the "
        "default) or UDP (udp, DENSO's slave-mode transport), or through via-points over a pty at LINK baud",
    )
    sp.add_argument(
        "--emulator-servo",
        metavar="FILE",
        help="with --emulator: the emulated robot's servo YAML (as `vs6577 virtual-to-real --robot-servo`)",
    )


def emulator_link(text: str) -> str:
    """`--emulator` / `--link`: tcp, udp, or a baud rate ('' is no emulator: argparse passes the default through)."""
    if text in ("", "tcp", "udp") or (text.isdigit() and 1200 <= int(text) <= 4_000_000):
        return text
    raise argparse.ArgumentTypeError(f"takes tcp, udp or a baud rate (1200 to 4000000), got {text!r}")


def distinct_bags(bags: Sequence[str]) -> None:
    """ValueError for a bag given twice: it would count as two repeated trials of one run."""
    from pathlib import Path

    seen: dict[Path, str] = {}
    for b in bags:
        key = Path(b).resolve()
        if key in seen:
            raise ValueError(f"{b} is given twice (as {seen[key]!r} too): each repeated trial needs a run of its own")
        seen[key] = b


def utf8_path(path: Any) -> None:
    """ValueError for a path ROS cannot carry: parameters (bag_path, report_dir) are UTF-8."""
    try:
        str(path).encode("utf-8")
    except UnicodeEncodeError:
        raise ValueError(
            f"--out {str(path).encode('utf-8', 'surrogateescape')!r} is not valid UTF-8, which ROS parameters "
            "need: choose another name"
        ) from None
