"""A path file: named segments, each a phase of every report. Read and checked field by field.

::

    name: square
    start: {pose: {xyz: [0.35, 0.0, 0.60], rpy_deg: [0, 180, 0]}}   # or home, or {joints_deg: [...]}
    rate_hz: 1024
    profiles: {slow: {side_1: 8.0}}       # optional: durations by segment name, chosen by name
    segments:
      - {name: side_1, line: {xyz: [0.35, 0.1, 0.60]}, speed: 0.05, accel: 0.5, law: trapezoid}
      - {name: rest, dwell: {}, duration_s: 1.0}

Kinds: ``move_joint`` (``joints_deg`` / ``joints`` or ``start``/``home``), ``move_pose`` (``xyz``,
``rpy_deg`` / ``rpy``: moved in joint space), ``line`` (``xyz``, optional ``rpy_deg`` to slerp to),
``arc`` / ``circle`` (``centre``, ``normal``, ``radius``, ``angle_deg``; circle: 360), ``dwell``,
``tum`` (``file``: timed poses ``t x y z qx qy qz qw``). Timing: ``duration_s``, or ``speed`` and
``accel`` (m/s and m/s^2 for Cartesian segments, fractions of each joint's limits for joint moves),
and ``law``: ``trapezoid`` (with ``ramp``, the ramp fraction, when timed by duration), ``quintic``
or ``constant``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from vs6577_common import config_yaml

from .laws import LAWS

KINDS = ("move_joint", "move_pose", "line", "arc", "circle", "dwell", "tum")
CARTESIAN = ("line", "arc", "circle", "tum")
_TIMING = ("duration_s", "speed", "accel", "law", "ramp")
# "overall" is the report's whole-run row; "done" is what trajectory_phase says after the last phase
RESERVED = ("overall", "done")


class PathError(ValueError):
    """A path that cannot be run: what is wrong, where, and what is allowed."""


@dataclass(frozen=True)
class Pose:
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float] | None  # None in a line: the orientation is held


@dataclass(frozen=True)
class Segment:
    name: str
    kind: str
    joints: tuple[float, ...] | str | None = None  # move_joint: radians, or "start" / "home"
    pose: Pose | None = None  # move_pose, line (a line slerps to pose.rpy where it has one)
    centre: tuple[float, float, float] | None = None  # arc
    normal: tuple[float, float, float] | None = None
    radius: float = 0.0
    angle: float = 0.0  # rad, signed about the normal
    samples: tuple[tuple[float, ...], ...] = ()  # tum: (t, x, y, z, qx, qy, qz, qw)
    duration_s: float | None = None
    speed: float | None = None
    accel: float | None = None
    law: str = "trapezoid"
    ramp: float = 0.1


@dataclass(frozen=True)
class PathSpec:
    name: str
    start: tuple[float, ...] | Pose | str  # joints (rad), a pose, or "home"
    segments: tuple[Segment, ...]
    rate_hz: float = 1024.0
    profiles: dict[str, dict[str, float]] = field(default_factory=dict)
    source: str = ""  # the file it was read from

    def with_profile(self, name: str) -> PathSpec:
        """The path with the named profile's durations in place of its own."""
        if name not in self.profiles:
            raise PathError(f"path {self.name!r} has no profile {name!r}; it has {sorted(self.profiles) or 'none'}")
        durations = self.profiles[name]
        segs = tuple(replace(s, duration_s=durations.get(s.name, s.duration_s)) for s in self.segments)
        return replace(self, segments=segs)


