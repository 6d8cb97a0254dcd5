"""The controller's own interpolated motion (Robot_Move, function 72), as DENSO documents it
where it does, and as assumed here where it does not (docs/controller.md, rows 23-29).

Documented (DENSO staff, denso_robot_ros#48): Robot_Move takes the robot handle, an
interpolation (1 = PTP, MOVE P), a pose string such as ``"@0 P(x, y, z, rx, ry, rz, fig)"`` and
an option string; with the ``Next`` option a following command that is not a motion runs while
the arm moves. Pose strings ``J(j1, ...)`` are joint angles in degrees; ``@P`` is pass motion,
``@0`` and ``@E`` stop at the target; ``SPEED``, ``ACCEL`` and ``DECEL`` are percentages of the
arm's maxima (PacScript's MOVE statement).

Assumed, and modelled so (the emulator runs it; the driver plans with the same functions):
  * a PTP move is one symmetric trapezoid (a triangle when it is short) of the leading joint,
    the joint with the largest displacement over its maximum speed, at SPEED % of that speed and
    ACCEL % of its acceleration; every joint follows the same normalised progress;
  * a motion command waits (its reply is held) until the motion before it has begun to
    decelerate, if that one is a pass motion (@P), or has ended otherwise; it then starts at the
    next 8 ms cycle, and the two motions overlap: the blend of pass motion;
  * without ``Next`` the reply waits until the motion itself has begun to decelerate (@P) or
    ended; with it, the reply comes once the motion has started.

This module is pure: time is whatever the caller passes (seconds on the controller's clock).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

from . import rc

COMP_PTP = 1  # MOVE P; 2 (MOVE L) and the others are not modelled
PASS, STOP, ENCODER = "@P", "@0", "@E"
# the option values the controller is sent are rounded to this many decimals (percent)
DECIMALS = 3
# and a pose's joints to this many (degrees)
POSE_DECIMALS = 6


class MoveError(ValueError):
    """A Robot_Move the model refuses; the message says what was wrong."""


@dataclass(frozen=True)
class Profile:
    """A symmetric trapezoid of normalised progress 0..1 over ``duration`` seconds."""

    accel_s: float  # time to reach the top speed (and to stop from it)
    duration: float

    @property
    def decel_start(self) -> float:
        return self.duration - self.accel_s

    def progress(self, t: float) -> float:
        """Fraction of the move done t seconds after its start."""
        ta, total = self.accel_s, self.duration
        if t <= 0.0:
            return 0.0
        if t >= total:
            return 1.0
        peak = 1.0 / (total - ta)  # top speed, in progress per second
        if t < ta:
            return 0.5 * peak * t * t / ta
        if t <= total - ta:
            return peak * (t - 0.5 * ta)
        r = total - t
        return 1.0 - 0.5 * peak * r * r / ta


def leading_joint(dq: Sequence[float], velocity: Sequence[float]) -> int:
    """The joint that sets a PTP move's time: the largest displacement over its speed limit."""
    return max(range(len(dq)), key=lambda j: abs(dq[j]) / velocity[j])


def ptp_profile(
    dq: Sequence[float],
    speed_pct: float,
    accel_pct: float,
    velocity: Sequence[float],
    acceleration: Sequence[float],
) -> Profile | None:
    """The profile of a PTP move by dq (rad) at SPEED and ACCEL (%); None where nothing moves."""
    j = leading_joint(dq, velocity)
    d = abs(dq[j])
    if d == 0.0:
        return None
    v = velocity[j] * speed_pct / 100.0
    a = acceleration[j] * accel_pct / 100.0
    if d >= v * v / a:
        ta = v / a
        return Profile(ta, d / v + ta)
    ta = math.sqrt(d / a)
    return Profile(ta, 2.0 * ta)


@dataclass(frozen=True)
class Move:
    """One Robot_Move as the controller takes it."""

    target: tuple[float, ...]  # rad
    speed_pct: float
    accel_pct: float
    passing: bool  # @P
    next_: bool  # the Next option


def _degrees(v: float) -> str:
    return f"{math.degrees(v):.{POSE_DECIMALS}f}"


def pose_string(q: Sequence[float], passing: bool = True) -> str:
    """A joint pose for Robot_Move: ``@P J(j1, ..., j6)`` in degrees."""
    return f"{PASS if passing else STOP} J({', '.join(_degrees(v) for v in q)})"


def as_sent(
    q: Sequence[float], lower: Sequence[float] | None = None, upper: Sequence[float] | None = None
) -> tuple[float, ...]:
    """The joints (rad) as the controller reads them from ``pose_string``: rounded to its
    decimals. A move planned from these has the controller's own displacement, so the cycle its
    deceleration begins in is the controller's too. Within [lower, upper] where given: a joint
    at a limit that is no whole number of the last decimal rounds inward, never past it."""
    k = 10**POSE_DECIMALS
    out = []
    for j, v in enumerate(q):
        x = math.radians(float(_degrees(v)))
        if lower is not None and x < lower[j]:
            x = math.radians(math.ceil(math.degrees(lower[j]) * k) / k)
        if upper is not None and x > upper[j]:
            x = math.radians(math.floor(math.degrees(upper[j]) * k) / k)
        out.append(x)
    return tuple(out)


def option_string(speed_pct: float, accel_pct: float, next_: bool = True) -> str:
    """``SPEED=s, ACCEL=a, DECEL=a[, NEXT]``."""
    s, a = f"{speed_pct:.{DECIMALS}f}", f"{accel_pct:.{DECIMALS}f}"
    return f"SPEED={s}, ACCEL={a}, DECEL={a}" + (", NEXT" if next_ else "")


def round_up(pct: float) -> float:
    """A percentage as option_string sends it, rounded up: never a slower move than planned."""
    k = 10**DECIMALS
    return math.ceil(pct * k - 1e-6) / k


