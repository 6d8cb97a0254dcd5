"""`vs6577 iso9283`: the test paths and poses run n times at each speed, and their figures.

Each run goes through the offline pipeline (the driver's simulated servo, or a servo YAML such as
`vs6577 identify` writes); the path files are written beside the report, so the same paths run
over ROS with `vs6577 experiment --path`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vs6577_driver.servo_params import ServoParams

from .. import offline
from ..paths import Trajectory, check, parse, sample
from .characteristics import corner_figures, path_figures, pose_figures, velocity_figures
from .cube import Cube, path_specs, pose_spec

NS = 1_000_000_000


def _runs(traj: Trajectory, servo: ServoParams, repeat: int, command_delay_s: float) -> list[offline.OfflineResult]:
    """n runs of one path; each run its own noise seed, so a noisy servo scatters."""
    return [
        offline.run(
            traj, servo=replace(servo, seed=servo.seed + k), command_delay_s=command_delay_s, estimate_lags=False
        )
        for k in range(repeat)
    ]


def _attained(res: offline.OfflineResult) -> tuple[np.ndarray, np.ndarray]:
    """(times s from the path's start, positions) of a run's output."""
    t0 = res.report["windows_ns"][next(iter(res.report["windows_ns"]))][0]
    return (res.out_t - t0) / NS, res.out_pose[:, :3, 3]


def _phase(traj: Trajectory, name: str) -> np.ndarray:
    return traj.positions[traj.phase == traj.phases.index(name)]


SPEED_BASELINE_S = 0.02  # speeds from positions this far apart: a noisy servo's sample-to-sample steps are noise
SETTLE_S = 0.3  # after the command reaches its speed, the servo's (~0.1 s) lag and overshoot settle
LAG_ALLOWANCE_S = 0.05  # the attained path keeps its speed a lag past the command's steady end


def path_test(traj: Trajectory, runs: Sequence[offline.OfflineResult], speed: float, line: bool) -> dict[str, Any]:
    """AT_p, RT_p of the test segment; on the line, AV, RV, FV along its constant-speed middle."""
    command = _phase(traj, "test")
    attained = [_attained(r)[1] for r in runs]
    pf = path_figures(command, attained)
    out: dict[str, Any] = {"AT_p_mm": 1e3 * pf.at_m, "RT_p_mm": 1e3 * pf.rt_m, "points": pf.points}
    if not line:
        return out
    # the command's constant-speed part, begun late enough that the servo's lag has settled
    t_cmd = traj.t[traj.phase == traj.phases.index("test")]
    steady = t_cmd[1:][np.linalg.norm(np.diff(command, axis=0), axis=1) * traj.rate_hz >= 0.999 * speed]
    if steady.size == 0:
        raise ValueError(f"the line never reaches its speed {speed:g} m/s: lengthen it or lower the speed")
    a, b = float(steady[0]) + SETTLE_S, float(steady[-1]) + LAG_ALLOWANCE_S
    speeds = []
    for r in runs:
        t, p = _attained(r)
        m = max(1, round(SPEED_BASELINE_S / float(np.median(np.diff(t)))))
        v = np.linalg.norm(p[m:] - p[:-m], axis=1) / (t[m:] - t[:-m])
        tm = 0.5 * (t[m:] + t[:-m])
        speeds.append(v[(tm > a) & (tm < b)])
    av, rv, fv = velocity_figures(speed, speeds)
    return out | {"AV_pct": av, "RV_pct": rv, "FV_pct": fv}


def corner_test(traj: Trajectory, runs: Sequence[offline.OfflineResult]) -> dict[str, Any]:
    """CR and CO at the rectangle's three inner corners: the worst corner, the mean over the runs."""
    crs, cos = [], []
    for k in (1, 2, 3):
        side = _phase(traj, f"side_{k}")
        corner = side[-1]
        nxt = _phase(traj, f"side_{k + 1}")
        first, second = side[-1] - side[0], nxt[-1] - nxt[0]
        # from the first side's start to the middle of the second: clear of the next corner (and of
        # the move home after the last side), with the servo's lag well inside it
        a, b = traj.windows[f"side_{k}"][0], sum(traj.windows[f"side_{k + 1}"]) / 2.0
        per_run = []
        for r in runs:
            t, p = _attained(r)
            per_run.append(corner_figures(corner, first, second, p[(t >= a) & (t <= b)]))
        crs.append(float(np.mean([c for c, _ in per_run])))
        cos.append(float(np.mean([o for _, o in per_run])))
    return {"CR_mm": 1e3 * max(crs), "CO_mm": 1e3 * max(cos)}


def pose_test(traj: Trajectory, runs: Sequence[offline.OfflineResult]) -> dict[str, Any]:
    """AP_p and RP_l at P1..P5: the position at the end of each hold."""
    out = {}
    for k in range(1, 6):
        name = f"P{k}"
        end = traj.windows[name][1]
        commanded = _phase(traj, name)[-1]
        got = []
        for r in runs:
            t, p = _attained(r)
            got.append(p[int(np.searchsorted(t, end)) - 1])
        ap, rp = pose_figures(commanded, np.array(got))
        out[name] = {"AP_p_mm": 1e3 * ap, "RP_l_mm": 1e3 * rp}
    return out


def run(
    cube: Cube,
    speeds_pct: Sequence[float],
    rated_mps: float,
    repeat: int,
    out_dir: Path,
    servo: ServoParams | None = None,
    command_delay_s: float = 0.0,
) -> dict[str, Any]:
    """Every test path at every speed and the pose test, ``repeat`` times each; the report."""
    servo = servo or ServoParams()
    paths_dir = out_dir / "paths"
    paths_dir.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {
        "cube": {"centre_m": list(cube.centre), "size_m": cube.size},
        "repeat": repeat,
        "rated_speed_mps": rated_mps,
        "paths": {},
    }
    for pct in speeds_pct:
        v = rated_mps * pct / 100.0
        for name, data in path_specs(cube, v).items():
            key = f"{name}_{pct:g}"
            data = {"name": key, **data}
            (paths_dir / f"{key}.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
            traj = sample(parse(data, key))
            check(traj)
            runs = _runs(traj, servo, repeat, command_delay_s)
            fig = corner_test(traj, runs) if name == "rectangle" else path_test(traj, runs, v, name == "line")
            report["paths"][key] = {"path": name, "speed_pct": pct, "speed_mps": v, **fig}
    data = {"name": "poses", **pose_spec(cube)}
    (paths_dir / "poses.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    traj = sample(parse(data, "poses"))
    check(traj)
    report["poses"] = pose_test(traj, _runs(traj, servo, repeat, command_delay_s))
    return report


def table(report: dict[str, Any]) -> str:
    """The report as markdown tables (mm and %)."""
    lines = [
        f"cube: centre {report['cube']['centre_m']} m, edge {report['cube']['size_m']:.3f} m; "
        f"n = {report['repeat']} runs each; rated speed {report['rated_speed_mps']:g} m/s",
        "",
        "| path | speed | AT_p mm | RT_p mm | AV % | RV % | FV % | CR mm | CO mm |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def cell(d: dict[str, Any], k: str, digits: int = 4) -> str:
        return f"{d[k]:.{digits}f}" if k in d else ""

    for d in report["paths"].values():
        lines.append(
            f"| {d['path']} | {d['speed_pct']:g} % ({d['speed_mps']:.3f} m/s) | {cell(d, 'AT_p_mm')} | "
            f"{cell(d, 'RT_p_mm')} | {cell(d, 'AV_pct', 2)} | {cell(d, 'RV_pct', 2)} | {cell(d, 'FV_pct', 2)} | "
            f"{cell(d, 'CR_mm')} | {cell(d, 'CO_mm')} |"
        )
    lines += ["", "| pose | AP_p mm | RP_l mm |", "|---|---|---|"]
    for name, d in report["poses"].items():
        lines.append(f"| {name} | {d['AP_p_mm']:.4f} | {d['RP_l_mm']:.4f} |")
    return "\n".join(lines) + "\n"
