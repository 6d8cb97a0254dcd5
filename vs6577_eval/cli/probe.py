"""`vs6577 probe`: a first contact with a controller; it reads and moves nothing."""

from __future__ import annotations

import argparse
import sys
from typing import Any


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser(
        "probe",
        help="a first contact with a controller: read its version, joints and error state, move nothing",
    )
    sp.add_argument("port", metavar="PORT_OR_URL", help="a serial device, or socket://HOST:5007 (Ethernet)")
    sp.add_argument("--baud", type=int, default=38400, help="serial baud rate (default 38400)")
    sp.add_argument("--controller", choices=("rc8", "rc9", "rc7m"), default="rc8", help="its generation (default rc8)")
    return sp


def run(args: argparse.Namespace) -> int:
    from vs6577_driver.bcap.codec import BcapError
    from vs6577_driver.bcap.probe import probe

    try:
        res = probe(args.port, args.baud, args.controller)
    except BcapError as exc:
        print(f"vs6577 probe: {args.port}: {exc}", file=sys.stderr)
        return 1
    print(res.text())
    return 0
