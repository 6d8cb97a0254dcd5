"""Robot model as data: DH rows, joint limits and tool transform.

The analytic IK in this package is for ortho-parallel arms with a spherical
wrist (the OPW family). Such an arm, written in standard DH, has one fixed
pattern of twists and zero entries; ``RobotModel`` refuses anything else so
that the closed-form solver is never handed an arm it cannot solve.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .share import share_file

# The twists and zero entries that make a standard-DH arm ortho-parallel with a
# spherical wrist, in the orientation the closed-form solver is written for.
OPW_ALPHA = (-math.pi / 2, 0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, 0.0)
_ZERO_D = (1, 2, 4)  # d2, d3, d5 (0-based)
_ZERO_A = (3, 4, 5)  # a4, a5, a6 (0-based)

JOINT_NAMES = ("joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6")


def finite(values: Sequence[float]) -> bool:
    """True when every value is finite, cheaply for a node at 1 kHz: a sum is finite only if every
    term is (a huge finite sum that overflows falls through to the exact test)."""
    return math.isfinite(sum(values)) or all(math.isfinite(x) for x in values)


def order_joints(names: Sequence[str], positions: Sequence[float]) -> tuple[list[float] | None, str]:
    """Positions in joint_1..joint_6 order from a (names, positions) pair in any order, or None and why not.

    Joints that are not the arm's (a gripper's, say) are ignored; each of the six must be named once."""
    names = list(names)
    pos = list(positions)
    if len(pos) != len(names):
        return None, f"{len(names)} names but {len(pos)} positions"
    if names == list(JOINT_NAMES):
        return pos, ""
    order, why = joint_columns(names)
    if order is None:
        return None, why
    return [pos[i] for i in order], ""


def joint_columns(names: Sequence[str]) -> tuple[list[int] | None, str]:
    """Where joint_1..joint_6 stand in ``names`` (other joints ignored), or None and why not."""
    names = list(names)
    missing = [n for n in JOINT_NAMES if n not in names]
    twice = sorted({n for n in JOINT_NAMES if names.count(n) > 1})
    if missing or twice:
        problem = f"missing {missing}" if missing else f"named twice {twice}"
        return None, f"joint names must include each of {list(JOINT_NAMES)} once; {problem} (got {names})"
    return [names.index(n) for n in JOINT_NAMES], ""


class ModelError(ValueError):
    """A robot model that is malformed or outside the OPW family."""


@dataclass(frozen=True)
class DHRow:
    """One standard-DH row: T = Rz(q + offset) Tz(d) Tx(a) Rx(alpha)."""

    d: float
    a: float
    alpha: float
    offset: float


@dataclass(frozen=True, eq=False)
class RobotModel:
    """A six-axis OPW arm. Lengths in metres, angles in radians.

    Compared by identity (eq=False) so it can key caches of derived constants.
    """

    name: str
    dh: tuple[DHRow, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    velocity: tuple[float, ...]
    acceleration: tuple[float, ...]
    home: tuple[float, ...]
    tool: np.ndarray = field(default_factory=lambda: np.eye(4))
    joint_names: tuple[str, ...] = JOINT_NAMES

    def __post_init__(self) -> None:
        if len(self.dh) != 6:
            raise ModelError(f"model {self.name!r}: needs 6 DH rows, got {len(self.dh)}")
        for label, seq in (
            ("lower", self.lower),
            ("upper", self.upper),
            ("velocity", self.velocity),
            ("acceleration", self.acceleration),
            ("home", self.home),
            ("joint_names", self.joint_names),
        ):
            if len(seq) != 6:
                raise ModelError(f"model {self.name!r}: {label} needs 6 values, got {len(seq)}")
        for i, row in enumerate(self.dh):
            for key in ("d", "a", "alpha", "offset"):
                if not math.isfinite(getattr(row, key)):
                    raise ModelError(f"model {self.name!r}: DH row {i + 1} {key} is not finite")
            if abs(_wrap(row.alpha - OPW_ALPHA[i])) > 1e-9:
                raise ModelError(
                    f"model {self.name!r}: DH row {i + 1} alpha={row.alpha:.6f} rad; the OPW solver "
                    f"needs alpha = {OPW_ALPHA[i]:.6f} (pattern -pi/2, 0, -pi/2, +pi/2, -pi/2, 0)"
                )
        for i in _ZERO_D:
            if self.dh[i].d != 0.0:
                raise ModelError(f"model {self.name!r}: d{i + 1} must be 0 for an OPW arm, got {self.dh[i].d}")
        for i in _ZERO_A:
            if self.dh[i].a != 0.0:
                raise ModelError(f"model {self.name!r}: a{i + 1} must be 0 for an OPW arm, got {self.dh[i].a}")
        if self.dh[1].a <= 0.0 or math.hypot(self.dh[2].a, self.dh[3].d) <= 0.0:
            raise ModelError(f"model {self.name!r}: upper arm a2 and forearm (a3, d4) must have positive length")
        for i in range(6):
            lo, hi = self.lower[i], self.upper[i]
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ModelError(
                    f"model {self.name!r}: joint {i + 1} limits must be finite with lower < upper, got [{lo}, {hi}]"
                )
            if not (lo <= self.home[i] <= hi):
                raise ModelError(f"model {self.name!r}: home of joint {i + 1} ({self.home[i]}) is outside [{lo}, {hi}]")
            for label, seq in (("velocity", self.velocity), ("acceleration", self.acceleration)):
                if not (math.isfinite(seq[i]) and seq[i] > 0.0):
                    raise ModelError(f"model {self.name!r}: {label} limit of joint {i + 1} must be > 0, got {seq[i]}")
        tool = np.asarray(self.tool, dtype=float)
        if tool.shape != (4, 4) or not np.all(np.isfinite(tool)):
            raise ModelError(f"model {self.name!r}: tool must be a finite 4x4 matrix")
        rot = tool[:3, :3]
        if np.abs(rot @ rot.T - np.eye(3)).max() > 1e-9 or np.linalg.det(rot) < 0 or np.any(tool[3] != (0, 0, 0, 1)):
            raise ModelError(
                f"model {self.name!r}: tool must be a rigid transform (orthonormal rotation, last row 0 0 0 1)"
            )
        object.__setattr__(self, "tool", tool)
        # Derived once: these are read on every scalar FK/IK call.
        object.__setattr__(self, "_has_tool", not np.array_equal(tool, np.eye(4)))
        object.__setattr__(self, "_offsets", tuple(r.offset for r in self.dh))

    # Derived geometry, named as in the closed-form derivation (see ik.py).
    @property
    def d1(self) -> float:
        return self.dh[0].d

    @property
    def a1(self) -> float:
        return self.dh[0].a

    @property
    def a2(self) -> float:
        return self.dh[1].a

    @property
    def a3(self) -> float:
        return self.dh[2].a

    @property
    def d4(self) -> float:
        return self.dh[3].d

    @property
    def d6(self) -> float:
        return self.dh[5].d

    @property
    def offsets(self) -> tuple[float, ...]:
        return self._offsets  # type: ignore[attr-defined, no-any-return]

    @property
    def has_tool(self) -> bool:
        return self._has_tool  # type: ignore[attr-defined, no-any-return]

    def limits_array(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.lower), np.array(self.upper)

    def within_limits(self, q: Any, tol: float = 1e-9) -> bool:
        qa = np.asarray(q, dtype=float)
        return bool(np.all(qa >= np.array(self.lower) - tol) and np.all(qa <= np.array(self.upper) + tol))


def _wrap(x: float) -> float:
    return (x + math.pi) % (2 * math.pi) - math.pi


def model_from_dict(data: dict[str, Any]) -> RobotModel:
    """Build a model from a mapping (as loaded from YAML).

    Angles in the mapping are in degrees where the key ends in ``_deg``
    (``limits_deg``, ``alpha_deg``...), radians otherwise, so files stay
    readable without guessing units.
    """

    def angles(entry: dict[str, Any], key: str, default: float | None = None) -> float:
        if key + "_deg" in entry:
            return math.radians(float(entry[key + "_deg"]))
        if key in entry:
            return float(entry[key])
        if default is None:
            raise ModelError(f"robot model: missing {key!r} (or {key + '_deg'!r}) in {entry}")
        return default

    def six(key: str, default: Callable[[], tuple[float, ...]] | None = None) -> tuple[float, ...]:
        if key + "_deg" in data:
            vals = [math.radians(float(v)) for v in data[key + "_deg"]]
        elif key in data:
            vals = [float(v) for v in data[key]]
        elif default is not None:
            return default()
        else:
            raise ModelError(f"robot model: missing {key!r} (or {key + '_deg'!r})")
        if len(vals) != 6:
            raise ModelError(f"robot model: {key} needs 6 values, got {len(vals)}")
        return tuple(vals)

    try:
        rows = data["dh"]
    except KeyError:
        raise ModelError("robot model: missing 'dh' (a list of 6 rows with d, a, alpha, offset)") from None
    if not isinstance(rows, list) or len(rows) != 6:
        raise ModelError("robot model: 'dh' must be a list of 6 rows")
    dh = tuple(
        DHRow(
            d=float(r.get("d", 0.0)),
            a=float(r.get("a", 0.0)),
            alpha=angles(r, "alpha"),
            offset=angles(r, "offset", 0.0),
        )
        for r in rows
    )
    if "limits_deg" in data or "limits" in data:
        lim = data["limits_deg"] if "limits_deg" in data else data["limits"]
        scale = math.radians(1.0) if "limits_deg" in data else 1.0
        if len(lim) != 6 or any(len(pair) != 2 for pair in lim):
            raise ModelError("robot model: limits need 6 [lower, upper] pairs")
        lower = tuple(float(p[0]) * scale for p in lim)
        upper = tuple(float(p[1]) * scale for p in lim)
    else:
        raise ModelError("robot model: missing 'limits_deg' (6 [lower, upper] pairs in degrees)")
    tool = np.eye(4)
    if "tool" in data:
        from .pose import pose_matrix

        t = data["tool"]
        tool = pose_matrix(t.get("xyz", (0, 0, 0)), rpy=[math.radians(v) for v in t.get("rpy_deg", (0, 0, 0))])
    return RobotModel(
        name=str(data.get("name", "robot")),
        dh=dh,
        lower=lower,
        upper=upper,
        # another arm without speed bounds gets the VS-6577's (conservative for its class)
        velocity=six("velocity", lambda: VS6577.velocity),
        acceleration=six("acceleration", lambda: VS6577.acceleration),
        home=six("home", lambda: (0.0,) * 6),
        tool=tool,
    )


def load_model(path: str | Path) -> RobotModel:
    """Load an OPW-class arm from a YAML file (see config/vs6577_model.yaml); ConfigError where the
    file cannot be read or is not YAML, ModelError where what it says is not an arm."""
    from vs6577_common import config_yaml

    data = config_yaml.read(path, "robot model")
    if not isinstance(data, dict):
        raise ModelError(f"{path}: expected a mapping at the top level")
    if "robot" in data and isinstance(data["robot"], dict):
        data = data["robot"]
    return model_from_dict(data)


MODEL_FILE = ("config", "vs6577_model.yaml")


def default_model_path() -> Path:
    """config/vs6577_model.yaml of the installed package (or this checkout): the VS-6577's one definition."""
    return share_file(*MODEL_FILE)


# The built-in arm is the shipped model file, so its numbers (DH, limits, speed bounds) are
# written once; the nodes' robot_model parameter loads the same file unless told otherwise.
VS6577 = load_model(default_model_path())
