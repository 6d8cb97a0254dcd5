"""Writing the report: report.json (canonical), report.md and the console table."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from vs6577_driver.saturation import Saturation

from .metrics import AXES
from .outfile import write_text


def mm(value: float | None, digits: int, width: int = 0) -> str:
    """A length in metres as millimetres; '-' for a figure a phase without samples does not have."""
    text = "-" if value is None else f"{1e3 * value:.{digits}f}"
    return f"{text:>{width}}" if width else text


def run_banner(report: dict[str, Any]) -> str:
    """The run verdict: one line when valid, a framed list of reasons when not ('' without a run section)."""
    run = report.get("run")
    if not run:
        return ""
    if run["valid"]:
        return "run: valid (no lost samples, commands in time, driver ready, not interrupted)"
    bar = "!" * 78
    lines = [bar, "INVALID RUN: these figures may not be the arm's. Why:"]
    lines += [f"  - {r}" for r in run["reasons"]]
    if all("delivered up to" in r for r in run["reasons"]):
        lines.append(
            "  (nothing was lost and every command reached the driver in time: the stall delayed the recording)"
        )
    return "\n".join([*lines, bar])


def table(report: dict[str, Any]) -> str:
    """Per phase, per axis RMSE and max |e| in mm: the paper's Table 2, per phase."""
    w = max(11, *(len(n) for n in report["phases"]))
    head = (
        f"{'phase':<{w}} {'n':>7} "
        + " ".join(f"{'RMSE ' + a:>9}" for a in AXES)
        + " "
        + " ".join(f"{'max ' + a:>9}" for a in AXES)
    )
    lines = [head + "   (mm)"]
    for name, ph in report["phases"].items():
        r = " ".join(mm(ph["rmse_m"][a], 4, 9) for a in AXES)
        m = " ".join(mm(ph["max_abs_m"][a], 3, 9) for a in AXES)
        lines.append(f"{name:<{w}} {ph['n']:7d} {r} {m}")
    extra = []
    for name, ph in report["phases"].items():
        if ph and ph.get("lag_s") is not None:
            extra.append(
                f"{name}: lag {1e3 * ph['lag_s']:.1f} ms, RMSE 3d after compensating "
                f"{1e3 * ph['rmse_compensated_m']['3d']:.4f} mm"
            )
        elif ph and ph.get("lag_note"):
            extra.append(f"{name}: lag {ph['lag_note']}")
    sat = report.get("saturation") or ((report.get("run") or {}).get("driver") or {}).get("saturation")
    if sat and sat["saturated"]:
        extra.append(Saturation.from_dict(sat).message())
    banner = run_banner(report)
    return "\n".join(lines + extra + ([banner] if banner else []))


def markdown(report: dict[str, Any], title: str = "vs6577 tracking report") -> str:
    out = [f"# {title}", "", "Error = output (FK of joint_states) − reference, base_link, millimetres.", ""]
    out.append(
        "| phase | n | "
        + " | ".join(f"RMSE {a}" for a in AXES)
        + " | "
        + " | ".join(f"max {a}" for a in AXES)
        + " | lag ms | RMSE 3d lag-comp. | orient. RMSE ° |"
    )
    out.append("|---" * (2 + 2 * len(AXES) + 3) + "|")
    for name, ph in report["phases"].items():
        cells = [name, str(ph["n"])]
        cells += [mm(ph["rmse_m"][a], 4) for a in AXES]
        cells += [mm(ph["max_abs_m"][a], 3) for a in AXES]
        cells.append(f"{1e3 * ph['lag_s']:.1f}" if ph.get("lag_s") is not None else "")
        cells.append(f"{1e3 * ph['rmse_compensated_m']['3d']:.4f}" if "rmse_compensated_m" in ph else "")
        cells.append(f"{ph['orientation_deg']['rmse']:.4f}" if "orientation_deg" in ph else "")
        out.append("| " + " | ".join(cells) + " |")
    jr = report["phases"].get("overall", {}).get("joint_rmse_rad")
    if jr:
        out += [
            "",
            "Joint tracking RMSE (joint_states − joint_command), degrees: "
            + ", ".join(f"J{i + 1} {v * 57.29577951308232:.4f}" for i, v in enumerate(jr)),
        ]
    run = report.get("run")
    if run:
        out += ["", "## Run health", "", "**valid**" if run["valid"] else "**INVALID**: " + "; ".join(run["reasons"])]
        out += ["", "| topic | expected | received | lost |", "|---|---|---|---|"]
        out += [f"| `{k}` | {v['expected']} | {v['received']} | {v['lost']} |" for k, v in run["topics"].items()]
        late = run.get("late_commands")
        if late:
            out += [
                "",
                f"Commands later than the {late['command_delay_ms']:g} ms buffer (the command delay): {late['count']} "
                f"(p50 {late['p50_ms']} ms, "
                f"p99 {late['p99_ms']} ms, max {late['max_ms']} ms after their stamps)",
            ]
    driver = (run or {}).get("driver") or {}
    if driver.get("feedforward") or driver.get("correction"):  # how the commands were made
        made = [f"shaped for {driver['feedforward']}" if driver.get("feedforward") else "not shaped"]
        made += [f"corrected by {driver['correction']}"] if driver.get("correction") else []
        out += ["", "Commands: " + "; ".join(made)]
    sat = report.get("saturation") or driver.get("saturation")
    if sat and sat["saturated"]:
        out += ["", Saturation.from_dict(sat).message()]
    if "counts" in report:
        out += ["", "Messages: " + ", ".join(f"`{k}` {v}" for k, v in sorted(report["counts"].items()))]
    return "\n".join(out) + "\n"


def write(report: dict[str, Any], out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    # keys as built, not sorted: the phases stay in the path's order for every reader
    write_text(out_dir / "report.json", json.dumps(report, indent=2))
    write_text(out_dir / "report.md", markdown(report))
