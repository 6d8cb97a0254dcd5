"""Joint trajectories (trajectory_msgs/JointTrajectory) as the driver follows them.

A trajectory is checked whole before anything moves: joints by name in any order (exactly the
six), positions finite and inside the joint limits, times strictly increasing, and no segment
faster than the joints' velocity limits; the first failure is the reason it is refused. It then
starts from the set-point the arm has when it arrives (so a new trajectory takes over the rest
of an old one without a jump) and is sampled at the servo rate: linearly between points with
positions only (as ros2_control's trajectory controller does), by cubic Hermite segments where
the points carry velocities. The servo's own velocity and acceleration limits still apply.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

from vs6577_kinematics.model import JOINT_NAMES, RobotModel

NS = 1_000_000_000
# a waypoint at the start position within this (rad) is the start, not a jump to refuse
SAME_POINT_RAD = 1e-6


class TrajectoryError(ValueError):
    """A trajectory that cannot be followed: the message says which point or joint, and why."""


@dataclass(frozen=True)
class Point:
    time_s: float  # from the trajectory's start
    positions: tuple[float, ...]  # joint_1 .. joint_6, rad
    velocities: tuple[float, ...] | None = None  # rad/s, or None: positions only


@dataclass(frozen=True)
class Plan:
    start_ns: int
    points: tuple[Point, ...]  # the first is the start set-point at time 0

    @property
    def end_ns(self) -> int:
        return self.start_ns + round(self.points[-1].time_s * NS)

    def sample(self, t_ns: int) -> list[float]:
        """The set-point at time t_ns (held at the first point before the start, at the last after)."""
        t = (t_ns - self.start_ns) / NS
        pts = self.points
        if t <= 0.0:
            return list(pts[0].positions)
        if t >= pts[-1].time_s:
            return list(pts[-1].positions)
        k = bisect.bisect_right([p.time_s for p in pts], t) - 1
        a, b = pts[k], pts[k + 1]
        h = b.time_s - a.time_s
        s = (t - a.time_s) / h
        if a.velocities is None or b.velocities is None:
            return [qa + s * (qb - qa) for qa, qb in zip(a.positions, b.positions, strict=True)]
        h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
        return [
            h00 * qa + h10 * h * va + h01 * qb + h11 * h * vb
            for qa, va, qb, vb in zip(a.positions, a.velocities, b.positions, b.velocities, strict=True)
        ]


def plan(
    joint_names: Sequence[str],
    points: Sequence[tuple[float, Sequence[float], Sequence[float]]],
    start_q: Sequence[float],
    start_ns: int,
    model: RobotModel,
) -> Plan:
    """A Plan from a trajectory's joint names and (time_from_start s, positions, velocities) points."""
    names = list(joint_names)
    if sorted(names) != sorted(JOINT_NAMES):
        raise TrajectoryError(f"joint_names must be {list(JOINT_NAMES)} in any order, got {names}")
    order = [names.index(n) for n in JOINT_NAMES]
    if not points:
        raise TrajectoryError("the trajectory has no points")
    out = [Point(0.0, tuple(float(v) for v in start_q))]
    for i, (t, pos, vel) in enumerate(points):
        where = f"point {i} (t = {t:g} s)"
        if len(pos) != 6 or (vel and len(vel) != 6):
            raise TrajectoryError(f"{where}: needs 6 positions (and 6 velocities or none)")
        q = tuple(float(pos[j]) for j in order)
        v = tuple(float(vel[j]) for j in order) if vel else None
        if not all(math.isfinite(x) for x in (*q, *(v or ()))):
            raise TrajectoryError(f"{where}: NaN or Inf")
        for j, x in enumerate(q):
            if not (model.lower[j] - 1e-9 <= x <= model.upper[j] + 1e-9):
                lo, hi = model.lower[j], model.upper[j]
                raise TrajectoryError(f"{where}: {JOINT_NAMES[j]} = {x:.4f} rad outside [{lo:.4f}, {hi:.4f}]")
        prev = out[-1]
        if t <= prev.time_s:
            if i == 0 and t == 0.0 and max(abs(a - b) for a, b in zip(q, prev.positions)) <= SAME_POINT_RAD:
                out[0] = Point(0.0, q, v)  # a first point at the start position: where it starts
                continue
            raise TrajectoryError(
                f"{where}: times must increase (after {prev.time_s:g} s); only a point at the start "
                "position may have time 0"
            )
        for j in range(6):
            speed = abs(q[j] - prev.positions[j]) / (t - prev.time_s)
            if speed > model.velocity[j] * (1 + 1e-9):
                raise TrajectoryError(
                    f"{where}: {JOINT_NAMES[j]} would move at {speed:.3f} rad/s from the point before; "
                    f"its limit is {model.velocity[j]:.3f} rad/s"
                )
        out.append(Point(float(t), q, v))
    if out[0].velocities is None and any(p.velocities is not None for p in out[1:]):
        out[0] = Point(0.0, out[0].positions, (0.0,) * 6)  # starting from rest
    return Plan(start_ns, tuple(out))
