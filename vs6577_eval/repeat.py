"""Repeated runs of one experiment (`vs6577 experiment --repeat N`): mean ± 95 % CI of every
figure over the runs and the tracking accuracy and repeatability across them on the longest
phase (the paper's circle), written beside the runs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from . import analyze, compare
from .bag.read import load
from .outfile import write_text


def summarise(out: Path, reps: list[dict[str, Any]]) -> tuple[dict[str, Any], str]:
    """The summary of the runs OUT/run_1..run_n whose reports are ``reps`` (written to
    OUT/repeat.json and OUT/repeat.md), and its table."""
    n = len(reps)
    datas = [load(out / f"run_{i + 1}" / "bag") for i in range(n)]
    runs = [compare.Run("runs", str(out / f"run_{i + 1}"), d, rep) for i, (d, rep) in enumerate(zip(datas, reps))]
    stats = compare.figures(runs)["runs"]
    summary = {"runs": n, "valid": [rep["run"]["valid"] for rep in reps], "figures": stats}
    summary.update(analyze.repeatability(datas))
    write_text(out / "repeat.json", json.dumps(summary, indent=2))
    text = compare.stats_table(stats)
    write_text(out / "repeat.md", f"# {n} runs: mean ± 95 % confidence interval (mm)\n\n```\n{text}\n```\n")
    return summary, text
