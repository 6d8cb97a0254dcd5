"""`vs6577 compare`: runs of the same trajectory side by side, the paper's virtual-to-real table.

Each run is a bag (simulation, emulator, robot). Runs are grouped by label: a label given to
several bags is a set of repeated trials, reported as mean +- 95 % confidence interval
(Student's t over the runs). The first group is the baseline every other is differenced and
divided by. Runs whose references differ (another profile, radius or rate) are refused: their
errors would not be comparable, and neither would tracking accuracy and repeatability.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import analyze, metrics
from .bag.read import AnalysisError, BagData
from .metrics import AXES, Track
from .outfile import atomic_open, write_text
from .report import mm


def _phases(reports: Any) -> list[str]:
    """The phases of several reports, each once, in the order they first appear ("overall" last)."""
    seen: dict[str, None] = {}
    for rep in reports:
        seen.update(dict.fromkeys(k for k in rep["phases"] if k != "overall"))
    return [*seen, "overall"]


# The paper's Table 2 ("The maximum RMSE values"), mm, as printed.
PAPER_TABLE2_MM = {"simulation": {"x": 1.85, "y": 0.49, "z": 0.054}, "robot": {"x": 3.125, "y": 1.318, "z": 0.089}}
PAPER_NOTE = (
    "The paper's Table 2 is ambiguous: its text calls the figures RMSE over the whole trajectory, but they "
    "fit only the circle phase, its y value is called 'the maximum Y-axis error' and the table is titled "
    "'The maximum RMSE values'; so each run is shown with both readings, circle-phase RMSE and circle-phase "
    "max |error|."
)
REFERENCE_TOLERANCE_M = 1e-5  # two runs of one profile reproduce the reference to ~1e-12 m
WINDOW_TOLERANCE_NS = 2_000_000


@dataclass
class Run:
    label: str
    bag: str
    data: BagData
    report: dict[str, Any]


def relative_reference(data: BagData) -> tuple[np.ndarray, np.ndarray, dict[str, tuple[int, int]]]:
    """The reference (s from its first sample, positions) and the windows relative to it (ns)."""
    t0 = int(data.reference.t[0])
    rel = {k: (a - t0, b - t0) for k, (a, b) in data.windows_ns.items()}
    return (data.reference.t - t0) / 1e9, data.reference.v[:, :3], rel


def check_same_reference(runs: Sequence[tuple[str, BagData]]) -> None:
    """AnalysisError naming the first run whose reference differs from the first run's."""
    if not runs:
        return
    several = next(((n, d) for n, d in runs if d.runs > 1), None)
    if several is not None:
        raise AnalysisError(
            f"{several[0]} holds {several[1].runs} runs: compare, AT and RT need one run per bag (record each run "
            "in a bag of its own)"
        )
    name0, d0 = runs[0]
    t0, p0, w0 = relative_reference(d0)
    for name, d in runs[1:]:
        t, p, w = relative_reference(d)
        why = ""
        if set(w) != set(w0):
            why = f"phases {sorted(w)} vs {sorted(w0)}"
        elif any(
            abs(w[k][0] - w0[k][0]) > WINDOW_TOLERANCE_NS or abs(w[k][1] - w0[k][1]) > WINDOW_TOLERANCE_NS for k in w
        ):
            why = "phase windows " + ", ".join(
                f"{k} {w[k][0] / 1e9:.3f}-{w[k][1] / 1e9:.3f} s vs {w0[k][0] / 1e9:.3f}-{w0[k][1] / 1e9:.3f} s "
                "from the first reference sample"
                for k in w
            )
        elif abs(t[-1] - t0[-1]) > WINDOW_TOLERANCE_NS / 1e9:
            why = f"durations {t[-1]:.3f} s vs {t0[-1]:.3f} s"
        else:
            common = (t0 >= t[0]) & (t0 <= t[-1])
            at = np.column_stack([np.interp(t0[common], t, p[:, k]) for k in range(3)])
            dev = float(np.abs(at - p0[common]).max()) if common.any() else math.inf
            if dev > REFERENCE_TOLERANCE_M:
                why = f"reference positions differ by up to {1e3 * dev:.3f} mm"
        if why:
            raise AnalysisError(
                f"{name} and {name0} ran different references ({why}): compare, AT and RT need runs of the same "
                "trajectory (profile, radius, rate, step or not)"
            )


