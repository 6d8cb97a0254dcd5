"""`vs6577 identify`: the servo model fitted, per joint, to joint_command -> joint_states of bags."""

from __future__ import annotations

import argparse
import json
from typing import Any

from vs6577_common.topics import ROLES

from ..outfile import check_writable, write_text


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser(
        "identify", help="fit the servo model (per joint) to joint_command -> joint_states of one or more bags"
    )
    sp.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directory (MCAP or SQLite3) or a .mcap/.db3 file")
    sp.add_argument(
        "--out", metavar="FILE", help="write the servo YAML here (for driver.servo_config, offline --servo)"
    )
    sp.add_argument("--command-topic", help=f"topic of the commands (default {ROLES['command']})")
    sp.add_argument("--joints-topic", help=f"topic of the measured joints (default {ROLES['joints']})")
    sp.add_argument("--json", action="store_true", help="also print the fit as JSON")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    return sp


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .. import identify
    from ..bag.read import load
    from ..blas import one_blas_thread

    one_blas_thread()  # process-wide: this process fits
    topics = {role: getattr(args, f"{role}_topic") for role in ("command", "joints") if getattr(args, f"{role}_topic")}
    if args.out:
        check_writable(Path(args.out))  # before the fit, not after it
    datas = [load(Path(b), topics, progress=not args.quiet, poses=False) for b in args.bags]
    ident = identify.identify(datas, [str(b) for b in args.bags])
    print(identify.table(ident))
    print(f"identified from {len(datas)} run(s) in {ident.seconds:.2f} s")
    if args.out:
        out = Path(args.out)
        write_text(out, identify.to_yaml(ident))
        print(
            f"wrote {out}: vs6577 experiment --set driver.servo_config={out.resolve()}, "
            f"ros2 run vs6577 driver --ros-args -p servo_config:={out.resolve()}, vs6577 offline --servo {out}"
        )
    if args.json:
        print(json.dumps(identify.as_dict(ident)))
    return 0