_POSE = re.compile(r"^\s*(@P|@0|@E)?\s*J\s*\(([^()]*)\)\s*$", re.IGNORECASE)


def parse_move(comp: int, pose: object, option: object, joints: int = 6) -> Move:
    """A Robot_Move's arguments as the model takes them; MoveError says what it cannot take."""
    if comp != COMP_PTP:
        raise MoveError(f"interpolation {comp}: only 1 (PTP, MOVE P) is modelled")
    if not isinstance(pose, str):
        raise MoveError("the pose must be a string such as '@P J(0, 0, 90, 0, 90, 0)'")
    m = _POSE.match(pose)
    if m is None:
        raise MoveError(f"pose {pose!r}: only a joint pose '[@P|@0|@E] J(j1, ..., j{joints})' is modelled")
    try:
        deg = [float(x) for x in m.group(2).split(",")]
    except ValueError:
        raise MoveError(f"pose {pose!r}: the joint values are not numbers") from None
    if len(deg) < joints or not all(math.isfinite(d) for d in deg):
        raise MoveError(f"pose {pose!r}: {joints} finite joint values are needed")
    speed = accel = 100.0
    next_ = False
    for token in str(option or "").split(","):
        key, _, value = token.strip().partition("=")
        key = key.strip().upper()
        if not key:
            continue
        if key == "NEXT" and not value:
            next_ = True
            continue
        if key not in ("SPEED", "ACCEL", "DECEL"):
            raise MoveError(f"option {token.strip()!r}: SPEED, ACCEL, DECEL and NEXT are modelled")
        try:
            pct = float(value)
        except ValueError:
            raise MoveError(f"option {token.strip()!r}: the value is not a number") from None
        if not (0.0 < pct <= 100.0):
            raise MoveError(f"option {token.strip()!r}: a percentage in (0, 100] is needed")
        if key == "SPEED":
            speed = pct
        elif key == "ACCEL":
            accel = pct
        elif pct != accel:
            raise MoveError("DECEL must equal ACCEL: the model's profiles are symmetric")
    passing = (m.group(1) or STOP).upper() == PASS
    return Move(tuple(math.radians(d) for d in deg[:joints]), speed, accel, passing, next_)


@dataclass
class _Running:
    start: float
    dq: tuple[float, ...]
    profile: Profile
    passing: bool

    @property
    def end(self) -> float:
        return self.start + self.profile.duration

    @property
    def released(self) -> float:
        """When the next motion command may start."""
        return self.start + (self.profile.decel_start if self.passing else self.profile.duration)


class Motion:
    """The controller's motion queue: the moves running (overlapping where they blend)."""

    def __init__(self, q0: Sequence[float], velocity: Sequence[float], acceleration: Sequence[float]) -> None:
        self.velocity = tuple(velocity)
        self.acceleration = tuple(acceleration)
        self.base = tuple(float(x) for x in q0)  # where the finished moves left the command
        self.target = self.base  # where the last move started goes
        self.running: list[_Running] = []

    def free_at(self) -> float:
        """From when a new motion command may start (-inf: at once)."""
        return self.running[-1].released if self.running else -math.inf

    def start(self, move: Move, t: float) -> _Running | None:
        """Start ``move`` at t (the caller waited until free_at); None where it moves nothing."""
        dq = tuple(b - a for a, b in zip(self.target, move.target))
        prof = ptp_profile(dq, move.speed_pct, move.accel_pct, self.velocity, self.acceleration)
        self.target = move.target
        if prof is None:
            return None
        r = _Running(t, dq, prof, move.passing)
        self.running.append(r)
        return r

    def position(self, t: float) -> tuple[float, ...]:
        """The command at t; moves that have ended are folded into the base."""
        while self.running and self.running[0].end <= t:
            done = self.running.pop(0)
            self.base = tuple(b + d for b, d in zip(self.base, done.dq))
        q = list(self.base)
        for r in self.running:
            u = r.profile.progress(t - r.start)
            for j, d in enumerate(r.dq):
                q[j] += d * u
        return tuple(q)

    @property
    def moving(self) -> bool:
        return bool(self.running)

    def halt(self, t: float) -> None:
        """Stop where the command is (the caller brakes the servo)."""
        self.base = self.target = self.position(t)
        self.running.clear()


@dataclass
class LateStarts:
    """The emulator's own account of the motions it started: how many, and how many of them a
    cycle or more after the motion before let them, by why: they reached it after that (sent
    late, or sent as planned after a crawl), or the emulator looked again only later (it was held
    off). The driver judges its own lateness from its side (``via_points.Starts``); this says
    what the controller did."""

    started: int = 0
    arrived_late: int = 0
    held_off: int = 0

    @property
    def late(self) -> int:
        return self.arrived_late + self.held_off

    def count(self, start: float, let: float, arrived: float) -> str:
        """A motion started at ``start``, the one before letting it from ``let`` (-inf: none
        running, and then it may start as it ``arrived``); a late one's note, else ''."""
        self.started += 1
        due = rc.next_cycle(let if let > -math.inf else arrived)
        if start <= due + 1e-6:
            return ""
        why = f"{1e3 * (start - due):.1f} ms after the one before let it, at t = {start:.3f} s: "
        if rc.next_cycle(arrived) >= start - 1e-6:
            self.arrived_late += 1
            return why + f"it arrived {1e3 * (arrived - due):.2f} ms after that"
        self.held_off += 1
        return why + "the emulator was held off"

    def summary(self) -> str:
        return (
            f"Robot_Move: {self.started} motions started, {self.late} of them a cycle or more after "
            f"the one before let them ({self.arrived_late} arrived after that, {self.held_off} when "
            "the emulator was held off)"
        )
