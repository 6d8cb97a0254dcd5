"""`vs6577 iso9283`: the test paths and poses run n times at each speed, and their figures.

Each run goes through the offline pipeline (the driver's simulated servo, or a servo YAML such as
`vs6577 identify` writes), or over ROS as `vs6577 experiment --path` runs it (the simulated
servo or the controller emulator); the path files are written beside the report.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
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


@dataclass(frozen=True)
class Attained:
    """One run's attained positions, timed from its path's start."""

    t: np.ndarray  # (N,) s
    p: np.ndarray  # (N, 3) m


class IsoRunError(RuntimeError):
    """A run whose figures cannot be trusted (run health), or that a signal stopped."""


@dataclass(frozen=True)
class Offline:
    """Runs through the offline pipeline; each run its own noise seed, so a noisy servo scatters."""

    servo: ServoParams
    command_delay_s: float = 0.03

    def __call__(self, traj: Trajectory, file: Path, repeat: int) -> list[Attained]:
        out = []
        for k in range(repeat):
            servo = replace(self.servo, seed=self.servo.seed + k)
            r = offline.run(traj, servo=servo, command_delay_s=self.command_delay_s, estimate_lags=False)
            t0 = min(a for a, _ in r.report["windows_ns"].values())
            out.append(Attained((r.out_t - t0) / NS, r.out_pose[:, :3, 3]))
        return out


@dataclass(frozen=True)
class OverRos:
    """Runs as `vs6577 experiment --path` does: the nodes over DDS, the driver in sim mode, against
    the controller emulator (``emulator``: tcp, udp or a baud rate), or as ``overrides`` set it (a
    controller: driver.mode serial and its port); each run a bag of its own."""

    out_dir: Path
    emulator: str = ""
    noise_rad: float = 0.0
    overrides: dict[str, dict[str, Any]] | None = None  # node parameters, as `--set` gives them
    env: dict[str, str] | None = None

    def __call__(self, traj: Trajectory, file: Path, repeat: int) -> list[Attained]:
        from .. import experiment
        from ..bag import load

        out = []
        for k in range(repeat):
            overrides = {node: dict(p) for node, p in (self.overrides or {}).items()}
            if self.noise_rad:
                overrides.setdefault("driver", {}).update(noise_rad=self.noise_rad, seed=k)
            settings = experiment.Settings(
                out_dir=self.out_dir / "runs" / file.stem / f"run_{k + 1}",
                profile="",
                path=str(file.resolve()),
                overrides=overrides,
                emulator=self.emulator,
                one_process=not self.emulator,
                env=self.env,
                quiet=True,
            )
            rep = experiment.run(settings, plots_too=False)
            if experiment.interrupted(rep):
                raise IsoRunError(f"{file.stem} run {k + 1} was interrupted")
            if not rep["run"]["valid"]:
                raise IsoRunError(f"{file.stem} run {k + 1} cannot be trusted: {'; '.join(rep['run']['reasons'])}")
            data = load(settings.out_dir / "bag")
            t0 = min(a for a, _ in data.windows_ns.values())
            out.append(Attained((data.output.t - t0) / NS, data.output.v[:, :3]))
        return out


Runner = Callable[[Trajectory, Path, int], list[Attained]]


def _phase(traj: Trajectory, name: str) -> np.ndarray:
    return traj.positions[traj.phase == traj.phases.index(name)]


SPEED_BASELINE_S = 0.02  # speeds from positions this far apart: a noisy servo's sample-to-sample steps are noise
SETTLE_S = 0.3  # after the command reaches its speed, the servo's (~0.1 s) lag and overshoot settle
LAG_ALLOWANCE_S = 0.05  # the attained path keeps its speed a lag past the command's steady end


def path_test(traj: Trajectory, runs: Sequence[Attained], speed: float, line: bool) -> dict[str, Any]:
    """AT_p, RT_p of the test segment; on the line, AV, RV, FV along its constant-speed middle."""
    command = _phase(traj, "test")
    attained = [r.p for r in runs]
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
        t, p = r.t, r.p
        m = max(1, round(SPEED_BASELINE_S / float(np.median(np.diff(t)))))
        v = np.linalg.norm(p[m:] - p[:-m], axis=1) / (t[m:] - t[:-m])
        tm = 0.5 * (t[m:] + t[:-m])
        speeds.append(v[(tm > a) & (tm < b)])
    av, rv, fv = velocity_figures(speed, speeds)
    return out | {"AV_pct": av, "RV_pct": rv, "FV_pct": fv}


def corner_test(traj: Trajectory, runs: Sequence[Attained]) -> dict[str, Any]:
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
            t, p = r.t, r.p
            per_run.append(corner_figures(corner, first, second, p[(t >= a) & (t <= b)]))
        crs.append(float(np.mean([c for c, _ in per_run])))
        cos.append(float(np.mean([o for _, o in per_run])))
    return {"CR_mm": 1e3 * max(crs), "CO_mm": 1e3 * max(cos)}


def pose_test(traj: Trajectory, runs: Sequence[Attained]) -> dict[str, Any]:
    """AP_p and RP_l at P1..P5: the position at the end of each hold."""
    out = {}
    for k in range(1, 6):
        name = f"P{k}"
        end = traj.windows[name][1]
        commanded = _phase(traj, name)[-1]
        got = []
        for r in runs:
            t, p = r.t, r.p
            got.append(p[int(np.searchsorted(t, end)) - 1])
        ap, rp = pose_figures(commanded, np.array(got))
        out[name] = {"AP_p_mm": 1e3 * ap, "RP_l_mm": 1e3 * rp}
    return out


TESTS = ("line", "circle_large", "circle_small", "rectangle", "poses")


def run(
    cube: Cube,
    speeds_pct: Sequence[float],
    rated_mps: float,
    repeat: int,
    out_dir: Path,
    runner: Runner,
    tests: Sequence[str] = TESTS,
    label: str = "offline",
) -> dict[str, Any]:
    """The chosen tests (every path at every speed, and the pose test), ``repeat`` runs each by
    ``runner``; the report. Each path file is written to ``out_dir/paths`` first."""
    paths_dir = out_dir / "paths"
    paths_dir.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {
        "runs": label,
        "cube": {"centre_m": list(cube.centre), "size_m": cube.size},
        "repeat": repeat,
        "rated_speed_mps": rated_mps,
        "paths": {},
    }

    def prepared(key: str, data: dict[str, Any]) -> tuple[Trajectory, Path]:
        data = {"name": key, **data}
        file = paths_dir / f"{key}.yaml"
        file.write_text(yaml.safe_dump(data, sort_keys=False))
        traj = sample(parse(data, key))
        check(traj)
        return traj, file

    for pct in speeds_pct:
        v = rated_mps * pct / 100.0
        for name, data in path_specs(cube, v).items():
            if name not in tests:
                continue
            traj, file = prepared(f"{name}_{pct:g}", data)
            runs = runner(traj, file, repeat)
            fig = corner_test(traj, runs) if name == "rectangle" else path_test(traj, runs, v, name == "line")
            report["paths"][file.stem] = {"path": name, "speed_pct": pct, "speed_mps": v, **fig}
    if "poses" in tests:
        traj, file = prepared("poses", pose_spec(cube))
        report["poses"] = pose_test(traj, runner(traj, file, repeat))
    return report


def table(report: dict[str, Any]) -> str:
    """The report as markdown tables (mm and %)."""
    lines = [
        f"cube: centre {report['cube']['centre_m']} m, edge {report['cube']['size_m']:.3f} m; "
        f"n = {report['repeat']} runs each ({report['runs']}); rated speed {report['rated_speed_mps']:g} m/s",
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
    if "poses" in report:
        lines += ["", "| pose | AP_p mm | RP_l mm |", "|---|---|---|"]
        for name, d in report["poses"].items():
            lines.append(f"| {name} | {d['AP_p_mm']:.4f} | {d['RP_l_mm']:.4f} |")
    return "\n".join(lines) + "\n"
