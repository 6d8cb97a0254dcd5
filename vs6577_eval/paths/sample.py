"""One trajectory engine: a path spec sampled at its rate into reference poses and the joint path.

Segments follow one another; each starts where the one before it ended (its commanded pose and
joints, not a sample). Joint moves interpolate in joint space and their reference pose is the FK
of that joint path, so it is exactly trackable; Cartesian segments are solved sample by sample
from the joints before (``solve_path``), so the branch never changes inside a path. ``step=True``
holds the target of every joint move as its reference for the whole segment, as the paper's
reference did.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vs6577_kinematics.fk import forward, forward_batch
from vs6577_kinematics.ik_batch import inverse_batch
from vs6577_kinematics.model import VS6577, RobotModel
from vs6577_kinematics.pose import matrix_to_quaternion, pose_matrix, quaternions_to_matrices
from vs6577_kinematics.selection import NoSolutionError, solve_nearest, solve_path

from .laws import QUINTIC_PEAK_ACCEL, QUINTIC_PEAK_SPEED, progress
from .spec import PathError, PathSpec, Pose, Segment

ON_ARC_M = 1e-4  # how far from its circle an arc may start (m)
TUM_START_M, TUM_START_RAD = 1e-3, math.radians(1.0)  # how far from the path a tum file may start


@dataclass(frozen=True)
class Trajectory:
    t: np.ndarray  # (N,) s from the start
    poses: np.ndarray  # (N, 4, 4) reference TCP poses in base_link
    q: np.ndarray  # (N, 6) joint path (rad) that realises the reference
    phase: np.ndarray  # (N,) index into phases
    phases: tuple[str, ...]  # the segments' names, in order
    kinds: tuple[str, ...]  # each phase's segment kind
    windows: dict[str, tuple[float, float]]  # phase -> (start, end) s
    name: str
    rate_hz: float
    start_q: np.ndarray  # (6,) the joints the path starts from
    step: bool = False

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def positions(self) -> np.ndarray:
        return self.poses[:, :3, 3]

    @property
    def duration_s(self) -> float:
        return max(b for _, b in self.windows.values())

    def durations(self) -> dict[str, float]:
        return {k: b - a for k, (a, b) in self.windows.items()}


class _UnreachableError(Exception):
    """A sample of a Cartesian segment has no inverse kinematics solution."""

    def __init__(self, index: int) -> None:
        super().__init__(index)
        self.index = index


def _first_unreachable(poses: np.ndarray, model: RobotModel) -> int:
    solutions = inverse_batch(poses, model)  # (N, 8, 6), NaN where a branch has no solution
    none = np.flatnonzero(np.isnan(solutions).any(axis=2).all(axis=1))
    return int(none[0]) if none.size else 0


@dataclass(frozen=True)
class _State:
    q: np.ndarray  # joints where the segment before ended
    T: np.ndarray  # its commanded pose


# a segment planned from where the path is: f(tau) -> (poses, joints, where it ends)
_Run = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, _State]]


def _peaks(law: str, ramp: float) -> tuple[float, float]:
    """(peak ds/dtau, peak |d2s/dtau2|) of a law."""
    if law == "quintic":
        return QUINTIC_PEAK_SPEED, QUINTIC_PEAK_ACCEL
    if law == "constant" or ramp <= 0.0:
        return 1.0, math.inf
    return 1.0 / (1.0 - ramp), math.pi / (2.0 * ramp * (1.0 - ramp))


def _ramp(law: str, length: float, speed: float, accel: float) -> float:
    """The trapezoid's ramp fraction when timed by speed and acceleration: a (1 - cos) ramp to the
    speed v reaches its peak acceleration pi v / (2 t_ramp)."""
    if law != "trapezoid":
        return 0.0
    ramp_s = 0.5 * math.pi * speed / accel
    if length <= speed * ramp_s:  # the speed is never reached: the two ramps meet
        return 0.5
    return ramp_s / (length / speed + ramp_s)


def _timing(seg: Segment, lengths: np.ndarray, speeds: np.ndarray, accels: np.ndarray) -> tuple[float, float]:
    """(duration, ramp): the segment's own, or the shortest that keeps every length within its speed
    and acceleration under the segment's law."""
    if seg.duration_s is not None:
        return seg.duration_s, seg.ramp
    j = int(np.argmax(lengths / speeds))
    ramp = _ramp(seg.law, float(lengths[j]), float(speeds[j]), float(accels[j]))
    sv, sa = _peaks(seg.law, ramp)
    need = lengths * sv / speeds
    if math.isfinite(sa):
        need = np.maximum(need, np.sqrt(lengths * sa / accels))
    duration = float(need.max())
    if duration <= 0.0:
        raise PathError(f"segment {seg.name!r} ({seg.kind}): it does not move; give it a duration_s")
    return duration, ramp


