"""Joint trajectories (trajectory_msgs/JointTrajectory) as the driver follows them.

A trajectory is checked whole before anything moves, and refused with the first reason found:
joints by name in any order (exactly the six), at most ``max_points`` points, every number
finite, positions inside the joint limits, velocities (and accelerations, where given) inside the
speed and acceleration limits, times strictly increasing, and the last point at rest.

Between points the set-point follows a cubic through each point's position and velocity
(ros2_control's joint_trajectory_controller does the same for position + velocity points). Where
the points carry positions only, the velocities are derived as a monotone cubic does (Fritsch-
Carlson): zero where a joint turns round or at the last point, so the path never overshoots a
waypoint, and smooth through it otherwise. Given accelerations are checked, not interpolated.
Every segment is then checked at its extremes, not only at its knots: the largest position, speed
and acceleration of each cubic stay inside the limits, so no sample taken at any rate leaves them
(a set-point's speed and acceleration over a cycle are means of the cubic's own).

Checking happens in two steps so the large part can run off the servo loop: ``prepare`` checks
the trajectory on its own; ``join`` starts it from the arm's set-point and velocity (a new
trajectory takes over the rest of an old one without a jump), checking only the segments that
depend on where the arm is. Sampling costs O(1) while time moves forward, O(log n) on a jump.
"""

# long: a trajectory's checks, its cubic segments and the Plan that samples them share the one segment form
from __future__ import annotations

import bisect
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from vs6577_kinematics.model import JOINT_NAMES, RobotModel

NS = 1_000_000_000
# a waypoint at the start position within this (rad) is the start, not a jump to refuse
SAME_POINT_RAD = 1e-6
# the last point's speed (rad/s) that counts as at rest: the set-point holds it after the end
AT_REST = 1e-6
# a limit is kept to this relative margin (rounding of the cubic's own arithmetic)
MARGIN = 1e-9
MAX_POINTS = 20_000
# points converted in one C call on the planner thread (~1 ms at a time)
BLOCK = 1024


class TrajectoryError(ValueError):
    """A trajectory that cannot be followed: the message says which point or joint, and why."""


@dataclass(frozen=True)
class Prepared:
    """A trajectory checked on its own, in joint_1..joint_6 order, not yet joined to the arm."""

    times: np.ndarray  # (n,) s from the trajectory's start, increasing; only times[0] may be 0
    q: np.ndarray  # (n, 6) rad
    v: np.ndarray  # (n, 6) rad/s; derived (positions only) except v[0], which join sets
    derived: bool  # True: velocities derived from the positions
    # made here, off the servo loop, so that join's cost does not grow with the points
    times_list: list[float]
    tail: list[Segment]  # the segments between points k and k + 1 for k >= 1


def _where(i: int, t: float) -> str:
    return f"point {i} (t = {t:g} s)"


def prepare(
    joint_names: Sequence[str],
    times: Sequence[float] | np.ndarray,
    positions: Sequence[Sequence[float]],
    velocities: Sequence[Sequence[float]] | None,
    model: RobotModel,
    accelerations: Sequence[Sequence[float]] | None = None,
    max_points: int = MAX_POINTS,
) -> Prepared:
    """Check a trajectory's points (per point: time_from_start s, positions, velocities or [],
    accelerations or []); TrajectoryError names the first that fails."""
    names = list(joint_names)
    if sorted(names) != sorted(JOINT_NAMES):
        raise TrajectoryError(f"joint_names must be {list(JOINT_NAMES)} in any order, got {names}")
    n = len(times)
    if n == 0:
        raise TrajectoryError("the trajectory has no points")
    if n > max_points:
        raise TrajectoryError(
            f"the trajectory has {n} points; at most {max_points} are followed (max_trajectory_points)"
        )
    order = [names.index(j) for j in JOINT_NAMES]
    t = np.asarray(times, dtype=float)
    q = _block("positions", positions, n, order, required=True)
    v = _block("velocities", velocities, n, order, required=False)
    a = _block("accelerations", accelerations, n, order, required=False)
    assert q is not None
    _check_values(t, q, v, a, model)
    _check_times(t, v)
    derived = v is None
    if v is None:
        v = np.zeros_like(q)
        if n > 2:
            v[1:-1] = _monotone_slopes(t, q)
    else:
        v = v.copy()
    v[-1] = 0.0
    # segments that do not depend on the arm: all but start -> 0, and 0 -> 1 when v[0] is derived
    first = 1 if derived else 0
    _check_segments(
        t[first:], q[first:], v[first:], model, lambda k: f"between point {first + k} and point {first + k + 1}"
    )
    return Prepared(t, q, v, derived, t.tolist(), _coefficients(t[1:], q[1:], v[1:]))


