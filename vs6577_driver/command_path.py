"""The driver's command path, one for its simulated and its controller modes: what the arm is to
do at any time from what arrived.

Streamed commands are used at once, or (``command_delay_ns`` > 0, a jitter buffer) at their stamp plus the
delay, in stamp order. A checked joint trajectory waits for its start, is then joined to the
set-point of that moment and followed, in its own time under the speed scaling factor
(speed_scaling.py); a streamed command takes over from it. ``stop`` ends a trajectory by
decelerating to rest at the joints' acceleration limits. ``set_point_at(t)`` is the set-point due
at t: the simulated servo loop asks for each of its cycles, the controller link for each 8 ms
slave-mode step or for via-points ahead of time. Times only move forward: whatever is due by t is
used up. With a ``shaper`` (feedforward) a followed trajectory's set-points are shaped for the
servo model, read ahead on the trajectory (``feedforward.PlanShaper``); its end is reached once the
shaped set-point is its last point.

Each trajectory belongs to an epoch (``next_epoch``); whatever ends it (a command, a newer
trajectory, a stop, clear) starts a new one, so its owner (the action server) can tell that it
was superseded, and ``outcome(epoch)`` says whether it ran to its end or could not be joined.

Pure and thread-safe: executor callbacks add and clear, the servo loop or the link's thread takes.
"""

from __future__ import annotations

import bisect
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from vs6577_driver.joint_trajectory import NS, Plan, Prepared, TrajectoryError, join
from vs6577_driver.speed_scaling import ScaledTime
from vs6577_driver.stopping import stopping
from vs6577_kinematics.model import RobotModel

if TYPE_CHECKING:
    from vs6577_driver.feedforward import PlanShaper


@dataclass
class _Pending:
    prep: Prepared
    start_ns: int
    count: int


ENDED_KEPT = 64  # trajectories whose outcome ``outcome`` still tells
COMMAND_DELAY_MAX_S = 1.0  # the longest jitter buffer (``command_delay_ns``) the driver takes


def _ignore(*_: object) -> None:
    pass


@dataclass(frozen=True)
class Progress:
    """Where the followed trajectory is (for feedback): its epoch, time and set-point."""

    epoch: int  # of the trajectory followed or waiting; 0: none
    following: bool  # a trajectory (or a stop) is being followed or waits for its start
    tau_s: float  # its own time since its start (scaled)
    q: list[float]
    v: list[float]  # the set-point's velocity (rad/s of the clock)


