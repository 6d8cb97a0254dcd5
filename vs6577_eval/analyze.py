"""`vs6577 analyze` and `vs6577 recover`: everything recomputed from bags.

Bags: a rosbag2 directory (MCAP or SQLite3) or a single .mcap/.db3 file, from this
package or from `ros2 bag record` with the same topics. MCAP is read with the
fast scanner (mcapscan), SQLite3 through rosbags; both decode in bulk (bulk.py).
"""

from __future__ import annotations

import csv
import json
import struct
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vs6577_kinematics.model import JOINT_NAMES

from . import bulk, cdr, health, mcapscan, metrics, report
from .bagio import TYPESTORE, BagData, open_writer, read_custom_data, read_metadata
from .metrics import PHASES, Track
from .report import mm

POSE = "geometry_msgs/msg/PoseStamped"
JOINTS = "sensor_msgs/msg/JointState"
DEFAULT_TOPICS = {"reference": "reference_pose", "output": "fk_pose", "command": "joint_command", "joints": "joint_states"}


class AnalysisError(ValueError):
    """A bag that cannot be analysed: the message says what is missing or wrong."""


@dataclass
class Source:
    path: Path  # what the user named
    mcap: Path | None  # the MCAP file, if the storage is MCAP
    bag_dir: Path | None  # the rosbag2 directory, if there is one
    storage: str


def locate(path: Path) -> Source:
    p = Path(path)
    if not p.exists():
        raise AnalysisError(f"{p}: no such bag (give a rosbag2 directory or a .mcap / .db3 file)")
    if p.is_file():
        if p.suffix == ".mcap":
            return Source(p, p, p.parent if (p.parent / "metadata.yaml").exists() else None, "mcap")
        if p.suffix == ".db3":
            if not (p.parent / "metadata.yaml").exists():
                raise AnalysisError(f"{p}: an SQLite3 bag needs its metadata.yaml beside it")
            return Source(p, None, p.parent, "sqlite3")
        raise AnalysisError(f"{p}: not a bag file (expected .mcap or .db3, or a bag directory)")
    mcaps = sorted(p.glob("*.mcap"))
    if (p / "metadata.yaml").exists():
        try:
            info = read_metadata(p / "metadata.yaml")
        except ValueError as exc:
            raise AnalysisError(f"{exc}; `vs6577 recover {p}` rebuilds it from the MCAP data") from None
        storage = info.get("storage_identifier", "")
        if storage == "mcap":
            rel = info.get("relative_file_paths") or []
            if not isinstance(rel, list):
                raise AnalysisError(f"{p}/metadata.yaml: relative_file_paths must be a list of file names")
            files = [p / str(f) for f in rel] or mcaps
            if len(files) == 1 and not files[0].exists():
                raise AnalysisError(f"{p}/metadata.yaml names {files[0].name}, which is not there")
            if len(files) != 1:
                raise AnalysisError(f"{p}: split bags ({len(files)} files) are not supported; merge them first")
            return Source(p, files[0], p, "mcap")
        if storage == "sqlite3":
            return Source(p, None, p, "sqlite3")
        raise AnalysisError(f"{p}: storage_identifier {storage!r} in metadata.yaml is not supported (mcap, sqlite3 are)")
    if len(mcaps) == 1:  # a killed run: data without metadata
        return Source(p, mcaps[0], None, "mcap")
    raise AnalysisError(f"{p}: no metadata.yaml and no single .mcap file: not a rosbag2 bag")


def joint_order(names: Sequence[str]) -> list[int] | None:
    """Column indices that put ``names`` in joint_1..joint_6 order; None when already in order or not those six."""
    if list(names) == list(JOINT_NAMES) or sorted(names) != sorted(JOINT_NAMES):
        return None
    return [list(names).index(n) for n in JOINT_NAMES]


def _match(topics: Sequence[str], name: str) -> str | None:
    want = "/" + name.strip("/")
    for t in topics:
        if t == want:
            return t
    for t in topics:
        if t.endswith(want):
            return t
    return None


