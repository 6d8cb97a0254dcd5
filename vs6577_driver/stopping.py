"""The stop of a followed trajectory (a cancel, a path tolerance, an empty joint_trajectory)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

from vs6577_driver.joint_trajectory import Plan, Segment
from vs6577_kinematics.model import RobotModel


def stopping(q: Sequence[float], v: Sequence[float], start_ns: int, model: RobotModel, fraction: float = 1.0) -> Plan:
    """A stop from (q, v) at start_ns: each joint decelerates at ``fraction`` of its acceleration
    limit until it rests, as joint_trajectory_controller's decelerate-on-cancel does (each joint on
    its own: the shortest stop). The joints' stop times are the segments' knots; between them a
    joint's position is exactly quadratic (or still)."""
    amax = [a * fraction for a in model.acceleration]
    stop_s = [abs(x) / a for x, a in zip(v, amax)]
    knots = sorted({0.0, *(t for t in stop_s if t > 0.0)})
    if len(knots) == 1:
        knots.append(1e-3)  # already at rest: a 1 ms hold
    pos, vel = [float(x) for x in q], [float(x) for x in v]
    segments: list[Segment] = []
    for a, b in itertools.pairwise(knots):
        h = b - a
        dec = [-(1.0 if x > 0 else -1.0) * m / 2 if x != 0.0 else 0.0 for x, m in zip(vel, amax)]
        segments.append((tuple(pos), tuple(vel), tuple(dec), (0.0,) * 6))
        pos = [p + x * h + c * h * h for p, x, c in zip(pos, vel, dec)]
        vel = [0.0 if s <= b + 1e-12 else x + 2 * c * h for x, c, s in zip(vel, dec, stop_s)]
    # No clamp to the joint limits is needed: a followed trajectory was checked to come to rest
    # inside them with at most these decelerations, and no stop is shorter than this one.
    return Plan(start_ns, knots, segments, q, pos)
