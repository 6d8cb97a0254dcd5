"""`vs6577 analyze`: the report recomputed from bags; several bags: their comparison and repeatability."""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

from vs6577_common.topics import ROLES

from .. import report
from ..outfile import write_text
from .common import distinct_bags


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser("analyze", help="recompute the report from bags; several bags: comparison and repeatability")
    sp.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directory (MCAP or SQLite3) or a .mcap/.db3 file")
    sp.add_argument("--out", help="output directory (default BAG_analysis next to each bag)")
    for role, default in ROLES.items():
        sp.add_argument(f"--{role}-topic", help=f"topic of the {role} (default {default})")
    sp.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    sp.add_argument("--no-lag", action="store_true", help="skip the lag estimation")
    sp.add_argument("--quiet", action="store_true", help="no progress bar or file list")
    return sp


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .. import analyze
    from ..bag.read import BagData, load

    topics = {role: getattr(args, f"{role}_topic") for role in ROLES if getattr(args, f"{role}_topic")}
    distinct_bags(args.bags)
    out_root = Path(args.out) if args.out else None
    named: list[tuple[str, dict[str, Any]]] = []
    datas: list[BagData] = []
    for i, bag in enumerate(args.bags):
        t0 = time.perf_counter()
        data = load(Path(bag), topics, progress=not args.quiet)
        rep = analyze.analyse(data, lag=not args.no_lag)
        rep["bag"] = str(bag)
        name = Path(bag).name or f"run{i + 1}"
        if len(args.bags) > 1 and name in {n for n, _ in named}:
            name = f"{name}_{i + 1}"
        named.append((name, rep))
        datas.append(data)
        out = (
            (out_root / name if len(args.bags) > 1 else out_root)
            if out_root
            else Path(bag).with_name(Path(bag).name + "_analysis")
        )
        written = analyze.write_outputs(data, rep, out, plots_too=not args.no_plots)
        n_msgs = sum(data.counts.values())
        print(f"== {bag}: {n_msgs} messages analysed in {time.perf_counter() - t0:.2f} s -> {out}")
        print(report.table(rep))
        if not args.quiet:
            print("wrote " + ", ".join(p.name for p in written))
    if len(named) > 1:
        _across(named, datas, out_root)
    return 0


def _across(named: list[tuple[str, dict[str, Any]]], datas: list[Any], out_root: Any) -> None:
    from .. import compare

    res = compare.across_runs(named, datas)
    print("\ncomparison (mm):\n" + res["text"])
    extra = res["repeatability"]
    if "error" in res:
        print(f"no figures across the runs (mean ± CI, tracking accuracy and repeatability): {res['error']}")
    else:
        print(f"over the {len(datas)} runs, mean ± 95 % CI (mm):\n" + res["stats_text"])
        print(
            f"across {extra['runs']} runs, on the {extra['phase']} phase at equal times: tracking accuracy "
            f"{1e3 * extra['tracking_accuracy_m']:.4f} mm, tracking repeatability "
            f"{1e3 * extra['tracking_repeatability_m']:.4f} mm"
        )
    if out_root:
        out_root.mkdir(parents=True, exist_ok=True)
        write_text(out_root / "comparison.md", res["text"])
        across = {"mean_ci95": res["mean_ci95"]} if "mean_ci95" in res else {}
        write_text(
            out_root / "comparison.json",
            json.dumps({"runs": res["runs"], "repeatability": extra, **across}, indent=2),
        )
