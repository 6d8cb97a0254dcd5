"""`vs6577 emulator`: a VS-6577 controller emulator serving b-CAP on a pty, TCP or UDP."""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> argparse.ArgumentParser:
    from vs6577_driver.bcap import emulator

    sp = sub.add_parser(
        "emulator",
        help="a VS-6577 controller emulator serving b-CAP on a pty (--pty), TCP (--tcp HOST:PORT) or UDP (--udp)",
        description=emulator.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    emulator.add_arguments(sp)
    return sp


def run(args: argparse.Namespace) -> int:
    from vs6577_driver.bcap import emulator

    return emulator.serve(args)
