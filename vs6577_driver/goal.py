"""FollowJointTrajectory goals as joint_trajectory_controller (ros2_controllers, Jazzy) treats them:
the result codes, the tolerances a goal brings or takes from the defaults, and when a running goal
succeeds or aborts. Pure: the action server (nodes/follow_joint_trajectory.py) feeds it the
set-point and the measured joints.

Tolerances (joint_trajectory_controller/tolerances.hpp, ``resolve_tolerance_source``; the goal's
own tolerances are used since ros2_controllers #716, and goal_time_tolerance overrides the default
only where it is given, #1192): a value > 0 is the tolerance, 0 takes the default, -1 removes it
(no check). Where that controller falls back to the defaults on any other negative value or an
unknown joint, a goal here is invalid and says why: a client that asked for a tolerance gets it or
an error, never a silent other one.

While the trajectory runs, each joint's position, velocity and acceleration error (set-point -
measured) is held inside the path tolerance, or the goal aborts with PATH_TOLERANCE_VIOLATED.
After its last point, the goal succeeds once every joint is inside the goal tolerance (position
error to the last point, and velocity, whose default is ``stopped_velocity_tolerance``); with a
goal_time_tolerance > 0 it aborts with GOAL_TOLERANCE_VIOLATED if that has not happened by the
end plus that time. 0 waits as long as it takes (the controller's goal_time 0).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from vs6577_kinematics.model import JOINT_NAMES

# control_msgs/action/FollowJointTrajectory Result.error_code
SUCCESSFUL = 0
INVALID_GOAL = -1
INVALID_JOINTS = -2
OLD_HEADER_TIMESTAMP = -3
PATH_TOLERANCE_VIOLATED = -4
GOAL_TOLERANCE_VIOLATED = -5
CODE_NAMES = {
    SUCCESSFUL: "SUCCESSFUL",
    INVALID_GOAL: "INVALID_GOAL",
    INVALID_JOINTS: "INVALID_JOINTS",
    OLD_HEADER_TIMESTAMP: "OLD_HEADER_TIMESTAMP",
    PATH_TOLERANCE_VIOLATED: "PATH_TOLERANCE_VIOLATED",
    GOAL_TOLERANCE_VIOLATED: "GOAL_TOLERANCE_VIOLATED",
}
ERASE = -1.0


class GoalError(ValueError):
    """A goal that is not followed: its result code and the reason."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class Tolerance:
    """One joint's tolerance; 0 = not checked."""

    position: float = 0.0
    velocity: float = 0.0
    acceleration: float = 0.0


@dataclass(frozen=True)
class Tolerances:
    path: tuple[Tolerance, ...]  # per joint, joint_1..joint_6
    goal: tuple[Tolerance, ...]
    goal_time_s: float = 0.0  # 0: no time limit after the end


def defaults(path_position: Sequence[float], goal_position: Sequence[float], stopped_velocity: float,
             goal_time_s: float) -> Tolerances:  # fmt: skip
    """The server's own tolerances (its parameters), as the controller's constraints.* parameters."""
    return Tolerances(
        tuple(Tolerance(position=float(p)) for p in path_position),
        tuple(Tolerance(position=float(g), velocity=stopped_velocity) for g in goal_position),
        goal_time_s,
    )


def _resolve(default: float, given: float, what: str) -> float:
    if given > 0.0:
        return given
    if abs(given - ERASE) < 1.2e-7:  # the controller's float epsilon
        return 0.0
    if given < 0.0 or given != given:
        raise GoalError(INVALID_GOAL, f"{what} is {given!r}; a tolerance is > 0, 0 (the default) or -1 (none)")
    return default


JointTol = tuple[str, float, float, float]  # (joint name, position, velocity, acceleration)