def _t_975(dof: int) -> float:
    # scipy.stats.t.ppf's own routine, without the 1.3 s import of scipy.stats
    from scipy.special import stdtrit

    return float(stdtrit(dof, 0.975))


def summary(values: Sequence[float]) -> dict[str, Any]:
    """Mean, and with two or more runs the sample standard deviation and the 95 % CI half-width."""
    v = np.asarray(values, dtype=float)
    out: dict[str, Any] = {"n": int(v.size), "mean": float(v.mean())}
    if v.size >= 2:
        sd = float(v.std(ddof=1))
        out["std"] = sd
        out["ci95"] = _t_975(v.size - 1) * sd / math.sqrt(v.size)
    return out


def groups(runs: Sequence[Run]) -> dict[str, list[Run]]:
    out: dict[str, list[Run]] = {}
    for r in runs:
        out.setdefault(r.label, []).append(r)
    return out


def figures(runs: Sequence[Run]) -> dict[str, Any]:
    """Per group, phase, statistic and axis: the runs' values summarised; diff and ratio to the first group."""
    gs = groups(runs)
    base = next(iter(gs))
    table: dict[str, Any] = {}
    for label, members in gs.items():
        table[label] = {}
        for phase in _phases(m.report for m in members):
            if not all(phase in m.report["phases"] and m.report["phases"][phase].get("n") for m in members):
                continue
            entry: dict[str, Any] = {}
            for stat in ("rmse_m", "max_abs_m"):
                entry[stat] = {a: summary([m.report["phases"][phase][stat][a] for m in members]) for a in AXES}
            table[label][phase] = entry
    for label in gs:
        for phase, entry in table[label].items():
            b = table[base].get(phase)
            if b is None:
                continue
            for stat in ("rmse_m", "max_abs_m"):
                for a in AXES:
                    cell, ref = entry[stat][a], b[stat][a]
                    cell["diff"] = cell["mean"] - ref["mean"]
                    cell["ratio"] = cell["mean"] / ref["mean"] if ref["mean"] > 0 else None
    return table


def output_difference(runs: Sequence[Run]) -> dict[str, Any]:
    """Each group's first run minus the baseline's, output against output on the baseline's reference
    times (per phase and axis: RMSE and max |difference|): how far the two arms' paths are apart."""
    gs = groups(runs)
    labels = list(gs)
    base = gs[labels[0]][0].data
    _, _, wb = relative_reference(base)
    t_ns = base.reference.t - int(base.reference.t[0])
    pa, oka = metrics.interpolate(Track(base.output.t - int(base.reference.t[0]), base.output.v[:, :3]), t_ns)
    out: dict[str, Any] = {}
    for label in labels[1:]:
        d = gs[label][0].data
        pb, okb = metrics.interpolate(Track(d.output.t - int(d.reference.t[0]), d.output.v[:, :3]), t_ns)
        ok = oka & okb
        diff = pb[ok] - pa[ok]
        masks = metrics.phase_masks(t_ns[ok], wb)
        res: dict[str, Any] = {}
        for phase in (*masks, "overall"):
            m = masks.get(phase) if phase != "overall" else np.ones(diff.shape[0], dtype=bool)
            if m is None or not m.any():
                continue
            stats = metrics.axis_stats(diff[m])
            res[phase] = {"n": int(m.sum()), "rmse_m": stats["rmse_m"], "max_abs_m": stats["max_abs_m"]}
        out[f"{label} - {labels[0]}"] = res
    return out


def paper_rows(runs: Sequence[Run]) -> list[dict[str, Any]]:
    """The paper's Table 2 beside each group's circle-phase RMSE and circle-phase max |error| (mm)."""
    rows = [{"source": f"paper Table 2, {k}", "values_mm": v} for k, v in PAPER_TABLE2_MM.items()]
    for label, members in groups(runs).items():
        if not all("circle" in m.report["phases"] for m in members):
            continue  # a run of another path: the paper has nothing to compare it with
        for stat, what in (("rmse_m", "circle RMSE"), ("max_abs_m", "circle max \\|e\\|")):
            vals = {a: 1e3 * float(np.mean([m.report["phases"]["circle"][stat][a] for m in members])) for a in "xyz"}
            rows.append({"source": f"{label}: {what}", "values_mm": vals})
    return rows


