"""Via-points for a link too slow for slave mode: the command stream as the controller's own PTP
pass motions (Robot_Move, bcap/motion.py), one per ``period`` seconds.

Segment k starts when segment k-1 begins to decelerate and runs a triangle of twice the period;
two segments overlap at each via-point (pass motion), so the arm's velocity goes linearly from one
segment's to the next. With via-point k the command at (start of segment k) + period / 2, the arm
passes each segment's midpoint when the command does: the path is a quadratic B-spline of the
command, without lag, as long as the command is known 1.5 periods ahead (a trajectory, or
commands stamped ahead and delayed by command_delay_s); otherwise it lags by what is missing.

Each segment's SPEED and ACCEL are what the leading joint needs to cover it in one period: SPEED at
most ``scale`` of the speed limits, ACCEL at most half of ``scale`` of the acceleration limits
(overlapping segments add), both divided by the external speed and acceleration the controller
applies; a segment the limits make longer than a period starts the next one late, never faster.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from vs6577_driver.bcap import rc
from vs6577_driver.bcap.motion import as_sent, leading_joint, ptp_profile, round_up

# a Robot_Move arrives this many cycles before the controller can start it: room for the
# sending thread to be late (a busy machine, the GIL) without losing the blend
LEAD_CYCLES = 2
# a displacement below this (rad) on every joint is no motion: nothing is sent
STILL_RAD = 1e-7
# polls of the measured joints the period leaves room for, beside its one Robot_Move, each with
# this share of its line time again for the work around it (reading, publishing)
POLLS_PER_PERIOD = 3
POLL_SLACK = 0.15


# how much of a cycle a reply may come after its due time and still count as a cycle late: the
# schedule's own error (it sits at the earliest reply seen, a little after the controller's cycle)
LATE_SLACK_NS = 1_000_000
# how closely two replies in a row must agree to say the controller's starts moved: a shift moves
# both by the same whole cycles; a busy machine delays each by what it happens to
AGREE_NS = 2_000_000


class Starts:
    """When the controller started each segment, judged from the link's side. A Robot_Move's reply
    is held until the controller starts it, so it never comes before the start, and later by what a
    busy machine adds. A move sent in time starts when it is due (the one before brakes), or sooner
    (the first, with nothing running, as it arrives); one sent late starts when it arrives, a cycle
    or more after. A controller that took one late starts every later one as much later: replies a
    cycle or more after their due time twice running, by as much (within AGREE_NS), are that; once,
    or by different amounts, is a busy machine."""

    def __init__(self) -> None:
        self.after_ns = 0  # how long after its due time the last reply came (0: sent late)
        self.sent_late = 0  # segments that started late, by why
        self.taken_late = 0

    @property
    def late(self) -> int:
        """Segments that started late (unblended), for either reason."""
        return self.sent_late + self.taken_late

    def start(self, due_ns: int, began_ns: int, sent_late: bool) -> int:
        """The segment's start, on the clock of due_ns and began_ns (the reply's time less its
        time on the line); a late one is counted (``sent_late``, ``taken_late``)."""
        after, before = began_ns - due_ns, self.after_ns
        self.after_ns = 0 if sent_late else after
        if sent_late:
            self.sent_late += 1
            return began_ns
        a_cycle = rc.CYCLE_NS - LATE_SLACK_NS
        if after >= a_cycle and before >= a_cycle and abs(after - before) <= AGREE_NS:
            self.taken_late += 1
            self.after_ns = 0  # the schedule starts again from here
            return due_ns + min(after, before)
        return min(due_ns, began_ns)


def via_period_s(move_round_trip_s: float, poll_round_trip_s: float) -> float:
    """One Robot_Move sent LEAD_CYCLES ahead and POLLS_PER_PERIOD joint polls, in whole 8 ms cycles."""
    need = move_round_trip_s + LEAD_CYCLES * rc.CYCLE_S + POLLS_PER_PERIOD * (1.0 + POLL_SLACK) * poll_round_trip_s
    return max(rc.CYCLE_S, rc.next_cycle(need))


@dataclass(frozen=True)
class Segment:
    target: tuple[float, ...]  # rad
    speed_pct: float  # as sent: before the controller's external speed
    accel_pct: float
    pass_s: float  # from its start until the next segment starts (its deceleration, at a cycle)
    duration_s: float


def segment(
    q_from: Sequence[float],
    q_to: Sequence[float],
    period_s: float,
    velocity: Sequence[float],
    acceleration: Sequence[float],
    scale: float = 1.0,
    ext_speed_pct: float = 100.0,
    ext_accel_pct: float = 100.0,
    limits: tuple[Sequence[float], Sequence[float]] | None = None,
) -> Segment | None:
    """The Robot_Move from q_from to q_to, timed for one period; None where nothing moves. Its
    target is q_to as the controller reads it (``as_sent``), within the joint ``limits`` (lower,
    upper) where given; q_from is the target before, as sent."""
    q_to = as_sent(q_to, *(limits or (None, None)))
    dq = [b - a for a, b in zip(q_from, q_to)]
    if max(abs(d) for d in dq) < STILL_RAD:
        return None
    j = leading_joint(dq, velocity)
    d = abs(dq[j])
    # Two segments overlap, one braking while the next speeds up: where they go opposite ways
    # their accelerations add, so each may use half the limit. Every joint follows the leading
    # one's profile scaled by its displacement: the tightest of them sets the leading one's.
    a_cap = min(0.5 * scale * acceleration[k] * d / abs(dq[k]) for k in range(len(dq)) if abs(dq[k]) > 1e-12)
    # top speed: the segment in one period, within the limits; reached in exactly one period, so
    # that the next segment (starting as this one brakes) overlaps only this one
    # and what the controller's external speed and acceleration leave (it scales what is sent)
    ext_v, ext_a = velocity[j] * ext_speed_pct / 100.0, acceleration[j] * ext_accel_pct / 100.0
    v = min(d / period_s, scale * velocity[j], a_cap * period_s, ext_v, ext_a * period_s)
    sent_speed = min(100.0, round_up(100.0 * v / ext_v))
    sent_accel = min(100.0, round_up(100.0 * (v / period_s) / ext_a))
    if sent_speed <= 0.0 or sent_accel <= 0.0:
        return None
    prof = ptp_profile(
        dq, sent_speed * ext_speed_pct / 100.0, sent_accel * ext_accel_pct / 100.0, velocity, acceleration
    )
    if prof is None:
        return None
    # the controller starts a motion at a cycle: the next one at the first cycle after this one's
    # deceleration begins
    pass_s = rc.next_cycle(prof.decel_start)
    return Segment(tuple(q_to), sent_speed, sent_accel, pass_s, prof.duration)