def _number(v: Any, where: str, lo: float = -math.inf, hi: float = math.inf, open_lo: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise PathError(f"{where} must be a finite number, got {v!r}")
    x = float(v)
    if x < lo or x > hi or (open_lo and x == lo):
        bound = f"{'(' if open_lo else '['}{lo:g}, {hi:g}]"
        raise PathError(f"{where} must be in {bound}, got {x:g}")
    return x


def _vector(v: Any, n: int, where: str) -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise PathError(f"{where} must be a list of {n} numbers, got {v!r}")
    return tuple(_number(x, f"{where}[{i}]") for i, x in enumerate(v))


def _angles(d: dict[str, Any], key: str, n: int, where: str) -> tuple[float, ...] | None:
    """d[key] in radians or d[key + '_deg'] in degrees (not both); None when neither."""
    if key in d and f"{key}_deg" in d:
        raise PathError(f"{where}: give {key} (rad) or {key}_deg, not both")
    if f"{key}_deg" in d:
        return tuple(math.radians(x) for x in _vector(d[f"{key}_deg"], n, f"{where}.{key}_deg"))
    if key in d:
        return _vector(d[key], n, f"{where}.{key}")
    return None


def _keys(d: Any, allowed: tuple[str, ...], where: str) -> dict[str, Any]:
    if not isinstance(d, dict):
        raise PathError(f"{where} must be a mapping, got {d!r}")
    unknown = sorted(set(d) - set(allowed))
    if unknown:
        raise PathError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")
    return d


def _pose(d: Any, where: str, rpy_required: bool = True) -> Pose:
    d = _keys(d, ("xyz", "rpy", "rpy_deg"), where)
    if "xyz" not in d:
        raise PathError(f"{where}: xyz is required")
    xyz = _vector(d["xyz"], 3, f"{where}.xyz")
    rpy = _angles(d, "rpy", 3, where)
    if rpy is None and rpy_required:
        raise PathError(f"{where}: rpy (rad) or rpy_deg is required")
    return Pose((xyz[0], xyz[1], xyz[2]), None if rpy is None else (rpy[0], rpy[1], rpy[2]))


def _joints(v: Any, where: str) -> tuple[float, ...] | str:
    if v in ("start", "home"):
        return str(v)
    d = _keys(v, ("joints", "joints_deg"), where)
    q = _angles(d, "joints", 6, where)
    if q is None:
        raise PathError(f"{where}: joints (rad) or joints_deg, or the word start or home, is required")
    return q


def _tum(d: dict[str, Any], where: str, base: Path | None) -> tuple[tuple[float, ...], ...]:
    d = _keys(d, ("file",), where)
    if "file" not in d or not isinstance(d["file"], str):
        raise PathError(f"{where}: file (a TUM text file: t x y z qx qy qz qw per line) is required")
    p = Path(d["file"])
    if not p.is_absolute() and base is not None:
        p = base / p
    try:
        lines = p.read_text().splitlines()
    except OSError as exc:
        raise PathError(f"{where}: cannot read {p}: {exc.strerror or exc}") from None
    rows: list[tuple[float, ...]] = []
    header = False
    for i, line in enumerate(lines, 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        try:
            row = tuple(float(x) for x in parts)
        except ValueError:
            if not rows and not header:  # a CSV's column names
                header = True
                continue
            raise PathError(f"{p}:{i}: not eight numbers: {line.strip()!r}") from None
        if len(row) != 8 or not all(math.isfinite(x) for x in row):
            raise PathError(f"{p}:{i}: expected eight finite numbers (t x y z qx qy qz qw), got {line.strip()!r}")
        if abs(math.hypot(*row[4:]) - 1.0) > 1e-3:
            raise PathError(f"{p}:{i}: the quaternion (qx qy qz qw) is not of unit norm ({math.hypot(*row[4:]):.6g})")
        if rows and row[0] <= rows[-1][0]:
            raise PathError(f"{p}:{i}: times must increase, {row[0]:g} follows {rows[-1][0]:g}")
        rows.append(row)
    if len(rows) < 2:
        raise PathError(f"{p}: needs at least two timed poses, has {len(rows)}")
    return tuple(rows)


def _segment(raw: Any, k: int, base: Path | None) -> Segment:
    where = f"segment {k + 1}"
    if not isinstance(raw, dict):
        raise PathError(f"{where} must be a mapping, got {raw!r}")
    kinds = [key for key in raw if key in KINDS]
    if len(kinds) != 1:
        raise PathError(f"{where}: give exactly one of {list(KINDS)}, got {kinds or 'none'}")
    kind = kinds[0]
    name = raw.get("name", f"{kind}_{k + 1}")
    if not isinstance(name, str) or not name or name in RESERVED:
        raise PathError(f"{where}: name must be a non-empty string other than {list(RESERVED)}, got {name!r}")
    where = f"segment {k + 1} ({name!r}, {kind})"
    _keys(raw, (kind, "name", *_TIMING), where)
    body = raw[kind] if raw[kind] is not None else {}
    fields: dict[str, Any] = {}
    if kind == "move_joint":
        fields["joints"] = _joints(body, f"{where}.{kind}")
    elif kind == "move_pose":
        fields["pose"] = _pose(body, f"{where}.{kind}")
    elif kind == "line":
        fields["pose"] = _pose(body, f"{where}.{kind}", rpy_required=False)
    elif kind in ("arc", "circle"):
        b = _keys(body, ("centre", "normal", "radius", "angle", "angle_deg"), f"{where}.{kind}")
        for key in ("centre", "radius"):
            if key not in b:
                raise PathError(f"{where}: {key} is required")
        normal = _vector(b.get("normal", [0.0, 0.0, 1.0]), 3, f"{where}.normal")
        if math.hypot(*normal) < 1e-9:
            raise PathError(f"{where}: normal must not be zero")
        if "angle" in b and "angle_deg" in b:
            raise PathError(f"{where}: give angle (rad) or angle_deg, not both")
        if "angle" not in b and "angle_deg" not in b and kind == "arc":
            raise PathError(f"{where}: angle (rad) or angle_deg is required")
        angle = (
            [_number(b["angle"], f"{where}.angle")]
            if "angle" in b
            else [math.radians(_number(b["angle_deg"], f"{where}.angle_deg"))]
            if "angle_deg" in b
            else None
        )
        fields.update(
            centre=_vector(b["centre"], 3, f"{where}.centre"),
            normal=normal,
            radius=_number(b["radius"], f"{where}.radius (m)", 0.0, 2.0, open_lo=True),
            angle=angle[0] if angle else 2.0 * math.pi,
        )
        kind = "arc"
    elif kind == "dwell":
        _keys(body, (), f"{where}.dwell")
    else:
        fields["samples"] = _tum(body, f"{where}.tum", base)
    timing = _timing(raw, kind, where)
    return Segment(name=name, kind=kind, **fields, **timing)


def _timing(raw: dict[str, Any], kind: str, where: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    law = raw.get("law", "quintic" if kind in ("move_joint", "move_pose") else "trapezoid")
    if law not in LAWS:
        raise PathError(f"{where}: law must be one of {list(LAWS)}, got {law!r}")
    out["law"] = law
    if "ramp" in raw:
        out["ramp"] = _number(raw["ramp"], f"{where}: ramp (fraction of the duration)", 0.0, 0.5)
    if "duration_s" in raw:
        out["duration_s"] = _number(raw["duration_s"], f"{where}: duration_s", 0.0, 3600.0, open_lo=True)
    joint = kind in ("move_joint", "move_pose")
    unit = "fraction of the joint limits" if joint else "m/s, m/s^2"
    for key, hi in (("speed", 1.0 if joint else 10.0), ("accel", 1.0 if joint else 100.0)):
        if key in raw:
            out[key] = _number(raw[key], f"{where}: {key} ({unit})", 0.0, hi, open_lo=True)
    if kind == "tum":
        if set(out) & {"duration_s", "speed", "accel"}:
            raise PathError(f"{where}: a tum segment is timed by its file; drop duration_s, speed and accel")
    elif kind == "dwell":
        if "duration_s" not in out:
            raise PathError(f"{where}: a dwell needs duration_s")
    elif "duration_s" in out and ("speed" in out or "accel" in out):
        raise PathError(f"{where}: give duration_s, or speed and accel, not both")
    elif "duration_s" not in out and not ("speed" in out and "accel" in out):
        raise PathError(f"{where}: give duration_s, or both speed and accel")
    return out


def parse(data: Any, source: str = "", base: Path | None = None) -> PathSpec:
    """A path from its YAML data; PathError with the field and what is allowed."""
    top = _keys(data, ("name", "start", "rate_hz", "profiles", "segments"), source or "path")
    name = top.get("name", Path(source).stem if source else "path")
    start: tuple[float, ...] | Pose | str
    raw_start = top.get("start", "home")
    if raw_start == "home":
        start = "home"
    elif isinstance(raw_start, dict) and "pose" in raw_start:
        _keys(raw_start, ("pose",), "start")
        start = _pose(raw_start["pose"], "start.pose")
    else:
        q = _joints(raw_start, "start")
        if isinstance(q, str):
            raise PathError("start must be home, {pose: {...}} or {joints_deg: [...]}")
        start = q
    segs = top.get("segments")
    if not isinstance(segs, list) or not segs:
        raise PathError(f"{source or 'path'}: segments must be a non-empty list")
    segments = tuple(_segment(s, k, base) for k, s in enumerate(segs))
    names = [s.name for s in segments]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise PathError(f"segment names must be unique (each is a phase of the report): {dup} repeat")
    profiles = _profiles(top.get("profiles", {}), names)
    rate = _number(top.get("rate_hz", 1024.0), "rate_hz", 1.0, 10000.0)
    return PathSpec(name=str(name), start=start, segments=segments, rate_hz=rate, profiles=profiles, source=source)


def _profiles(raw: Any, names: list[str]) -> dict[str, dict[str, float]]:
    raw = _keys(raw, tuple(raw) if isinstance(raw, dict) else (), "profiles")
    out = {}
    for pname, durations in raw.items():
        d = _keys(durations, tuple(names), f"profiles.{pname} (durations by segment name)")
        out[str(pname)] = {k: _number(v, f"profiles.{pname}.{k}", 0.0, 3600.0, open_lo=True) for k, v in d.items()}
    return out


def load_path(file: str | Path) -> PathSpec:
    """Read a path file; PathError naming the file and what is wrong."""
    p = Path(file)
    try:
        data = config_yaml.read(p, "path file")
    except config_yaml.ConfigError as exc:
        raise PathError(str(exc)) from None
    try:
        return parse(data, str(p), p.parent)
    except PathError as exc:
        raise PathError(f"{p}: {exc}") from None