def _check_values(t: np.ndarray, q: np.ndarray, v: np.ndarray | None, a: np.ndarray | None, model: RobotModel) -> None:
    """Every number finite; positions, velocities and accelerations inside the arm's limits."""
    bad = ~np.isfinite(t)
    for arr in (q, v, a):
        if arr is not None:
            bad |= ~np.isfinite(arr).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise TrajectoryError(f"{_where(i, float(t[i]))}: NaN or Inf")
    lo, hi = np.asarray(model.lower), np.asarray(model.upper)
    vmax, amax = np.asarray(model.velocity), np.asarray(model.acceleration)
    _first_outside(q, lo - 1e-9, hi + 1e-9, t, "{name} = {x:.4g} rad outside [{lo:.4f}, {hi:.4f}]")
    if v is not None:
        _first_outside(
            v,
            -vmax * (1 + MARGIN),
            vmax * (1 + MARGIN),
            t,
            "{name} velocity {x:.4g} rad/s beyond its limit {hi:.3f} rad/s",
        )
    if a is not None:
        _first_outside(
            a,
            -amax * (1 + MARGIN),
            amax * (1 + MARGIN),
            t,
            "{name} acceleration {x:.4g} rad/s^2 beyond its limit {hi:.3f} rad/s^2",
        )


def _check_times(t: np.ndarray, v: np.ndarray | None) -> None:
    """Times from start not negative and increasing; the last point at rest."""
    n = t.shape[0]
    if t[0] < 0.0:
        raise TrajectoryError(f"{_where(0, float(t[0]))}: times from start must not be negative")
    steps = np.diff(t)
    if (steps <= 0).any():
        i = int(np.argmax(steps <= 0)) + 1
        raise TrajectoryError(
            f"{_where(i, float(t[i]))}: times must increase (after {t[i - 1]:g} s); only a point at the start "
            "position may have time 0"
        )
    if v is not None and (np.abs(v[-1]) > AT_REST).any():
        j = int(np.argmax(np.abs(v[-1]) > AT_REST))
        raise TrajectoryError(
            f"{_where(n - 1, float(t[-1]))}: the last point must be at rest (the arm holds it), but "
            f"{JOINT_NAMES[j]} has velocity {v[-1, j]:.4g} rad/s"
        )


def _block(
    label: str, rows: Sequence[Sequence[float]] | None, n: int, order: list[int], required: bool
) -> np.ndarray | None:
    """Per-point values as an (n, 6) array in joint order; None when no point has any."""
    if rows is None:
        return None
    lens = [len(r) for r in rows]
    if not required and not any(lens):
        return None
    if len(rows) != n:
        raise TrajectoryError(f"{len(rows)} points have {label} but the trajectory has {n} points")
    bad = next((k for k, m in enumerate(lens) if m != 6), None)
    if bad is not None:
        rule = f"every point needs 6 {label}" + ("" if required else " or every point none")
        has = next((k for k, m in enumerate(lens) if m == 6), None)
        also = f" (point {has} has 6)" if has is not None and not required else ""
        raise TrajectoryError(f"point {bad}: {lens[bad]} {label}{also}; {rule}")
    # in blocks, as _coefficients: the servo loop shares this process's GIL
    return np.concatenate([np.asarray(rows[k : k + BLOCK], dtype=float) for k in range(0, n, BLOCK)])[:, order]


def _first_outside(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, t: np.ndarray, text: str) -> None:
    out = (x < lo) | (x > hi)
    if out.any():
        i, j = (int(k) for k in np.argwhere(out)[0])
        msg = text.format(name=JOINT_NAMES[j], x=x[i, j], lo=float(lo[j]), hi=float(hi[j]))
        raise TrajectoryError(f"{_where(i, float(t[i]))}: {msg}")


