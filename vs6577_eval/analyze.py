"""`vs6577 analyze`: the report of each run recomputed from its bag, tables and tracking figures across runs.

Reading the bags is bag/read.py's job; this module turns BagData into figures and files.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vs6577_common.topics import FK_POSE, JOINT_COMMAND, JOINT_STATES, REFERENCE_POSE

from . import health, metrics, report
from .bag.read import AnalysisError, BagData
from .metrics import Track
from .outfile import atomic_open
from .report import mm


def analyse(data: BagData, lag: bool = True, partial: bool = False) -> dict[str, Any]:
    """The report of one run, with its `run` health section.

    partial: metrics that cannot be computed at all (no overlap of reference and output:
    a run stopped before the arm moved) give a report with no phase figures instead of an error.
    """
    try:
        rep = metrics.evaluate(
            data.reference, data.output, data.windows_ns, data.command, data.joints, estimate_lags=lag
        )
    except metrics.MetricsError as exc:
        if not partial:
            raise AnalysisError(str(exc)) from None
        rep = {"phases": {}, "windows_ns": {k: [a, b] for k, (a, b) in data.windows_ns.items()}, "no_figures": str(exc)}
    rep["counts"] = {k.strip("/"): v for k, v in data.counts.items()}
    s = data.streams
    rep["run"] = health.assess(
        health.RunInputs(
            reference=s.get(REFERENCE_POSE, health.Stream.of([], [])),
            command=s.get(JOINT_COMMAND),
            joint_states=s.get(JOINT_STATES),
            fk_pose=s.get(FK_POSE),
            reference_track=data.reference,
            trajectory=data.trajectory,
            phases=[p for _, p in data.phases],
            driver=data.driver,
            report_phases=rep["phases"],
            bag_problems=data.problems,
        )
    )
    if "no_figures" in rep:
        rep["run"]["reasons"].append(f"no figures: {rep['no_figures']}")
        rep["run"]["valid"] = False
    return rep


def write_outputs(data: BagData, rep: dict[str, Any], out: Path, plots_too: bool = True) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    report.write(rep, out)
    written = [out / "report.json", out / "report.md"]
    ref_all, inside = metrics.reference_at(data.reference, data.output.t, data.windows_ns)
    t, ref_at, out_v = data.output.t[inside], ref_all[inside, :3], data.output.v[inside, :3]
    e = out_v - ref_at
    masks = metrics.phase_masks(t, data.windows_ns)
    phase = np.full(t.shape[0], "", dtype=object)
    for name, m in masks.items():
        phase[m] = name
    with atomic_open(out / "samples.csv", newline="") as f:
        f.write("stamp_ns,phase,ref_x,ref_y,ref_z,out_x,out_y,out_z,err_x,err_y,err_z\n")
        # one %-format per row through map(): ~4x faster than csv.writer for 440k rows
        fmt = "%d,%s" + ",%.10g" * 9
        rows = zip(t.tolist(), phase.tolist(), *ref_at.T.tolist(), *out_v.T.tolist(), *e.T.tolist())
        f.write("\n".join(map(fmt.__mod__, rows)))
        f.write("\n")
    with atomic_open(out / "phases.csv", newline="") as f:
        w = csv.writer(f)
        keys = (
            ["n"]
            + [f"{k}_{a}" for k in ("rmse_m", "max_abs_m", "mean_m", "p95_m") for a in metrics.AXES]
            + ["lag_s", "rmse_compensated_3d_m"]
        )
        w.writerow(["phase", *keys])
        for name, ph in rep["phases"].items():
            vals = [ph["n"]] + [ph[k][a] for k in ("rmse_m", "max_abs_m", "mean_m", "p95_m") for a in metrics.AXES]
            lag = ph.get("lag_s")
            vals += ["" if lag is None else lag, ph.get("rmse_compensated_m", {}).get("3d", "")]
            w.writerow([name, *vals])
    written += [out / "samples.csv", out / "phases.csv"]
    if plots_too:
        from . import plots

        written += plots.make_all(data, rep, out)
    return written


def compare(named: Sequence[tuple[str, dict[str, Any]]]) -> tuple[str, dict[str, Any]]:
    """A table of several runs' RMSE (mm) per phase: markdown text and a JSON-able dict."""
    lines = [
        "| run | phase | n | RMSE x | RMSE y | RMSE z | RMSE 3d | max 3d | lag ms |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    table: dict[str, Any] = {}
    for name, rep in named:
        table[name] = {}
        for phase, ph in rep["phases"].items():
            table[name][phase] = {"rmse_m": ph["rmse_m"], "max_abs_m": ph["max_abs_m"], "lag_s": ph.get("lag_s")}
            r = ph["rmse_m"]
            lag = f"{1e3 * ph['lag_s']:.1f}" if ph.get("lag_s") is not None else ""
            cells = [mm(r[a], 4) for a in ("x", "y", "z", "3d")] + [mm(ph["max_abs_m"]["3d"], 3)]
            lines.append(f"| {name} | {phase} | {ph['n']} | " + " | ".join(cells) + f" | {lag} |")
    return "\n".join(lines) + "\n", table


def repeatability(datas: Sequence[BagData], phase: str | None = None, points: int = 720) -> dict[str, Any]:
    """Tracking accuracy and repeatability across runs on one phase (default: the longest, the
    paper's circle), in metres, at equal times: a lag counts in them. ISO 9283's path figures cut
    the paths geometrically instead (``iso9283``, `vs6577 iso9283`).

    Each run's phase is resampled at the same fractions of its window; the mean of the
    runs is the barycentre path. AT = max distance of the barycentre from the reference;
    RT = max over the path of (mean + 3 std) of the runs' distances from the barycentre.
    """
    if len(datas) < 2:
        raise AnalysisError("repeatability needs at least two runs of the same path")
    if phase is None:
        phase = max(datas[0].windows_ns, key=lambda k: datas[0].windows_ns[k][1] - datas[0].windows_ns[k][0])
    paths = []
    ref_path = None
    s = np.linspace(0.0, 1.0, points)
    for d in datas:
        if phase not in d.windows_ns:
            raise AnalysisError(f"a run has no {phase!r} window")
        a, b = d.windows_ns[phase]
        t = (a + s * (b - a)).astype(np.int64)
        out, ok = metrics.interpolate(Track(d.output.t, d.output.v[:, :3]), t)
        if not ok.all():
            raise AnalysisError(f"a run's output does not cover its {phase} window")
        paths.append(out)
        if ref_path is None:
            ref_path, _ = metrics.interpolate(Track(d.reference.t, d.reference.v[:, :3]), t)
    P = np.stack(paths)  # (runs, points, 3)
    bary = P.mean(axis=0)
    at = np.linalg.norm(bary - ref_path, axis=1)
    dist = np.linalg.norm(P - bary, axis=2)
    rt = dist.mean(axis=0) + 3.0 * dist.std(axis=0, ddof=1)
    figures: dict[str, Any] = {
        "runs": len(datas),
        "phase": phase,
        "tracking_accuracy_m": float(at.max()),
        "tracking_repeatability_m": float(rt.max()),
    }
    return figures