def resolve(base: Tolerances, path: Sequence[JointTol], goal: Sequence[JointTol], goal_time_s: float) -> Tolerances:
    """The tolerances a goal runs under: base, overridden where the goal gives its own."""
    goal_time = _resolve(base.goal_time_s, goal_time_s, "goal_time_tolerance")
    merged = {"path": list(base.path), "goal": list(base.goal)}
    for field, given in (("path", path), ("goal", goal)):
        rows = merged[field]
        for name, p, v, a in given:
            if name not in JOINT_NAMES:
                raise GoalError(
                    INVALID_JOINTS, f"{field}_tolerance names joint {name!r}; the joints are {list(JOINT_NAMES)}"
                )
            j = JOINT_NAMES.index(name)
            old = rows[j]
            what = f"{field}_tolerance of {name}"
            rows[j] = Tolerance(
                _resolve(old.position, p, f"{what} position"),
                _resolve(old.velocity, v, f"{what} velocity"),
                _resolve(old.acceleration, a, f"{what} acceleration"),
            )
    return Tolerances(tuple(merged["path"]), tuple(merged["goal"]), goal_time)


def check_joint_names(names: Sequence[str]) -> None:
    """The goal names exactly the six joints, each once (INVALID_JOINTS otherwise)."""
    names = list(names)
    unknown = [n for n in names if n not in JOINT_NAMES]
    if unknown:
        raise GoalError(INVALID_JOINTS, f"unknown joint(s) {unknown}; the joints are {list(JOINT_NAMES)}")
    if len(set(names)) != len(names):
        raise GoalError(INVALID_JOINTS, f"joint_names has a joint twice: {names}")
    missing = [n for n in JOINT_NAMES if n not in names]
    if missing:
        raise GoalError(INVALID_JOINTS, f"joint_names lacks {missing}: a goal moves all six joints")


def violation(
    tol: Sequence[Tolerance],
    desired_q: Sequence[float],
    actual_q: Sequence[float],
    desired_v: Sequence[float] | None = None,
    actual_v: Sequence[float] | None = None,
    desired_a: Sequence[float] | None = None,
    actual_a: Sequence[float] | None = None,
) -> str:
    """The first joint outside its tolerance, in words ('' when all are inside)."""
    pairs = (("position", desired_q, actual_q, "rad"), ("velocity", desired_v, actual_v, "rad/s"),
             ("acceleration", desired_a, actual_a, "rad/s^2"))  # fmt: skip
    for j, t in enumerate(tol):
        for what, d, a, unit in pairs:
            limit = getattr(t, what)
            if limit > 0.0 and d is not None and a is not None:
                err = d[j] - a[j]
                if abs(err) > limit:
                    return f"{JOINT_NAMES[j]} {what} error {err:+.4g} {unit} beyond its tolerance {limit:g} {unit}"
    return ""


@dataclass(frozen=True)
class Outcome:
    code: int
    message: str

    @property
    def name(self) -> str:
        return CODE_NAMES.get(self.code, str(self.code))


class Monitor:
    """A running goal's tolerances over time. ``moving`` until the trajectory's last point is due,
    then ``settle`` until the joints are inside the goal tolerance or the goal time has passed."""

    def __init__(self, tol: Tolerances, last_q: Sequence[float]) -> None:
        self.tol = tol
        self.last_q = list(last_q)
        self.ended_ns: int | None = None

    def moving(self, desired_q: Sequence[float], actual_q: Sequence[float], desired_v: Sequence[float],
               actual_v: Sequence[float]) -> Outcome | None:  # fmt: skip
        why = violation(self.tol.path, desired_q, actual_q, desired_v, actual_v)
        return Outcome(PATH_TOLERANCE_VIOLATED, f"path tolerance violated: {why}") if why else None

    def settle(self, now_ns: int, actual_q: Sequence[float], actual_v: Sequence[float]) -> Outcome | None:
        if self.ended_ns is None:
            self.ended_ns = now_ns
        why = violation(self.tol.goal, self.last_q, actual_q, [0.0] * 6, actual_v)
        if not why:
            return Outcome(SUCCESSFUL, "")
        late = (now_ns - self.ended_ns) / 1e9
        if self.tol.goal_time_s > 0.0 and late > self.tol.goal_time_s:
            return Outcome(
                GOAL_TOLERANCE_VIOLATED,
                f"goal tolerance violated {late:.3f} s after the end (goal_time_tolerance "
                f"{self.tol.goal_time_s:g} s): {why}",
            )
        return None
