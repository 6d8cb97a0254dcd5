"""`vs6577 export BAG --tum DIR`: a run's reference and output as TUM files (evo, and others)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser("export", help="write a bag's reference and output as TUM trajectory files (for evo)")
    sp.add_argument("bag", help="a bag directory or .mcap file")
    sp.add_argument("--tum", required=True, metavar="DIR", help="directory for reference.tum and output.tum")
    sp.add_argument(
        "--reference-rate",
        type=float,
        metavar="HZ",
        help="resample the reference at this rate (linear, as the report does); evo pairs nearest stamps, so a "
        "reference finer than the output's period makes evo's figures the report's (default: as recorded)",
    )
    return sp


def run(args: argparse.Namespace) -> int:
    from ..bag import load
    from ..export import tum_files

    data = load(Path(args.bag))
    ref, out = tum_files(data, Path(args.tum), args.reference_rate)
    print(f"{ref}\n{out}")
    print(f"evo: evo_ape tum {ref} {out}  (unaligned; --t_offset -LAG_S to take a lag out)")
    return 0