def repeatability_by_group(runs: Sequence[Run]) -> dict[str, Any]:
    """Tracking accuracy and repeatability (at equal times) on the longest phase (the paper's circle)
    for each group of two or more runs (same reference: checked)."""
    out: dict[str, Any] = {}
    for label, members in groups(runs).items():
        if len(members) >= 2:
            out[label] = analyze.repeatability([m.data for m in members])
    return out


def stats_table(stats: dict[str, Any]) -> str:
    """One label's figures as console lines: per phase, RMSE and max |e| per axis (mean ± CI)."""
    lines = [f"{'phase':<11} " + " ".join(f"{'RMSE ' + a:>17}" for a in AXES) + " " + f"{'max 3d':>17}"]
    for phase in stats:
        if phase in stats:
            e = stats[phase]
            cells = [_cell(e["rmse_m"][a]) for a in AXES] + [_cell(e["max_abs_m"]["3d"], 3)]
            lines.append(f"{phase:<11} " + " ".join(f"{c:>17}" for c in cells))
    return "\n".join(lines)


def _cell(c: dict[str, Any], digits: int = 4) -> str:
    text = mm(c["mean"], digits)
    if "ci95" in c:
        text += f" ± {mm(c['ci95'], digits)}"
    return text


def markdown(result: dict[str, Any]) -> str:
    labels = list(result["figures"])
    base = labels[0]
    n = {g: result["runs_per_label"][g] for g in labels}
    lines = ["# vs6577 comparison", ""]
    lines.append(
        "Runs: "
        + "; ".join(f"**{g}** ({n[g]} run{'s' if n[g] > 1 else ''})" for g in labels)
        + f". Baseline for differences and ratios: **{base}**. Millimetres; ± is the 95 % confidence interval"
        " of the mean over a label's runs."
    )
    for stat, title in (("rmse_m", "RMSE"), ("max_abs_m", "max |error|")):
        lines += ["", f"## {title} per phase and axis", ""]
        head = (
            "| phase | axis | "
            + " | ".join(labels)
            + " | "
            + " | ".join(f"{g} − {base} | {g} / {base}" for g in labels[1:])
        )
        lines += [head + " |", "|---" * (2 + len(labels) + 2 * (len(labels) - 1)) + "|"]
        for phase in result["figures"][base]:
            if phase not in result["figures"][base]:
                continue
            for a in AXES:
                cells = [
                    _cell(result["figures"][g][phase][stat][a]) if phase in result["figures"][g] else "-"
                    for g in labels
                ]
                extra = []
                for g in labels[1:]:
                    c = result["figures"][g].get(phase, {}).get(stat, {}).get(a)
                    extra += (
                        ["-", "-"]
                        if c is None
                        else [mm(c["diff"], 4), "-" if c["ratio"] is None else f"{c['ratio']:.3f}"]
                    )
                lines.append(f"| {phase} | {a} | " + " | ".join(cells + extra) + " |")
    if result["output_difference"]:
        lines += ["", "## Output against output (same reference times)", ""]
        lines += [
            "| pair | phase | n | RMSE x | RMSE y | RMSE z | RMSE 3d | max 3d |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for pair, phases in result["output_difference"].items():
            for phase, v in phases.items():
                cells = [mm(v["rmse_m"][a], 4) for a in AXES] + [mm(v["max_abs_m"]["3d"], 4)]
                lines.append(f"| {pair} | {phase} | {v['n']} | " + " | ".join(cells) + " |")
    if result.get("paper"):
        lines += ["", "## Beside the paper's Table 2", "", "| source | x | y | z |", "|---|---|---|---|"]
        for row in result["paper"]:
            v = row["values_mm"]
            lines.append(f"| {row['source']} | {v['x']:.4g} | {v['y']:.4g} | {v['z']:.4g} |")
        lines += ["", PAPER_NOTE]
    if result.get("repeatability"):
        lines += ["", "## Tracking accuracy and repeatability across runs (at equal times)", ""]
        for g, r in result["repeatability"].items():
            lines.append(
                f"- {g}: {r['runs']} runs of the {r['phase']} phase, tracking accuracy "
                f"{1e3 * r['tracking_accuracy_m']:.4f} mm, "
                f"tracking repeatability {1e3 * r['tracking_repeatability_m']:.4f} mm"
            )
    made = [r for r in result["runs"] if r.get("feedforward") or r.get("correction")]
    if made:
        lines += ["", "## How the commands were made", ""]
        for r in result["runs"]:
            how = [f"feedforward {r['feedforward']}" if r.get("feedforward") else "no feedforward"]
            how.append(f"correction {r['correction']}" if r.get("correction") else "no correction")
            lines.append(f"- {r['label']} ({r['bag']}): " + ", ".join(how))
    invalid = [f"{r['label']} ({r['bag']})" for r in result["runs"] if not r["valid"]]
    if invalid:
        lines += ["", "**Invalid runs (their reports say why):** " + ", ".join(invalid)]
    return "\n".join(lines) + "\n"


def compensation(rep: dict[str, Any]) -> dict[str, str]:
    """How a run's commands were made, from its driver_status (its report's run.driver)."""
    d = rep.get("run", {}).get("driver") or {}
    return {"feedforward": d.get("feedforward", ""), "correction": d.get("correction", "")}


def compare(
    bags: Sequence[str], labels: Sequence[str] | None, datas: Sequence[BagData], paper: bool, lag: bool = False
) -> tuple[dict[str, Any], list[Run]]:
    if labels is not None and len(labels) != len(bags):
        raise ValueError(f"--labels names {len(labels)} runs but {len(bags)} bags were given; one label per bag")
    names = list(labels) if labels else [Path(b).name or f"run{i + 1}" for i, b in enumerate(bags)]
    if not labels and len(set(names)) < len(names):
        names = [f"{n}_{i + 1}" for i, n in enumerate(names)]
    check_same_reference(list(zip([f"{n} ({b})" for n, b in zip(names, bags)], datas)))
    runs = [Run(n, str(b), d, analyze.analyse(d, lag=lag)) for n, b, d in zip(names, bags, datas)]
    result: dict[str, Any] = {
        "runs": [
            {"label": r.label, "bag": r.bag, "valid": r.report["run"]["valid"], **compensation(r.report)} for r in runs
        ],
        "runs_per_label": {g: len(m) for g, m in groups(runs).items()},
        "figures": figures(runs),
        "output_difference": output_difference(runs) if len(groups(runs)) > 1 else {},
        "repeatability": repeatability_by_group(runs),
    }
    if paper:
        result["paper"] = paper_rows(runs)
        result["paper_note"] = PAPER_NOTE
    return result, runs


def write(result: dict[str, Any], runs: Sequence[Run], out: Path, plots_too: bool = True) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "comparison.json", json.dumps(result, indent=2))
    write_text(out / "comparison.md", markdown(result))
    with atomic_open(out / "comparison.csv", newline="") as f:
        w = csv.writer(f)
        w.writerow(["label", "phase", "statistic", "axis", "runs", "mean_m", "ci95_m", "diff_m", "ratio"])
        for label, phases in result["figures"].items():
            for phase, entry in phases.items():
                for stat, axes in entry.items():
                    for a, c in axes.items():
                        w.writerow([label, phase, stat, a, c["n"], c["mean"], c.get("ci95", ""), c["diff"], c["ratio"]])
    written = [out / "comparison.json", out / "comparison.md", out / "comparison.csv"]
    if plots_too:
        from .plots import overlay

        written += overlay(runs, out)
    return written


def across_runs(named: Sequence[tuple[str, dict[str, Any]]], datas: Sequence[BagData]) -> dict[str, Any]:
    """`vs6577 analyze` of several bags: their comparison table ("text", "runs"), and, when they are
    runs of one reference, the mean ± 95 % CI of every figure ("mean_ci95", "stats_text") and the
    tracking accuracy and repeatability on the longest phase ("repeatability"); "error" says why
    not otherwise."""
    text, table_ = analyze.compare(named)
    out: dict[str, Any] = {"text": text, "runs": table_, "repeatability": {}}
    try:
        check_same_reference([(f"{n} ({r['bag']})", d) for (n, r), d in zip(named, datas)])
        stats = figures([Run("all", r["bag"], d, r) for (_, r), d in zip(named, datas)])["all"]
        out.update(mean_ci95=stats, stats_text=stats_table(stats), repeatability=analyze.repeatability(datas))
    except AnalysisError as exc:
        out["error"] = str(exc)
    return out