def _progress_bar(label: str) -> Callable[[int, int], None]:
    state = {"last": -1}

    def show(done: int, total: int) -> None:
        pct = int(100 * done / max(total, 1))
        if pct != state["last"] and sys.stderr.isatty():
            state["last"] = pct
            bar = "#" * (pct // 4)
            sys.stderr.write(f"\r{label} [{bar:<25}] {pct:3d}%")
            if pct == 100:
                sys.stderr.write("\n")
            sys.stderr.flush()

    return show


def load(path: Path, topics: dict[str, str] | None = None, progress: bool = False) -> BagData:
    """The experiment's topics of one bag as stamped tracks (bulk-decoded), with what run health needs."""
    names = dict(DEFAULT_TOPICS, **(topics or {}))
    src = locate(Path(path))
    raw: dict[str, tuple[str, list[bytes] | np.ndarray]] = {}  # topic -> (msgtype, messages)
    log_times: dict[str, np.ndarray] = {}  # topic -> receipt (log) time of each message
    counts: dict[str, int] = {}
    problems: list[str] = []
    if src.mcap is not None:
        sc = _scan(src.mcap, progress)
        for t, top in sc.topics.items():
            raw[t] = (top.channel.msgtype, top.block if top.block is not None and top.block.size else top.raw())
            log_times[t] = top.log_time
            counts[t] = len(top)
        problems += [f"bag: {line}" for line in sc.skipped]
        if not sc.complete:
            print(f"note: {src.mcap} ends early (a killed run?); using its {sc.messages} complete messages. `vs6577 recover` rebuilds a full bag.", file=sys.stderr)
    else:
        from rosbags.rosbag2 import Reader

        assert src.bag_dir is not None  # locate() gives an SQLite3 bag its directory
        try:
            with Reader(src.bag_dir) as reader:
                buckets: dict[str, list[bytes]] = {c.topic: [] for c in reader.connections}
                stamps: dict[str, list[int]] = {c.topic: [] for c in reader.connections}
                types = {c.topic: c.msgtype for c in reader.connections}
                for conn, t_ns, payload in reader.messages():
                    buckets[conn.topic].append(bytes(payload))
                    stamps[conn.topic].append(t_ns)
        except Exception as exc:  # rosbags raises its own error types for damaged databases
            raise AnalysisError(f"{src.bag_dir}: cannot read the SQLite3 bag: {exc}") from None
        raw = {t: (types[t], b) for t, b in buckets.items()}
        log_times = {t: np.asarray(v, dtype=np.int64) for t, v in stamps.items()}
        counts = {t: len(b) for t, b in buckets.items()}
    available = sorted(raw)

    def pick(role: str, msgtype: str, required: bool) -> str | None:
        t = _match(available, names[role])
        if t is None:
            if required:
                raise AnalysisError(f"{path}: no topic {names[role]!r} ({role}); the bag has {available}. Choose it with --{role}-topic")
            return None
        if raw[t][0] != msgtype:
            raise AnalysisError(f"{path}: topic {t} is {raw[t][0]}, expected {msgtype} for the {role}")
        return t

    def rows(msgs: list[bytes] | np.ndarray) -> list[bytes]:
        return [r.tobytes() for r in msgs] if isinstance(msgs, np.ndarray) else msgs

    streams: dict[str, health.Stream] = {}

    def poses(t: str, role: str) -> Track:
        msgs = raw[t][1]
        ts, vals = bulk.pose_block(msgs) if isinstance(msgs, np.ndarray) else bulk.pose_stamped(msgs)
        streams[role] = health.Stream.of(ts, log_times[t])
        return Track.of(ts, vals)

    def joints(t: str | None, role: str) -> Track | None:
        if t is None or counts.get(t, 0) == 0:
            return None
        msgs = raw[t][1]
        ts, vals, names_ = bulk.joint_block(msgs) if isinstance(msgs, np.ndarray) else bulk.joint_state(msgs)
        streams[role] = health.Stream.of(ts, log_times[t])
        order = joint_order(names_)
        if order is not None:
            vals = vals[:, order]
        return Track.of(ts, vals)

    ref_t = pick("reference", POSE, True)
    out_t = pick("output", POSE, True)
    cmd_t = pick("command", JOINTS, False)
    js_t = pick("joints", JOINTS, False)
    assert ref_t is not None and out_t is not None
    try:
        custom = read_custom_data(src.bag_dir) if src.bag_dir is not None else {}
    except ValueError as exc:
        raise AnalysisError(str(exc)) from None
    trajectory: dict[str, Any] | None = None
    wt = _match(available, "trajectory_windows")
    try:
        if "vs6577_windows" in custom:
            trajectory = json.loads(custom["vs6577_windows"])
        elif wt is not None and counts.get(wt):
            trajectory = json.loads(cdr.string(rows(raw[wt][1])[-1]))
        windows = {k: (int(a), int(b)) for k, (a, b) in trajectory["windows_ns"].items()} if trajectory else {}
    except (ValueError, KeyError, TypeError, cdr.CdrError) as exc:
        raise AnalysisError(f"{path}: unreadable phase windows (vs6577_windows / trajectory_windows): {exc}") from None
    ph_t = _match(available, "trajectory_phase")
    phases = [(0, cdr.string(r)) for r in rows(raw[ph_t][1])] if ph_t else []
    ds_t = _match(available, health.DRIVER_STATUS_TOPIC)
    statuses = (health.parse_status(cdr.string(r)) for r in rows(raw[ds_t][1])) if ds_t else ()
    driver = [st for st in statuses if st is not None]
    data = BagData(
        reference=poses(ref_t, "reference_pose"),
        output=poses(out_t, "fk_pose"),
        command=joints(cmd_t, "joint_command"),
        joints=joints(js_t, "joint_states"),
        windows_ns=windows,
        counts=counts,
        custom=custom,
        phases=phases,
        streams=streams,
        trajectory=trajectory,
        driver=driver,
        problems=problems,
    )
    if not data.windows_ns and len(data.reference):
        # a bag from elsewhere: the whole reference span is one window
        data.windows_ns = {"circle": (int(data.reference.t[0]), int(data.reference.t[-1]))}
        print(f"note: {path} has no phase windows (trajectory_windows); analysing it as one phase", file=sys.stderr)
    return data


def _scan(mcap: Path, progress: bool = False) -> mcapscan.Scan:
    """The MCAP scan, each problem it met printed as a warning; AnalysisError for a file it cannot read."""
    try:
        sc = mcapscan.scan(mcap, _progress_bar(f"reading {mcap.name}") if progress else None)
    except mcapscan.McapError as exc:
        raise AnalysisError(str(exc)) from None
    except (struct.error, IndexError, ValueError, UnicodeDecodeError) as exc:
        raise AnalysisError(f"{mcap}: damaged MCAP records ({type(exc).__name__}: {exc}); try `vs6577 recover`") from None
    for line in sc.problems:
        print(f"warning: {mcap}: {line}", file=sys.stderr)
    return sc


def analyse(data: BagData, lag: bool = True, partial: bool = False) -> dict[str, Any]:
    """The report of one run, with its `run` health section.

    partial: metrics that cannot be computed at all (no overlap of reference and output:
    a run stopped before the arm moved) give a report with no phase figures instead of an error.
    """
    try:
        rep = metrics.evaluate(data.reference, data.output, data.windows_ns, data.command, data.joints, estimate_lags=lag)
    except metrics.MetricsError as exc:
        if not partial:
            raise AnalysisError(str(exc)) from None
        rep = {"phases": {}, "windows_ns": {k: [a, b] for k, (a, b) in data.windows_ns.items()}, "no_figures": str(exc)}
    rep["counts"] = {k.strip("/"): v for k, v in data.counts.items()}
    s = data.streams
    rep["run"] = health.assess(
        health.RunInputs(
            reference=s.get("reference_pose", health.Stream.of([], [])),
            command=s.get("joint_command"),
            joint_states=s.get("joint_states"),
            fk_pose=s.get("fk_pose"),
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
    t, e = metrics.error_series(data.reference, data.output)
    ref_at, _ = metrics.interpolate(data.reference, t, cols=3)
    masks = metrics.phase_masks(t, data.windows_ns)
    phase = np.full(t.shape[0], "", dtype=object)
    for name, m in masks.items():
        phase[m] = name
    out_v = data.output.v[np.isin(data.output.t, t), :3]
    with (out / "samples.csv").open("w", newline="") as f:
        f.write("stamp_ns,phase,ref_x,ref_y,ref_z,out_x,out_y,out_z,err_x,err_y,err_z\n")
        # one %-format per row through map(): ~4x faster than csv.writer for 440k rows
        fmt = "%d,%s" + ",%.10g" * 9
        rows = zip(t.tolist(), phase.tolist(), *ref_at.T.tolist(), *out_v.T.tolist(), *e.T.tolist())
        f.write("\n".join(map(fmt.__mod__, rows)))
        f.write("\n")
    with (out / "phases.csv").open("w", newline="") as f:
        w = csv.writer(f)
        keys = ["n"] + [f"{k}_{a}" for k in ("rmse_m", "max_abs_m", "mean_m", "p95_m") for a in metrics.AXES] + ["lag_s", "rmse_compensated_3d_m"]
        w.writerow(["phase", *keys])
        for name, ph in rep["phases"].items():
            vals = [ph["n"]] + [ph[k][a] for k in ("rmse_m", "max_abs_m", "mean_m", "p95_m") for a in metrics.AXES]
            vals += [ph.get("lag_s", ""), ph.get("rmse_compensated_m", {}).get("3d", "")]
            w.writerow([name, *vals])
    written += [out / "samples.csv", out / "phases.csv"]
    if plots_too:
        from . import plots

        written += plots.make_all(data, rep, out)
    return written


def compare(named: Sequence[tuple[str, dict[str, Any]]]) -> tuple[str, dict[str, Any]]:
    """A table of several runs' RMSE (mm) per phase: markdown text and a JSON-able dict."""
    lines = ["| run | phase | n | RMSE x | RMSE y | RMSE z | RMSE 3d | max 3d | lag ms |", "|---|---|---|---|---|---|---|---|---|"]
    table: dict[str, Any] = {}
    for name, rep in named:
        table[name] = {}
        for phase in (*PHASES, "overall"):
            ph = rep["phases"].get(phase)
            if ph is None:
                continue
            table[name][phase] = {"rmse_m": ph["rmse_m"], "max_abs_m": ph["max_abs_m"], "lag_s": ph.get("lag_s")}
            r = ph["rmse_m"]
            lag = f"{1e3 * ph['lag_s']:.1f}" if "lag_s" in ph else ""
            cells = [mm(r[a], 4) for a in ("x", "y", "z", "3d")] + [mm(ph["max_abs_m"]["3d"], 3)]
            lines.append(f"| {name} | {phase} | {ph['n']} | " + " | ".join(cells) + f" | {lag} |")
    return "\n".join(lines) + "\n", table


def repeatability(datas: Sequence[BagData], phase: str = "circle", points: int = 720) -> dict[str, float]:
    """Path accuracy AT and path repeatability RT on one phase, in the spirit of ISO 9283 (m).

    Each run's phase is resampled at the same fractions of its window; the mean of the
    runs is the barycentre path. AT = max distance of the barycentre from the reference;
    RT = max over the path of (mean + 3 std) of the runs' distances from the barycentre.
    """
    if len(datas) < 2:
        raise AnalysisError("repeatability needs at least two runs of the same path")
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
    return {"runs": len(datas), "phase": phase, "path_accuracy_AT_m": float(at.max()), "path_repeatability_RT_m": float(rt.max())}


def recover(path: Path, out: Path | None = None) -> tuple[Path, dict[str, int], mcapscan.Scan]:
    """Rebuild a complete bag (metadata, index) from the MCAP data a killed writer left."""
    from rosbags.rosbag2.enums import StoragePlugin

    p = Path(path)
    mcaps = sorted(p.glob("*.mcap")) if p.is_dir() else []
    # a damaged metadata.yaml is what recovery replaces: do not insist on reading it
    src = Source(p, mcaps[0], p, "mcap") if len(mcaps) == 1 else locate(p)
    if src.mcap is None:
        raise AnalysisError(f"{path}: recovery reads MCAP bags (an SQLite3 bag keeps what it committed)")
    sc = _scan(src.mcap)
    if sc.messages == 0:
        raise AnalysisError(f"{src.mcap}: no complete chunk on disk: nothing to recover")
    base = src.bag_dir or src.mcap.parent
    dest = Path(out) if out else base.with_name(base.name + "_recovered")
    if dest.exists():
        raise AnalysisError(f"{dest} exists already: choose another --out")
    writer = open_writer(dest, StoragePlugin.MCAP)
    counts: dict[str, int] = {}
    conns = {}
    skipped = []
    for topic, top in sc.topics.items():
        if top.channel.msgtype not in TYPESTORE.types:
            skipped.append(f"{topic} ({top.channel.msgtype})")
            continue
        conns[topic] = writer.add_connection(topic, top.channel.msgtype, typestore=TYPESTORE)
    # write in time order across topics, as a recorder would have
    order = []
    for topic, top in sc.topics.items():
        if topic in conns:
            order.append((top.log_time, np.full(len(top), len(order))))
    names = [t for t in sc.topics if t in conns]
    times = np.concatenate([o[0] for o in order])
    which = np.concatenate([o[1] for o in order])
    index = np.concatenate([np.arange(len(sc.topics[t])) for t in names])
    raws = {t: sc.topics[t] for t in names}
    for k in np.argsort(times, kind="stable"):
        t = names[which[k]]
        top = raws[t]
        data = top.block[index[k]].tobytes() if top.block is not None else top.items[index[k]]  # type: ignore[index]
        writer.write(conns[t], int(times[k]), data)
        counts[t] = counts.get(t, 0) + 1
    wt = _match(names, "trajectory_windows")
    if wt is not None:
        writer.set_custom_data("vs6577_windows", cdr.string(raws[wt].raw()[-1]))
    writer.set_custom_data("vs6577_recovered_from", str(src.mcap))
    writer.close()
    if skipped:
        print(f"note: skipped topics of unknown types: {skipped}", file=sys.stderr)
    return dest, counts, sc
