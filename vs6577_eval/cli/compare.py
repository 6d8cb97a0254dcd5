"""`vs6577 compare`: runs of one trajectory side by side (simulation against robot)."""

from __future__ import annotations

import argparse
from typing import Any

from ..outfile import check_writable
from .common import distinct_bags


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser(
        "compare", help="runs of one trajectory side by side (simulation vs robot): table, differences, overlay plots"
    )
    sp.add_argument(
        "bags", nargs="+", metavar="BAG", help="two or more bags of the same trajectory; the first is the baseline"
    )
    sp.add_argument(
        "--labels",
        metavar="A,B,...",
        help="one label per bag (e.g. sim,robot); bags sharing a label are repeated trials: mean ± 95%% CI",
    )
    sp.add_argument("--paper", action="store_true", help="add the paper's Table 2 beside each run's circle figures")
    sp.add_argument("--out", help="output directory (default FIRST_BAG_comparison)")
    sp.add_argument("--lag", action="store_true", help="also estimate each run's lag (slower)")
    sp.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    return sp


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .. import compare
    from ..bag.read import load

    if len(args.bags) < 2:
        raise ValueError("compare needs at least two bags (e.g. a simulation and a robot run)")
    labels = _labels(args.labels, len(args.bags))
    distinct_bags(args.bags)
    out = Path(args.out) if args.out else Path(args.bags[0]).with_name(Path(args.bags[0]).name + "_comparison")
    check_writable(out / "comparison.md")  # before the bags are read, not after
    datas = [load(Path(b), progress=not args.quiet) for b in args.bags]
    result, runs = compare.compare(args.bags, labels, datas, paper=args.paper, lag=args.lag)
    written = compare.write(result, runs, out, plots_too=not args.no_plots)
    print(compare.markdown(result))
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _labels(text: str | None, n: int) -> list[str] | None:
    """--labels as a list, or ValueError: one non-empty label per bag, none that breaks a Markdown table."""
    if not text:
        return None
    labels = [x.strip() for x in text.split(",")]
    if len(labels) != n or not all(labels):
        raise ValueError(
            f"--labels takes one non-empty label per bag: {n} bags, {len(labels)} labels"
            + ("" if all(labels) else " (one of them empty)")
        )
    bad = next((x for x in labels if set(x) & set("|\n`")), None)
    if bad is not None:
        raise ValueError(f"--labels: {bad!r} holds a character of the Markdown tables (| or `); choose another label")
    return labels