class CommandPath:
    def __init__(
        self,
        q0: Sequence[float],
        model: RobotModel,
        command_delay_ns: int = 0,
        on_started: Callable[[int, float], None] = _ignore,
        on_refused: Callable[[str], None] = _ignore,
        on_done: Callable[[], None] = _ignore,
    ) -> None:
        """on_started(points, seconds): a trajectory started; on_refused(why): a trajectory could not
        be joined to the set-point; on_done(): a trajectory ended at its last point."""
        self.model = model
        self.command_delay_ns = command_delay_ns
        self.on_started, self.on_refused, self.on_done = on_started, on_refused, on_done
        self.lock = threading.Lock()
        self.command = list(q0)  # the set-point: the newest command due, or the trajectory's sample
        self.queue: list[tuple[int, list[float]]] = []  # (apply at, command), by apply time (command_delay_ns > 0)
        self.follow: Plan | None = None  # a joint trajectory being followed (replaces streamed commands)
        self.pending: _Pending | None = None  # a checked trajectory waiting for its start
        # bumped by whatever ends a trajectory (a command, a newer trajectory, clear): a trajectory
        # checked meanwhile is then not installed
        self.epoch = 0
        self.started = 0  # trajectories started
        self.time = ScaledTime()
        self.shaper: PlanShaper | None = None  # shapes a followed trajectory's set-points (feedforward)
        self._limits = list(model.acceleration)
        self._plan_epoch = 0  # the epoch of the trajectory in self.follow or self.pending
        # epoch -> "" (ran to its end) or why it was not joined, for the newest ENDED_KEPT epochs
        self._ended: dict[int, str] = {}

    # -- what arrives ------------------------------------------------------------------------
    def stream(self, stamp_ns: int, q: Sequence[float], now_ns: int) -> None:
        """A streamed command stamped stamp_ns; it ends any trajectory."""
        q = list(q)
        with self.lock:
            if self.follow is not None or self.pending is not None:
                self._drop(now_ns)
            if self.command_delay_ns:
                item = (stamp_ns + self.command_delay_ns, q)
                if self.queue and item[0] < self.queue[-1][0]:
                    bisect.insort(self.queue, item, key=lambda x: x[0])  # out of order: keep apply-time order
                else:
                    self.queue.append(item)
            else:
                self.command = q

    def next_epoch(self) -> int:
        """A trajectory arrived: whatever was checked before it is superseded."""
        with self.lock:
            self.epoch += 1
            return self.epoch

    def install(self, prep: Prepared, start_ns: int, count: int, epoch: int) -> bool:
        """A checked trajectory of count points to start at start_ns; False where it was superseded."""
        with self.lock:
            if epoch != self.epoch:
                return False
            self.pending = _Pending(prep, start_ns, count)
            self._plan_epoch = epoch
            return True

    def set_speed_scaling(self, factor: float) -> None:
        """The factor trajectories are to run at from now on (reached within the limits; at once
        while no trajectory is followed)."""
        with self.lock:
            self.time.target = factor
            if self.follow is None:
                self.time.factor = factor

    def stop(self, now_ns: int) -> bool:
        """End the trajectory by decelerating to rest within the limits and holding there (a new epoch).
        False when there was none (the set-point holds as it is)."""
        with self.lock:
            self.epoch += 1
            self.pending = None
            follow = self.follow
            if follow is None:
                return False
            tau = self._advance(follow, now_ns)
            self.follow = stopping(follow.sample(tau), follow.velocity(tau), 0, self.model)
            self._plan_epoch = self.epoch
            self.time.restart(now_ns)
            return True

    def _advance(self, follow: Plan, t_ns: int) -> int:
        """The trajectory's own time at t_ns (under self.lock)."""
        tau = self.time.tau_ns
        return self.time.advance(t_ns, lambda: (follow.velocity(tau), follow.acceleration(tau)), self._limits)

    def outcome(self, epoch: int) -> str | None:
        """None while the trajectory of epoch runs or waits; '' once it ended at its last point; why
        it was not followed if it could not be joined. A superseded epoch is neither (see epoch)."""
        with self.lock:
            return self._ended.get(epoch)

    def progress(self) -> Progress:
        with self.lock:
            follow, tau, s = self.follow, self.time.tau_ns, self.time.factor
            if follow is None:
                waiting = self.pending is not None
                epoch = self._plan_epoch if waiting else 0
                return Progress(epoch, waiting, 0.0, list(self.command), [0.0] * 6)
            v = [x * s for x in follow.velocity(tau)]
            return Progress(self._plan_epoch, True, tau / NS, follow.sample(tau), v)

    # -- what the arm does ---------------------------------------------------------------------
    @property
    def scheduled(self) -> bool:
        """Set-points come from a schedule (a delay or a trajectory), not at once."""
        return bool(self.command_delay_ns) or self.follow is not None or self.pending is not None

    def set_point_at(self, t_ns: int) -> list[float]:
        """The set-point due at t_ns (what is due by then is used up)."""
        if self.scheduled:
            self.take_due(t_ns)
        with self.lock:
            return list(self.command)

    def take_due(self, t_ns: int) -> None:
        """Make the set-point the one due at t_ns: the trajectory's sample, or the newest queued command due."""
        pending = self.pending
        if pending is not None and t_ns >= pending.start_ns:
            with self.lock:
                if self.pending is pending:
                    self._start(t_ns)
        follow = self.follow
        if follow is not None:
            done = False
            with self.lock:
                if self.follow is follow:
                    tau = self._advance(follow, t_ns)
                    if self.shaper is None:
                        self.command = follow.sample(tau)
                    else:
                        self.command = self.shaper.command(follow, tau, self.time.factor, t_ns)
                    if tau >= follow.end_ns and self._at_last(follow):
                        self.follow = None  # the arm holds the last point
                        self._end("")
                        done = True
            if done:
                self.on_done()
            return
        queue = self.queue
        if queue and queue[0][0] <= t_ns:
            with self.lock:
                k = 0
                while k < len(queue) and queue[k][0] <= t_ns:
                    k += 1
                if k:
                    self.command = queue[k - 1][1]
                    del queue[:k]

    def _at_last(self, follow: Plan) -> bool:
        """The set-point is the trajectory's last point (a shaped one: to 1e-9 rad, and then exactly,
        once the limits that held it let it get there); under self.lock."""
        last = follow.sample(follow.end_ns)
        if self.shaper is not None:
            if max(abs(a - b) for a, b in zip(self.command, last)) > 1e-9:
                return False
            self.command = last
        return True

    def _start(self, t_ns: int) -> None:
        """Join the checked trajectory to the set-point at t_ns (its start); under self.lock."""
        pending, self.pending = self.pending, None
        assert pending is not None
        follow = self.follow
        tau = self.time.tau_ns
        # the old trajectory's velocity in its own time: the new one runs at the same factor
        here = follow.sample(tau) if follow is not None else list(self.command)
        speed = follow.velocity(tau) if follow is not None else [0.0] * 6
        if self.shaper is None:
            self.command = here
        elif follow is None:  # from rest at the set-point; joining a shaped one, the limiter goes on
            self.shaper.start(t_ns, here)
        try:
            self.follow = join(pending.prep, here, speed, 0, self.model)
        except TrajectoryError as exc:
            self.follow = None
            self._end(str(exc))
            self.on_refused(str(exc))
            return
        self.time.restart(t_ns)
        self.started += 1
        self.on_started(pending.count, self.follow.end_ns / NS)

    # -- ending it --------------------------------------------------------------------------
    def _end(self, why: str) -> None:
        """The trajectory of the plan's epoch ended (under self.lock). Only the newest outcomes are
        kept: an outcome is asked for while its trajectory is the newest, and a driver that runs
        for days must not keep one for each trajectory it ever followed."""
        self._ended[self._plan_epoch] = why
        while len(self._ended) > ENDED_KEPT:
            del self._ended[next(iter(self._ended))]

    def _drop(self, now_ns: int) -> None:
        """End a trajectory (followed or waiting) where the set-point is; under self.lock."""
        if self.follow is not None and self.shaper is None:  # a shaped set-point is where it is
            self.command = self.follow.sample(self.time.tau_ns)
        self.follow = None
        self.pending = None
        self.epoch += 1

    def clear(self, now_ns: int, hold: Sequence[float] | None = None) -> None:
        """Nothing queued, no trajectory; the set-point stays where it is now, or becomes ``hold``."""
        with self.lock:
            self.queue.clear()
            self._drop(now_ns)
            if hold is not None:
                self.command = list(hold)

    def hold(self, q: Sequence[float]) -> None:
        """Hold at q until the next command (queued commands are dropped)."""
        with self.lock:
            self.command = list(q)
            self.queue.clear()