def _rot4(R: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R[:3, :3]
    return T


def _slerp(R0: np.ndarray, R1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(len(s), 3, 3) rotations from R0 to R1 at the fractions s, along the shortest arc."""
    q0, q1 = matrix_to_quaternion(_rot4(R0)), matrix_to_quaternion(_rot4(R1))
    if float(np.dot(q0, q1)) < 0.0:
        q1 = -q1
    theta = math.acos(min(1.0, float(np.dot(q0, q1))))
    if theta < 1e-12:
        return np.broadcast_to(R0[:3, :3], (s.shape[0], 3, 3)).copy()
    w0 = np.sin((1.0 - s) * theta) / math.sin(theta)
    w1 = np.sin(s * theta) / math.sin(theta)
    return quaternions_to_matrices(w0[:, None] * q0 + w1[:, None] * q1)


def _held(state: _State, n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.broadcast_to(state.T, (n, 4, 4)).copy(), np.broadcast_to(state.q, (n, 6)).copy()


def start_joints(spec: PathSpec, model: RobotModel = VS6577) -> np.ndarray:
    """The joints a path starts from (its ``start``), without sampling it."""
    s = spec.start
    if s == "home":
        return np.array(model.home, dtype=float)
    if isinstance(s, Pose):
        assert s.rpy is not None
        return solve_nearest(pose_matrix(s.xyz, rpy=s.rpy), None, model=model)
    return np.array(s, dtype=float)


class _Planner:
    """Plans each segment from where the one before it ended."""

    def __init__(self, spec: PathSpec, model: RobotModel, step: bool) -> None:
        self.model, self.step = model, step
        self.q_start = start_joints(spec, model)

    def plan(self, seg: Segment, state: _State) -> tuple[float, _Run]:
        if seg.kind in ("move_joint", "move_pose"):
            return self._joint_move(seg, state)
        if seg.kind == "dwell":
            assert seg.duration_s is not None
            return seg.duration_s, lambda tau: (*_held(state, tau.shape[0]), state)
        if seg.kind == "tum":
            return self._tum(seg, state)
        if seg.kind == "line":
            return self._line(seg, state)
        return self._arc(seg, state)

    def _joint_move(self, seg: Segment, state: _State) -> tuple[float, _Run]:
        if seg.kind == "move_pose":
            assert seg.pose is not None and seg.pose.rpy is not None
            T1 = pose_matrix(seg.pose.xyz, rpy=seg.pose.rpy)
            try:
                q1 = solve_nearest(T1, state.q, model=self.model)
            except NoSolutionError as exc:
                raise PathError(f"segment {seg.name!r} (move_pose): its target cannot be reached: {exc}") from None
        else:
            j = seg.joints
            q1 = self.q_start if j == "start" else np.array(self.model.home if j == "home" else j, dtype=float)
            T1 = forward(q1, self.model)
        dq = q1 - state.q
        speeds = (seg.speed or 1.0) * np.asarray(self.model.velocity)
        accels = (seg.accel or 1.0) * np.asarray(self.model.acceleration)
        duration, ramp = _timing(seg, np.abs(dq), speeds, accels)
        end = _State(q1, T1)

        def run(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, _State]:
            if self.step:
                return (*_held(end, tau.shape[0]), end)
            q = state.q + progress(seg.law, tau, ramp)[:, None] * dq
            return forward_batch(q, self.model), q, end

        return duration, run

    def _line(self, seg: Segment, state: _State) -> tuple[float, _Run]:
        assert seg.pose is not None
        p0, R0 = state.T[:3, 3].copy(), state.T[:3, :3].copy()
        p1 = np.array(seg.pose.xyz)
        R1 = R0 if seg.pose.rpy is None else pose_matrix((0.0, 0.0, 0.0), rpy=seg.pose.rpy)[:3, :3]

        def at(s: np.ndarray) -> np.ndarray:
            T = np.zeros((s.shape[0], 4, 4))
            T[:, 3, 3] = 1.0
            T[:, :3, :3] = _slerp(R0, R1, s)
            T[:, :3, 3] = p0 + s[:, None] * (p1 - p0)
            return T

        return self._cartesian(seg, state, float(np.linalg.norm(p1 - p0)), at)

    def _arc(self, seg: Segment, state: _State) -> tuple[float, _Run]:
        assert seg.centre is not None and seg.normal is not None
        p0, R0 = state.T[:3, 3].copy(), state.T[:3, :3].copy()
        c, n = np.array(seg.centre), np.array(seg.normal) / np.linalg.norm(seg.normal)
        off = p0 - c
        axial = float(np.dot(off, n))
        radial = float(np.linalg.norm(off - axial * n))
        if abs(radial - seg.radius) > ON_ARC_M or abs(axial) > ON_ARC_M:
            raise PathError(
                f"segment {seg.name!r} (arc): the path is at {np.round(p0, 4).tolist()}, "
                f"{1e3 * abs(radial - seg.radius):.1f} mm off the arc's radius and {1e3 * abs(axial):.1f} mm off its "
                f"plane; an arc starts where the path is (within {1e3 * ON_ARC_M:g} mm)"
            )
        u = off / np.linalg.norm(off)
        v = np.cross(n, u)

        def at(s: np.ndarray) -> np.ndarray:
            th = s * seg.angle
            T = np.broadcast_to(_rot4(R0), (s.shape[0], 4, 4)).copy()
            T[:, :3, 3] = c + seg.radius * (np.cos(th)[:, None] * u + np.sin(th)[:, None] * v)
            return T

        return self._cartesian(seg, state, seg.radius * abs(seg.angle), at)

    def _cartesian(
        self, seg: Segment, state: _State, length: float, at: Callable[[np.ndarray], np.ndarray]
    ) -> tuple[float, _Run]:
        """A Cartesian segment: poses at(s) of the path fraction s, timed by the segment's law."""
        if seg.duration_s is None:
            assert seg.speed is not None and seg.accel is not None
            duration, ramp = _timing(seg, np.array([length]), np.array([seg.speed]), np.array([seg.accel]))
        else:
            duration, ramp = seg.duration_s, seg.ramp
        return duration, self._solved(state, at(np.array([1.0]))[0], lambda tau: at(progress(seg.law, tau, ramp)))

    def _solved(self, state: _State, T1: np.ndarray, poses_at: Callable[[np.ndarray], np.ndarray]) -> _Run:
        """Joints solved sample by sample from where the path is; the end solved from the last sample."""

        def run(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, _State]:
            if tau.shape[0] == 0:
                return np.empty((0, 4, 4)), np.empty((0, 6)), _State(solve_nearest(T1, state.q, model=self.model), T1)
            poses = poses_at(tau)
            try:
                q = solve_path(poses, state.q, model=self.model)
            except NoSolutionError:
                raise _UnreachableError(_first_unreachable(poses, self.model)) from None
            return poses, q, _State(solve_nearest(T1, q[-1], model=self.model), T1)

        return run

    def _tum(self, seg: Segment, state: _State) -> tuple[float, _Run]:
        rows = np.array(seg.samples)
        ts = rows[:, 0] - rows[0, 0]
        Ts = np.zeros((len(rows), 4, 4))
        Ts[:, 3, 3] = 1.0
        Ts[:, :3, :3] = quaternions_to_matrices(rows[:, 4:8])
        Ts[:, :3, 3] = rows[:, 1:4]
        gap = float(np.linalg.norm(Ts[0, :3, 3] - state.T[:3, 3]))
        turn = math.acos(max(-1.0, min(1.0, (float(np.trace(Ts[0, :3, :3].T @ state.T[:3, :3])) - 1.0) / 2.0)))
        if gap > TUM_START_M or turn > TUM_START_RAD:
            raise PathError(
                f"segment {seg.name!r} (tum): its first pose is {1e3 * gap:.1f} mm and "
                f"{math.degrees(turn):.2f} deg from where the path is; it must start within "
                f"{1e3 * TUM_START_M:g} mm and {math.degrees(TUM_START_RAD):g} deg (a move_pose or line before it)"
            )
        duration = float(ts[-1])

        def at(tau: np.ndarray) -> np.ndarray:
            t = np.clip(tau, 0.0, 1.0) * duration
            k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)
            s = (t - ts[k]) / (ts[k + 1] - ts[k])
            T = np.zeros((t.shape[0], 4, 4))
            T[:, 3, 3] = 1.0
            T[:, :3, 3] = Ts[k, :3, 3] + s[:, None] * (Ts[k + 1, :3, 3] - Ts[k, :3, 3])
            for i in np.unique(k):
                m = k == i
                T[m, :3, :3] = _slerp(Ts[i], Ts[i + 1], s[m])
            return T

        return duration, self._solved(state, Ts[-1], at)


def _first_at(t: float, rate: float) -> int:
    """The first sample i whose time i / rate is at or after t (as searchsorted finds it)."""
    i = max(0, math.ceil(t * rate))
    while i > 0 and (i - 1) / rate >= t:
        i -= 1
    while i / rate < t:
        i += 1
    return i


def sample(spec: PathSpec, model: RobotModel = VS6577, step: bool = False, name: str | None = None) -> Trajectory:
    """Sample a path at ``spec.rate_hz``, segment after segment; PathError (or the kinematics'
    NoSolutionError) where a segment cannot be built."""
    planner = _Planner(spec, model, step)
    state = _State(planner.q_start, forward(planner.q_start, model))
    rate = spec.rate_hz
    t_start, a = 0.0, 0
    chunks: list[tuple[np.ndarray, np.ndarray]] = []
    windows: dict[str, tuple[float, float]] = {}
    last = len(spec.segments) - 1
    for k, seg in enumerate(spec.segments):
        duration, run = planner.plan(seg, state)
        t_stop = t_start + duration
        b = round(t_stop * rate) + 1 if k == last else _first_at(t_stop, rate)
        b = max(a, b)
        try:
            poses, q, state = run((np.arange(a, b) / rate - t_start) / duration)
        except _UnreachableError as u:
            i = a + u.index
            raise PathError(
                f"path {spec.name!r}: segment {k + 1} ({seg.name!r}, {seg.kind}), sample {i} at t = {i / rate:.3f} s: "
                "no inverse kinematics solution (the pose is out of reach, or reached only outside the joint limits)"
            ) from None
        chunks.append((poses, q))
        windows[seg.name] = (t_start, t_stop)
        t_start, a = t_stop, b
    t = np.arange(a) / rate
    phase = np.concatenate([np.full(len(c[0]), k, dtype=np.int16) for k, c in enumerate(chunks)])
    return Trajectory(
        t=t,
        poses=np.concatenate([c[0] for c in chunks]),
        q=np.concatenate([c[1] for c in chunks]),
        phase=phase,
        phases=tuple(s.name for s in spec.segments),
        kinds=tuple(s.kind for s in spec.segments),
        windows=windows,
        name=name or spec.name,
        rate_hz=rate,
        start_q=planner.q_start,
        step=step,
    )