def _monotone_slopes(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Fritsch-Carlson velocities at the interior points 1..n-2: zero where a secant changes sign
    (a turning point stays a waypoint, never overshot), a weighted harmonic mean otherwise."""
    h = np.diff(t)[:, None]
    d = np.diff(q, axis=0) / h
    h0, h1 = h[:-1], h[1:]
    d0, d1 = d[:-1], d[1:]
    w1, w2 = 2 * h1 + h0, h1 + 2 * h0
    same = d0 * d1 > 0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # a tiny slope: the mean is ~0
        v = np.where(same, (w1 + w2) / (w1 / np.where(same, d0, 1.0) + w2 / np.where(same, d1, 1.0)), 0.0)
    return v


def _check_segments(
    t: np.ndarray, q: np.ndarray, v: np.ndarray, model: RobotModel, label: Callable[[int], str]
) -> None:
    """Each cubic between consecutive points, at its extremes: position within the joint limits,
    speed and acceleration within theirs. ``label(k)`` names segment k (points k and k + 1)."""
    if len(t) >= 2:
        _check(np.diff(t)[:, None], q[:-1], q[1:], v[:-1], v[1:], model, label)


def _cubic(
    h: np.ndarray, q0: np.ndarray, q1: np.ndarray, v0: np.ndarray, v1: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The Hermite cubic's c2, c3 over a segment of length h: q0 + v0 t + c2 t^2 + c3 t^3 meets
    (q1, v1) at t = h."""
    return (3 * (q1 - q0) / h - 2 * v0 - v1) / h, (2 * (q0 - q1) / h + v0 + v1) / (h * h)


def _check(
    h: np.ndarray,
    q0: np.ndarray,
    q1: np.ndarray,
    v0: np.ndarray,
    v1: np.ndarray,
    model: RobotModel,
    label: Callable[[int], str],
) -> None:
    c2, c3 = _cubic(h, q0, q1, v0, v1)
    # acceleration is linear in time: its extremes are at the ends
    acc = np.maximum(np.abs(2 * c2), np.abs(2 * c2 + 6 * c3 * h))
    # speed is quadratic: the ends, and the vertex where it lies inside the segment
    with np.errstate(divide="ignore", invalid="ignore"):
        tv = np.where(c3 != 0, -c2 / (3 * np.where(c3 != 0, c3, 1.0)), -1.0)
    inside = (tv > 0) & (tv < h)
    vpeak = np.where(inside, np.abs(v0 + 2 * c2 * tv + 3 * c3 * tv * tv), 0.0)
    speed = np.maximum(np.maximum(np.abs(v0), np.abs(v1)), vpeak)
    # position: the ends, and where the speed is zero inside the segment
    lo_q, hi_q = np.minimum(q0, q1), np.maximum(q0, q1)
    disc = (2 * c2) ** 2 - 12 * c3 * v0
    root = np.sqrt(np.maximum(disc, 0.0))
    for sign in (1.0, -1.0):
        with np.errstate(divide="ignore", invalid="ignore"):
            tr = np.where(
                c3 != 0,
                (-2 * c2 + sign * root) / (6 * np.where(c3 != 0, c3, 1.0)),
                np.where(c2 != 0, -v0 / (2 * np.where(c2 != 0, c2, 1.0)), -1.0),
            )
        ok = (disc >= 0) & (tr > 0) & (tr < h)
        qe = q0 + v0 * tr + c2 * tr * tr + c3 * tr**3
        lo_q = np.where(ok, np.minimum(lo_q, qe), lo_q)
        hi_q = np.where(ok, np.maximum(hi_q, qe), hi_q)
    lo, hi = np.asarray(model.lower), np.asarray(model.upper)
    vmax, amax = np.asarray(model.velocity), np.asarray(model.acceleration)
    checks = (
        (
            (lo_q < lo - 1e-9) | (hi_q > hi + 1e-9),
            "would leave its joint limits [{lo:.4f}, {hi:.4f}] rad (reaching {x:.4f})",
        ),
        (speed > vmax * (1 + MARGIN), "would move at {x:.3f} rad/s; its limit is {vmax:.3f} rad/s"),
        (acc > amax * (1 + MARGIN), "would accelerate at {x:.3f} rad/s^2; its limit is {amax:.3f} rad/s^2"),
    )
    for bad, text in checks:
        if bad.any():
            k, j = (int(i) for i in np.argwhere(bad)[0])
            if "limits" in text:
                x = float(lo_q[k, j] if lo_q[k, j] < lo[j] - 1e-9 else hi_q[k, j])
            else:
                x = float((speed if "move" in text else acc)[k, j])
            detail = text.format(lo=lo[j], hi=hi[j], x=x, vmax=vmax[j], amax=amax[j])
            raise TrajectoryError(f"{label(k)}: {JOINT_NAMES[j]} {detail}; give the points more time")


# a cubic segment as pure-Python tuples (position, velocity, c2, c3 per joint), so a sample is
# pure Python: p(tau) = q + tau (v + tau (c2 + tau c3))
Segment = tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...]]


