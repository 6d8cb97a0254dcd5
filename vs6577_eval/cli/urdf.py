"""`vs6577 urdf`: the VS-6577's URDF, processed from urdf/vs6577.urdf.xacro."""

from __future__ import annotations

import argparse
import math
import re
from typing import Any

# a tool further than this from the flange is a typo, not a tool
MAX_TOOL_M = 2.0


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser("urdf", help="print the VS-6577's URDF (urdf/vs6577.urdf.xacro processed with xacro)")
    sp.add_argument(
        "--tool", metavar="X,Y,Z", help="tool0 on the flange, metres in the flange frame (default: the model's tool)"
    )
    sp.add_argument("--prefix", default="", help="prefix for every link and joint name (several arms in one tree)")
    sp.add_argument("--xacro", action="store_true", help="print the xacro itself, unprocessed")
    return sp


def run(args: argparse.Namespace) -> int:
    from vs6577_kinematics import urdf

    if args.xacro:
        print(urdf.xacro_file().read_text(), end="")
        return 0
    tool = _tool(args.tool) if args.tool is not None else None
    if not re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)?", args.prefix):
        raise ValueError(
            f"--prefix takes letters, digits and underscores, starting with a letter or _ (e.g. left_), as tf2 "
            f"frame names need; got {args.prefix!r}"
        )
    print(urdf.urdf(tool_xyz=tool, prefix=args.prefix), end="")
    return 0


def _tool(text: str) -> tuple[float, float, float]:
    try:
        tool = tuple(float(v) for v in text.split(","))
    except ValueError:
        tool = ()
    if len(tool) != 3 or not all(math.isfinite(v) and abs(v) <= MAX_TOOL_M for v in tool):
        raise ValueError(
            f"--tool takes X,Y,Z in metres on the flange, each within ±{MAX_TOOL_M:g} m (e.g. 0,0,0.1), got {text!r}"
        )
    return tool[0], tool[1], tool[2]
