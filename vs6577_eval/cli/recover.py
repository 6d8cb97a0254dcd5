"""`vs6577 recover`: a readable bag rebuilt from a killed run's MCAP data."""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser("recover", help="rebuild a readable bag (metadata, index) from a killed run's MCAP data")
    sp.add_argument("bag", metavar="BAG", help="the bag directory or its .mcap file")
    sp.add_argument("--out", help="where the rebuilt bag goes (default BAG_recovered)")
    return sp


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..bag.recover import recover

    dest, counts, sc = recover(Path(args.bag), Path(args.out) if args.out else None)
    total = sum(counts.values())
    if sc.complete:
        state = "complete file"
    elif sc.truncated_at is not None:
        state = f"file cut at byte {sc.truncated_at}; the chunk being written then is lost"
    else:
        state = "file ends without its summary (the writer stopped between records)"
    print(f"recovered {total} messages from {sc.chunks} chunks ({state}) into {dest}")
    for t, n in sorted(counts.items()):
        print(f"  {t}: {n}")
    return 0