def _coefficients(t: np.ndarray, q: np.ndarray, v: np.ndarray) -> list[Segment]:
    """The cubic between each pair of consecutive points.

    Made in blocks: one C call over all the points of a large trajectory would hold the GIL, and so
    the servo loop of the process, for tens of milliseconds."""
    out: list[Segment] = []
    for a in range(0, len(t) - 1, BLOCK):
        b = min(a + BLOCK + 1, len(t))
        h = np.diff(t[a:b])[:, None]
        q0, v0 = q[a : b - 1], v[a : b - 1]
        c2, c3 = _cubic(h, q0, q[a + 1 : b], v0, v[a + 1 : b])
        rows = (map(tuple, x.tolist()) for x in (q0, v0, c2, c3))
        out += zip(*rows)
    return out


class Plan:
    """A trajectory joined to the arm: cubic segments from the start set-point, sampled by time."""

    def __init__(
        self, start_ns: int, times: list[float], segments: list[Segment], first: Sequence[float], last: Sequence[float]
    ) -> None:
        self.start_ns = start_ns
        self.times = times  # times[0] == 0: the start set-point
        self.end_ns = start_ns + round(times[-1] * NS)
        self._seg = segments
        self._first = tuple(float(x) for x in first)
        self._last = tuple(float(x) for x in last)
        self._k = 0
        # knots, segments, first and last point as arrays, once positions_at is asked
        self._arrays: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def _segment(self, t: float) -> int:
        k, times = self._k, self.times
        if not (times[k] <= t < times[k + 1]):
            k = k + 1 if k + 2 < len(times) and times[k + 1] <= t < times[k + 2] else bisect.bisect_right(times, t) - 1
            self._k = k = min(max(k, 0), len(times) - 2)
        return k

    def sample(self, t_ns: int) -> list[float]:
        """The set-point at t_ns (held at the start before it, at the last point after)."""
        t = (t_ns - self.start_ns) / NS
        if t <= 0.0:
            return list(self._first)
        if t >= self.times[-1]:
            return list(self._last)
        k = self._segment(t)
        tau = t - self.times[k]
        q0, v0, c2, c3 = self._seg[k]
        return [a + tau * (b + tau * (c + tau * d)) for a, b, c, d in zip(q0, v0, c2, c3)]

    def velocity(self, t_ns: int) -> list[float]:
        """The set-point's velocity at t_ns (the start's before it, zero after the end)."""
        t = (t_ns - self.start_ns) / NS
        if t >= self.times[-1]:
            return [0.0] * 6
        if t <= 0.0:
            return list(self._seg[0][1])
        k = self._segment(t)
        tau = t - self.times[k]
        _, v0, c2, c3 = self._seg[k]
        return [b + tau * (2 * c + 3 * tau * d) for b, c, d in zip(v0, c2, c3)]

    def positions_at(self, t_ns: np.ndarray) -> np.ndarray:
        """``sample`` of many times at once: t_ns (..., 6) ns, column j a time for joint j; the
        positions there (..., 6). (Feedforward reads a trajectory at some 3-60 times a joint for
        each set-point, which one sample call each would cost a cycle.)"""
        if self._arrays is None:
            arr = [np.asarray(x, dtype=float) for x in (self.times, self._seg, self._first, self._last)]
            self._arrays = arr[0], arr[1], arr[2], arr[3]
        knots, c, first, last = self._arrays  # c: (segments, 4, 6)
        t = (np.asarray(t_ns, dtype=float) - self.start_ns) / NS
        k = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(self._seg) - 1)
        tau = t - knots[k]
        j = np.broadcast_to(np.arange(6), t.shape)
        out: np.ndarray = c[k, 0, j] + tau * (c[k, 1, j] + tau * (c[k, 2, j] + tau * c[k, 3, j]))
        out = np.where(t <= 0.0, first[j], out)
        out = np.where(t >= knots[-1], last[j], out)
        return out

    def acceleration(self, t_ns: int) -> list[float]:
        """The set-point's acceleration at t_ns (zero outside the trajectory)."""
        t = (t_ns - self.start_ns) / NS
        if t >= self.times[-1] or t < 0.0:
            return [0.0] * 6
        k = self._segment(t)
        tau = t - self.times[k]
        _, _, c2, c3 = self._seg[k]
        return [2 * c + 6 * tau * d for c, d in zip(c2, c3)]


