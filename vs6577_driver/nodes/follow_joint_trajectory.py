"""The driver's control_msgs/action/FollowJointTrajectory server, ``<controller_name>/follow_joint_trajectory``.

It follows goals through the driver's one command path, as the joint_trajectory topic does, with
joint_trajectory_controller's semantics (vs6577_driver/goal.py; docs/follow_joint_trajectory.md):
a goal is checked whole before anything moves (its points on a thread of their own, as the
topic's are, so a large goal does not hold the servo loop); while it runs, feedback (desired, actual, error)
goes out at FEEDBACK_HZ and the path tolerances are checked at the same rate; after its last
point the goal tolerances decide. A new goal preempts the running one (which aborts, as in that
controller) and joins the arm's set-point and velocity without a jump. A cancel decelerates at the
acceleration limits and holds where the arm comes to rest. An e-stop, disable, controller fault,
lost link or a streamed command ends a running goal with the reason.

One difference from that controller: an invalid goal is accepted and at once aborted with its
error_code and error_string (the controller rejects it, and a rejected goal carries no reason);
so is a goal sent while motion is not possible. Neither touches a running goal.

control_msgs is imported here only: without it (a pip install that has not built it) the driver
runs without the action and says so.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.task import Future
from rclpy.time import Time

from vs6577_common.topics import FOLLOW_JOINT_TRAJECTORY
from vs6577_driver.command_path import CommandPath
from vs6577_driver.goal import (
    INVALID_GOAL,
    OLD_HEADER_TIMESTAMP,
    SUCCESSFUL,
    GoalError,
    Monitor,
    Outcome,
    Tolerances,
    check_joint_names,
    resolve,
)
from vs6577_driver.joint_trajectory import NS, Prepared, TrajectoryError, prepare
from vs6577_driver.planner import Planner
from vs6577_kinematics.model import JOINT_NAMES, RobotModel

FEEDBACK_HZ = 100.0


class Host(Protocol):
    """What the server needs of the driver."""

    path: CommandPath
    model: RobotModel

    def now_ns(self) -> int: ...
    def why_not_moving(self) -> str: ...  # '' when motion is possible
    def actual(self) -> tuple[list[float], list[float]]: ...  # measured positions, velocities
    def tolerances(self) -> Tolerances: ...  # the server's defaults (its parameters)
    def limits(self) -> tuple[int, float]: ...  # max_trajectory_points, command_horizon_s
    def goal_started(self) -> None: ...
    def log(self, message: str) -> None: ...


@dataclass
class _Checking:
    """A goal whose points are being checked (on the checker thread)."""

    handle: Any
    future: Future
    tol: Tolerances
    start_ns: int
    last_s: float
    result: Prepared | GoalError | None = None  # set by the checker thread


@dataclass
class _Run:
    handle: Any  # rclpy ServerGoalHandle
    future: Future
    epoch: int
    monitor: Monitor


def _seconds(d: Any) -> float:
    """A builtin_interfaces Duration in seconds."""
    return float(d.sec + d.nanosec / NS)


def action_name(controller_name: str) -> str:
    base = controller_name.strip("/")
    return f"{base}/{FOLLOW_JOINT_TRAJECTORY}" if base else FOLLOW_JOINT_TRAJECTORY


class TrajectoryAction:
    def __init__(self, node: Any, host: Host, controller_name: str) -> None:
        self.host = host
        self.name = action_name(controller_name)
        self.run: _Run | None = None
        self.checking: _Checking | None = None
        self._ending = threading.Lock()
        self.checker: Planner[_Checking] = Planner(self._check, lambda why: host.log(f"goal checker error: {why}"),
                                                   name="goal-checker")  # fmt: skip
        try:
            from control_msgs.action import FollowJointTrajectory
        except ImportError:
            self.kind: Any = None
            host.log(
                "control_msgs is not installed: no follow_joint_trajectory action (the joint_trajectory topic works)"
            )
            return
        self.kind = FollowJointTrajectory
        from trajectory_msgs.msg import JointTrajectoryPoint

        self._point = JointTrajectoryPoint
        self.server = ActionServer(
            node,
            FollowJointTrajectory,
            self.name,
            execute_callback=self._execute,
            goal_callback=lambda _goal: GoalResponse.ACCEPT,
            cancel_callback=lambda _handle: CancelResponse.ACCEPT,
        )
        node.create_timer(1.0 / FEEDBACK_HZ, self._tick)

    # -- a goal arrives ------------------------------------------------------------------------
    async def _execute(self, handle: Any) -> Any:
        future = Future()
        try:
            item = self._receive(handle, future)
        except GoalError as exc:
            self.host.log(f"goal refused ({Outcome(exc.code, '').name}): {exc}")
            handle.abort()
            return self.kind.Result(error_code=exc.code, error_string=str(exc))
        waiting, self.checking = self.checking, item
        if waiting is not None:
            self._end(
                waiting.handle, waiting.future, "abort", INVALID_GOAL, "preempted by a newer goal before it started"
            )
        self.checker.submit(item)
        return await future

    def _receive(self, handle: Any, future: Future) -> _Checking:
        """The cheap checks, at once; GoalError if the goal is not followed. Its points are checked
        on the checker thread (a large goal would hold the servo loop of this process)."""
        h = self.host
        goal = handle.request
        why = h.why_not_moving()
        if why:
            raise GoalError(INVALID_GOAL, f"motion is not possible: {why}")
        traj = goal.trajectory
        if goal.multi_dof_trajectory.points or goal.component_path_tolerance or goal.component_goal_tolerance:
            raise GoalError(INVALID_GOAL, "multi-DOF trajectories and component tolerances are not supported")
        check_joint_names(list(traj.joint_names))
        points = traj.points
        if not points:
            raise GoalError(INVALID_GOAL, "the trajectory has no points")
        max_points, horizon_s = h.limits()
        if len(points) > max_points:
            raise GoalError(INVALID_GOAL, f"the trajectory has {len(points)} points; at most {max_points} are followed")
        now = h.now_ns()
        stamp = Time.from_msg(traj.header.stamp).nanoseconds
        last_s = _seconds(points[-1].time_from_start)
        if stamp and stamp + last_s * NS < now:
            raise GoalError(
                OLD_HEADER_TIMESTAMP,
                f"the trajectory starts at its header stamp and ends {(now - stamp) / NS - last_s:.3f} s in the past",
            )
        if stamp - now > horizon_s * NS:
            raise GoalError(
                INVALID_GOAL,
                f"its header stamp starts it {(stamp - now) / NS:.3f} s ahead (command_horizon_s {horizon_s:g})",
            )
        tol = resolve(
            h.tolerances(),
            [(t.name, t.position, t.velocity, t.acceleration) for t in goal.path_tolerance],
            [(t.name, t.position, t.velocity, t.acceleration) for t in goal.goal_tolerance],
            _seconds(goal.goal_time_tolerance),
        )
        return _Checking(handle, future, tol, max(stamp, now), last_s)

    def _check(self, item: _Checking) -> None:
        """On the checker thread: the points, whole (joint_trajectory.prepare)."""
        traj = item.handle.request.trajectory
        points = traj.points
        try:
            item.result = prepare(
                list(traj.joint_names),
                [_seconds(p.time_from_start) for p in points],
                [p.positions for p in points],
                [p.velocities for p in points],
                self.host.model,
                [p.accelerations for p in points],
                self.host.limits()[0],
            )
        except TrajectoryError as exc:
            item.result = GoalError(INVALID_GOAL, str(exc))

    def _begin(self, item: _Checking) -> None:
        """A checked goal: it preempts the running one and goes to the command path."""
        h = self.host
        prep = item.result
        why = h.why_not_moving()
        if isinstance(prep, GoalError) or why:
            err = prep if isinstance(prep, GoalError) else GoalError(INVALID_GOAL, f"motion is not possible: {why}")
            self._end(item.handle, item.future, "abort", err.code, str(err))
            return
        assert prep is not None
        epoch = h.path.next_epoch()
        h.path.install(prep, item.start_ns, len(prep.times), epoch)
        h.goal_started()
        old, self.run = self.run, _Run(item.handle, item.future, epoch, Monitor(item.tol, prep.q[-1].tolist()))
        if old is not None:  # as joint_trajectory_controller's preempt_active_goal
            self._end(old.handle, old.future, "abort", INVALID_GOAL, "preempted by a new goal")
        h.log(f"goal accepted: {len(prep.times)} points over {item.last_s:.3f} s")

    # -- while it runs -------------------------------------------------------------------------
    def _tick(self) -> None:
        item = self.checking
        if item is not None and item.handle.is_cancel_requested:
            self.checking = None
            self._end(item.handle, item.future, "canceled", SUCCESSFUL, "canceled before it started")
        elif item is not None and item.result is not None:
            self.checking = None
            self._begin(item)
        run = self.run
        if run is None:
            return
        h = self.host
        now = h.now_ns()
        if run.handle.is_cancel_requested:
            h.path.stop(now)  # decelerate within the limits, then hold where the arm rests
            self._finish(run, "canceled", SUCCESSFUL, "canceled: decelerating to a stop, then holding")
            return
        prog = h.path.progress()
        q, v = h.actual()
        self._feedback(run, now, prog.q, prog.v, prog.tau_s, q, v)
        ended = h.path.outcome(run.epoch)
        if ended is None and prog.epoch != run.epoch:
            self._finish(run, "abort", INVALID_GOAL, "superseded: a joint_command stream or joint_trajectory took over")
            return
        if ended:
            self._finish(run, "abort", INVALID_GOAL, f"could not start from the arm's set-point: {ended}")
            return
        if ended is None:
            if prog.following and prog.tau_s > 0.0:
                out = run.monitor.moving(prog.q, q, prog.v, v)
                if out is not None:
                    h.path.stop(now)
                    self._finish(run, "abort", out.code, out.message)
            return
        out = run.monitor.settle(now, q, v)
        if out is not None:
            self._finish(run, "succeed" if out.code == SUCCESSFUL else "abort", out.code, out.message)

    def _feedback(self, run: _Run, now: int, dq: list[float], dv: list[float], tau_s: float, q: list[float],
                  v: list[float]) -> None:  # fmt: skip
        fb = self.kind.Feedback()
        fb.header.stamp = Time(nanoseconds=now).to_msg()
        fb.joint_names = list(JOINT_NAMES)
        secs = int(tau_s)
        fb.desired = self._point(positions=dq, velocities=dv)
        fb.desired.time_from_start.sec, fb.desired.time_from_start.nanosec = secs, int((tau_s - secs) * NS)
        fb.actual = self._point(positions=q, velocities=v)
        fb.error = self._point(positions=[a - b for a, b in zip(dq, q)], velocities=[a - b for a, b in zip(dv, v)])
        run.handle.publish_feedback(fb)

    # -- the end -------------------------------------------------------------------------------
    def abort_running(self, reason: str) -> None:
        """The driver stopped the arm (e-stop, disable, fault, lost link): the running goal aborts,
        and one still being checked."""
        item, self.checking = self.checking, None
        if item is not None:
            self._end(item.handle, item.future, "abort", INVALID_GOAL, reason)
        run = self.run
        if run is not None:
            self._finish(run, "abort", INVALID_GOAL, reason)

    def close(self) -> None:
        self.checker.close()

    def _finish(self, run: _Run, how: str, code: int, message: str) -> None:
        if self.run is run:
            self.run = None
        self._end(run.handle, run.future, how, code, message)

    def _end(self, handle: Any, future: Future, how: str, code: int, message: str) -> None:
        with self._ending:  # the link's thread ends goals too (abort_running): one end a goal
            if future.done():
                return
            end: Callable[[], None] = getattr(handle, how)
            end()
            future.set_result(self.kind.Result(error_code=code, error_string=message))
        self.host.log(f"goal {how}: {Outcome(code, '').name}" + (f": {message}" if message else ""))
