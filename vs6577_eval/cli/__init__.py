"""The `vs6577` command: one module a subcommand, each with ``register(sub)`` (its parser) and
``run(args)`` (its exit status); the workflows they start live in the library modules."""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence
from typing import Any

import vs6577_kinematics as kin

from . import (
    analyze,
    compare,
    emulator,
    experiment,
    export,
    identify,
    iso9283,
    learn,
    offline,
    probe,
    recover,
    trajectory,
    urdf,
    virtual_to_real,
)

# in the order `vs6577 --help` lists them
COMMANDS = (
    experiment,
    offline,
    identify,
    analyze,
    compare,
    virtual_to_real,
    iso9283,
    learn,
    recover,
    export,
    urdf,
    probe,
    emulator,
    trajectory,
)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vs6577", description="Denso VS-6577 kinematics, experiment and analysis")
    sub = p.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.register(sub).set_defaults(func=command.run)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        # Ctrl-C or SIGTERM outside a run (a run handles its own): what was written stays
        print(f"vs6577 {argv[0]}: interrupted; the files already written are kept", file=sys.stderr)
        return 130
    except ModuleNotFoundError as exc:
        from ..entry import explain

        return explain(exc, f"vs6577 {argv[0]}")
    except (ValueError, OSError, kin.NoSolutionError) as exc:
        print(f"vs6577: error: {exc}", file=sys.stderr)
        return 2
    finally:
        signal.signal(signal.SIGTERM, previous)


def _terminated(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt  # SIGTERM ends the command as Ctrl-C does