def join(prep: Prepared, start_q: Sequence[float], start_v: Sequence[float], start_ns: int, model: RobotModel) -> Plan:
    """The Plan that starts from the arm's set-point (start_q, moving at start_v) at start_ns.

    A first point at time 0 must be at the start position; it is the start, taken at the arm's
    own velocity. Only the (at most two) segments that depend on the start are made and checked
    here, in time that does not grow with the points: prepare made and checked the rest."""
    sq = np.asarray([float(x) for x in start_q])
    sv = np.asarray([float(x) for x in start_v])
    if not (np.isfinite(sq).all() and np.isfinite(sv).all()):
        raise TrajectoryError("the arm's set-point is not finite; the driver holds (call enable)")
    t, q, v = prep.times[:3], prep.q[:3].copy(), prep.v[:3].copy()
    label: Callable[[int], str]
    if t[0] == 0.0:
        if np.abs(q[0] - sq).max() > SAME_POINT_RAD:
            raise TrajectoryError(
                f"{_where(0, 0.0)}: times must increase (after 0 s); only a point at the start position may have time 0"
            )
        # point 0 is the start; point 1's velocity stays as prepare derived it (point 0 within 1 urad)
        q[0], v[0] = sq, sv
        head_t, head_q, head_v = t[:2], q[:2], v[:2]
        times = prep.times_list

        def label(k: int) -> str:
            return f"between point {k} and point {k + 1}"

    else:
        head_t, head_q, head_v = np.r_[0.0, t[:2]], np.vstack([sq, q[:2]]), np.vstack([sv, v[:2]])
        if prep.derived and len(head_t) == 3:
            head_v[1] = _monotone_slopes(np.r_[0.0, t[:2]], np.vstack([sq, q[:2]]))[0]
        times = [0.0, *prep.times_list]

        def label(k: int) -> str:
            return "from the start set-point to point 0" if k == 0 else f"between point {k - 1} and point {k}"

    _check_segments(head_t, head_q, head_v, model, label)
    return Plan(start_ns, times, _coefficients(head_t, head_q, head_v) + prep.tail, sq.tolist(), prep.q[-1].tolist())


def plan(
    joint_names: Sequence[str],
    points: Sequence[tuple[float, Sequence[float], Sequence[float]]],
    start_q: Sequence[float],
    start_ns: int,
    model: RobotModel,
    start_v: Sequence[float] | None = None,
    max_points: int = MAX_POINTS,
) -> Plan:
    """``prepare`` then ``join``, from (time_from_start s, positions, velocities) points."""
    prep = prepare(
        joint_names,
        [float(p[0]) for p in points],
        [list(p[1]) for p in points],
        [list(p[2]) for p in points],
        model,
        max_points=max_points,
    )
    return join(prep, start_q, start_v if start_v is not None else (0.0,) * 6, start_ns, model)
