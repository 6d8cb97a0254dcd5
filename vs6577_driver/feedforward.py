"""Model-based feedforward: joint commands shaped so that a modelled servo's output follows the
reference, for a reference known ahead of time (the experiment's, a path's).

The servo of ``servo.py`` steps a position loop by semi-implicit Euler at its period dt:
a_k = kp (u_k - m_k) - kd v_k, v_(k+1) = v_k + a_k dt, m_(k+1) = m_k + v_(k+1) dt. For the motor to
follow y exactly, u_k = y_k + (kd (y_k - y_(k-1)) / dt + (y_(k+1) - 2 y_k + y_(k-1)) / dt^2) / kp:
the discrete inverse, exact away from the limits. The command waits the dead time and the
driver's command delay before the loop sees it, so each joint's command is that inverse taken
``advance`` ahead on the reference: the reference's future, which a reference published ahead
of its stamps has. Where a shaped command would leave the joint limits or the servo's velocity
and acceleration limits, ``shape`` holds the commands inside them by the controller link's rule
(``limits.StepLimiter``) and says where (``Saturation``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np

from vs6577_kinematics.model import VS6577, RobotModel

from .limits import StepLimiter, stopping_speeds
from .servo import loop_gains
from .servo_params import ServoParams


def cycle_advance(command_delay_s: float, dt: float) -> float:
    """How far ahead of its stamp a streamed command meets the servo loop, beyond the model's dead
    time: the driver's command delay, then the wait for the next cycle (half a period on average:
    the cycles' phase against the stamps is not known), less one period, because the position a
    cycle reports is the one its own step reached, the answer to that cycle's command."""
    return command_delay_s + 0.5 * dt - dt


def stream_shaping(servo: ServoParams, dt: float, command_delay_s: float, link: bool = False) -> Shaping:
    """How the driver shapes its stream, at period dt: for its simulated servo's own cycles
    (``cycle_advance``), or on a controller link (``link``), where the model is `vs6577 identify`'s
    of a run on that link, whose dead time already holds the link's cycle and buffer (identify holds
    the commands for the command delay, as the driver does), so the command delay is the advance
    beyond it. The learning inverts the same."""
    return Shaping(servo, dt, command_delay_s if link else cycle_advance(command_delay_s, dt))


# a gap between two streamed commands longer than this starts a new stream (StreamShaper, Saturator)
STREAM_GAP_NS = 50_000_000

# a speed or acceleration at its limit to rounding is at it (as the emulated controller's check,
# rc.SlaveCycle, allows)
ROUNDING = 1.0 + 1e-9


class FeedforwardError(ValueError):
    """A shaped command would leave the arm's limits."""


@dataclass(frozen=True)
class Shaping:
    """How commands are shaped: the servo model, its period, and how far ahead of its stamp a
    command reaches the loop beyond the model's own dead time (``cycle_advance``)."""

    servo: ServoParams
    dt: float
    advance_s: float = 0.0

    def advances(self) -> np.ndarray:
        return self.advance_s + np.asarray(self.servo.joint("dead_time_s"), dtype=float)

    @cached_property
    def gains(self) -> tuple[tuple[float, float], ...]:
        """Each joint's (kp, kd)."""
        return tuple(loop_gains(f, z) for f, z in zip(self.servo.joint("natural_hz"), self.servo.joint("damping")))

    @cached_property
    def gain_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``gains`` as two arrays, kp and kd, a joint each."""
        kp, kd = (np.array(g, dtype=float) for g in zip(*self.gains))
        return kp, kd


@dataclass(frozen=True)
class Saturation:
    """Where ``shape`` held shaped commands inside the limits: how many samples it changed, on
    which joints, and the first."""

    samples: int = 0
    per_joint: tuple[int, ...] = (0, 0, 0, 0, 0, 0)
    first: str = ""  # the first ``violation``

    def message(self) -> str:
        if not self.samples:
            return "feedforward: every shaped or corrected command inside the limits"
        joints = ", ".join(f"joint_{j + 1} {n}" for j, n in enumerate(self.per_joint) if n)
        return (
            f"feedforward: {self.samples} shaped or corrected commands saturated at the limits ({joints}); first "
            f"{self.first}. The commands ask for more than the arm allows there: the arm lags the path (slow the path)"
        )

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Saturation:
        """``as_dict``'s inverse."""
        return cls(int(d["saturated"]), tuple(int(n) for n in d["per_joint"]), str(d["first"]))

    def as_dict(self) -> dict[str, object]:
        return {"saturated": self.samples, "per_joint": list(self.per_joint), "first": self.first}


def shape(
    t: np.ndarray, q: np.ndarray, how: Shaping, model: RobotModel = VS6577, extra: np.ndarray | None = None
) -> tuple[np.ndarray, Saturation]:
    """(N, 6) commands to stamp at t (s, increasing) for the joint reference q (N, 6), held inside
    the limits (``saturate``), and where they had to be. ``extra``: each command's advance beyond
    ``how``'s, where the servo cycles' phase is known (``cycle_waits``)."""
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if t.ndim != 1 or q.shape != (t.shape[0], 6) or t.shape[0] < 3:
        raise FeedforwardError(f"expected times (N,) and joints (N, 6) with N >= 3, got {t.shape} and {q.shape}")
    return held(t, inverse(t, q, how, extra), how.servo, model)


def held(t: np.ndarray, u: np.ndarray, servo: ServoParams, model: RobotModel = VS6577) -> tuple[np.ndarray, Saturation]:
    """The commands u (N, 6) at t as the driver queues them: u itself where every command is inside
    the limits (no ``violation``), else ``saturate``'s."""
    first = violation(t, u, servo, model)
    return saturate(t, u, servo, model, first) if first else (u, Saturation())


def saturate(
    t: np.ndarray, u: np.ndarray, servo: ServoParams, model: RobotModel = VS6577, first: str = ""
) -> tuple[np.ndarray, Saturation]:
    """The commands u (N, 6) at t held inside the joint limits and the servo's velocity and
    acceleration limits by the controller link's rule (``StepLimiter``: a command within reach is
    taken exactly, one beyond it approached as fast as the limits allow, never overshot, and never
    faster than the joint can still stop inside its limits), one at a time as the driver holds
    them (``Saturator``). ``first``: u's first ``violation``, for the Saturation."""
    sat = Saturator(servo, model)
    t = np.asarray(t, dtype=float)
    dts = np.diff(t, prepend=t[0]).tolist()
    out = np.array([sat.take(row, dt, ti - t[0], k == 0) for k, (row, dt, ti) in enumerate(zip(u.tolist(), dts, t))])
    return out, replace(sat.saturation, first=first or sat.saturation.first)


class Saturator:
    """``saturate`` on a stream: the driver holds each shaped or corrected command it queues inside
    the limits as ``vs6577 offline`` holds a whole run's, and counts what it changed. A command
    stamped before the one before it, or a gap of ``gap_ns`` (a new stream, as ``StreamShaper``
    starts one), starts the limiter again from that command, as a run starts from its first."""

    def __init__(self, servo: ServoParams, model: RobotModel = VS6577, gap_ns: int = STREAM_GAP_NS) -> None:
        self.model = replace(model, velocity=tuple(servo.velocity_limit), acceleration=tuple(servo.acceleration_limit))
        self.gap_ns = gap_ns
        self._lim: StepLimiter | None = None
        self._last_ns = 0
        self._t0_ns = 0
        self.samples = 0
        self.per_joint = [0] * 6
        self.first = ""

    @property
    def saturation(self) -> Saturation:
        return Saturation(self.samples, tuple(self.per_joint), self.first)

    def push(self, stamp_ns: int, u: list[float]) -> list[float]:
        """The command to queue at stamp_ns for the command u."""
        dt_ns = stamp_ns - self._last_ns
        again = self._lim is None or not 0 < dt_ns <= self.gap_ns
        if again:
            self._t0_ns = stamp_ns
        self._last_ns = stamp_ns
        return self.take(u, dt_ns / 1e9, (stamp_ns - self._t0_ns) / 1e9, again)

    def take(self, u: list[float], dt: float, t: float, again: bool = False) -> list[float]:
        """``push`` in seconds: u a time dt after the command before it, at t in its stream; ``again``:
        the first of a stream. (Offline, where stamps in whole nanoseconds would round dt.)"""
        if self._lim is None or again:
            m = self.model
            self._lim = StepLimiter([min(max(x, lo), hi) for x, lo, hi in zip(u, m.lower, m.upper)], m)
            out = self._lim.q[:]
        else:
            out = self._lim.step(u, dt)
        changed = [j for j in range(6) if abs(out[j] - u[j]) > 1e-12]
        if changed:
            self.samples += 1
            for j in changed:
                self.per_joint[j] += 1
            if not self.first:
                j = changed[0]
                self.first = (
                    f"{self.model.joint_names[j]} at t = {t:.3f} s held at {math.degrees(out[j]):.6g} deg for "
                    f"{math.degrees(u[j]):.6g} deg"
                )
        return out


def cycle_waits(stamps_ns: np.ndarray, command_delay_ns: int, first_cycle_ns: int, period_ns: int) -> np.ndarray:
    """How much each command's wait for its servo cycle differs from the half period
    ``cycle_advance`` assumes (s), for cycles at first_cycle_ns + k period_ns."""
    wait = (first_cycle_ns - (np.asarray(stamps_ns, dtype=np.int64) + command_delay_ns)) % period_ns
    out: np.ndarray = (wait - 0.5 * period_ns) / 1e9
    return out


def violation(t: np.ndarray, u: np.ndarray, servo: ServoParams, model: RobotModel = VS6577) -> str:
    """The first shaped command outside the joint limits, changing faster than the servo's
    velocity limit or its acceleration limit between samples, or moving toward a joint limit faster
    than it can still stop inside it (what ``StepLimiter`` would change), e.g. "joint_2 at t = 0.499 s is
    36208.99 deg, outside [-100, 135]"; '' when every command is inside them."""
    lo, hi = (np.asarray(x) for x in model.limits_array())

    def at(i: int, j: int, why: str) -> str:
        return f"{model.joint_names[j]} at t = {t[i] - t[0]:.3f} s {why}"

    bad = np.argwhere((u < lo) | (u > hi))
    if bad.size:
        i, j = (int(x) for x in bad[0])
        return at(
            i, j, f"is {math.degrees(u[i, j]):.2f} deg, outside [{math.degrees(lo[j]):g}, {math.degrees(hi[j]):g}]"
        )
    dts = np.diff(t)[:, None]
    v = np.diff(u, axis=0) / dts
    bad = np.argwhere(np.abs(v) > np.asarray(servo.velocity_limit) * ROUNDING)
    if bad.size:
        i, j = (int(x) for x in bad[0])
        return at(i + 1, j, f"moves at {math.degrees(abs(v[i, j])):.1f} deg/s, over the servo's velocity limit")
    # each step's speed change over its own period, from rest before the first (as the limiter starts)
    a = np.diff(v, axis=0, prepend=np.zeros((1, v.shape[1]))) / dts
    bad = np.argwhere(np.abs(a) > np.asarray(servo.acceleration_limit) * ROUNDING)
    if bad.size:
        i, j = (int(x) for x in bad[0])
        return at(i + 1, j, f"accelerates at {math.degrees(abs(a[i, j])):.0f} deg/s^2, over the servo's limit")
    # the limiter's braking curve: never faster toward a joint limit than the joint can still stop
    amax = np.asarray(servo.acceleration_limit)
    up, down = stopping_speeds(hi - u[:-1], amax, dts), stopping_speeds(u[:-1] - lo, amax, dts)
    over = np.maximum(v - up * ROUNDING, -down * ROUNDING - v) * dts  # how far past the curve in a step
    bad = np.argwhere(over > 1e-12)  # rounding at a limit the joint holds is not past it
    if bad.size:
        i, j = (int(x) for x in bad[0])
        speed = math.degrees(abs(v[i, j]))
        return at(i + 1, j, f"moves at {speed:.1f} deg/s, faster than it can stop inside its limits")
    return ""


def check(t: np.ndarray, u: np.ndarray, servo: ServoParams, model: RobotModel = VS6577) -> None:
    """FeedforwardError at the first ``violation``."""
    why = violation(t, u, servo, model)
    if why:
        raise FeedforwardError(
            f"feedforward: the shaped command for {why}; the model asks for more than the arm allows there "
            "(slow the path)"
        )


def _reach_periods(how: Shaping) -> int:
    """How many periods past its stamp a command's inverse reaches (its advance, the difference
    and a cycle's wait), and so how long before its motion a reference must be known."""
    return max(1, math.ceil(float(how.advances().max()) / how.dt) + 3)


def preroll(t: np.ndarray, q: np.ndarray, how: Shaping) -> tuple[np.ndarray, np.ndarray]:
    """The reference with its first sample held for the advance before it: the loop must be told
    of the first motion that long before it starts, by commands stamped before the reference's
    first (the driver queues them like any other while they are not yet due)."""
    k = _reach_periods(how)
    step = float(t[1] - t[0]) if t.shape[0] > 1 else how.dt
    before = t[0] - step * np.arange(k, 0, -1)
    return np.concatenate([before, t]), np.vstack([np.tile(q[0], (k, 1)), q])


class StreamShaper:
    """``shape`` on a stream: each command is released, shaped, once commands reaching ``advance``
    plus a period beyond its stamp have arrived; the driver queues it for its stamp as any other.
    A stream starts with its first command held for the advance before it (``preroll``), so the
    first motion is shaped too. A stream fed early enough (the experiment publishes 0.5 s ahead)
    loses no time to it. A gap in the stream (a pause, a new stream) drops what waits (the last
    reach of the stream before it, stale by then) and starts again: the arm holds the last
    command released, as it would at a stream's end."""

    def __init__(
        self,
        how: Shaping,
        gap_ns: int = STREAM_GAP_NS,
        first_cycle: Callable[[], int] | None = None,
        command_delay_ns: int = 0,
    ) -> None:
        """``first_cycle()``: a servo cycle's time, where the cycles (one each ``how.dt``) have a
        known phase, so each command is shaped for the cycle that will take it (``cycle_waits``)."""
        self.how = how
        self.period_ns = round(how.dt * 1e9)
        self.first_cycle, self.command_delay_ns = first_cycle, command_delay_ns
        self.reach_ns = _reach_periods(how) * self.period_ns
        self.back_ns = round((max(0.0, -float(how.advances().min())) + 2.0 * how.dt) * 1e9)
        self.gap_ns = max(gap_ns, 5 * self.period_ns)
        # the window, as arrays written in place: a command a message, and turning lists into
        # arrays at every one cost more than the shaping itself
        self._t = np.empty(64, dtype=np.int64)
        self._q = np.empty((64, 6))
        self.n = 0  # rows of the window in use
        self.next = 0  # the first command not yet released

    def push(self, stamp_ns: int, q: list[float]) -> list[tuple[int, list[float]]]:
        """The commands this one releases: (stamp, shaped command), oldest first."""
        out: list[tuple[int, list[float]]] = []
        if self.n and not 0 < stamp_ns - int(self._t[self.n - 1]) <= self.gap_ns:
            self.flush()  # what waited is past its time now: dropped, never applied late
        if not self.n:
            k = _reach_periods(self.how)
            for i in range(k, 0, -1):
                self._append(stamp_ns - i * self.period_ns, q)
        self._append(stamp_ns, q)
        t_ns = self._t[: self.n]
        ready = self.next + int(np.searchsorted(t_ns[self.next :], stamp_ns - self.reach_ns, side="right"))
        if ready > self.next and self.n >= 3:
            t = (t_ns - t_ns[0]) / 1e9
            extra = None
            if self.first_cycle is not None:
                extra = cycle_waits(t_ns, self.command_delay_ns, self.first_cycle(), self.period_ns)
            u = inverse(t, self._q[: self.n], self.how, extra, slice(self.next, ready))
            out += zip(t_ns[self.next : ready].tolist(), u.tolist())
            self.next = ready
        self._forget()
        return out

    def flush(self) -> list[tuple[int, list[float]]]:
        """What waits, unshaped; the stream starts again with the next command."""
        out = list(zip(self._t[self.next : self.n].tolist(), self._q[self.next : self.n].tolist()))
        self.n = self.next = 0
        return out

    def waiting(self) -> list[int]:
        """The stamps of the commands not yet released."""
        out: list[int] = self._t[self.next : self.n].tolist()
        return out

    def _append(self, stamp_ns: int, q: list[float]) -> None:
        if self.n == self._t.shape[0]:
            self._t = np.resize(self._t, 2 * self.n)
            self._q = np.resize(self._q, (2 * self.n, 6))
        self._t[self.n] = stamp_ns
        self._q[self.n] = q
        self.n += 1

    def _forget(self) -> None:
        """Keep only what the next command's inverse reaches back to."""
        if self.next < self.n:
            keep_from = int(self._t[self.next]) - self.back_ns
            k = min(self.next, int(np.searchsorted(self._t[: self.next], keep_from, side="left")))
            if k:
                m = self.n - k
                self._t[:m] = self._t[k : self.n]
                self._q[:m] = self._q[k : self.n]
                self.n, self.next = m, self.next - k


def inverse(
    t: np.ndarray, q: np.ndarray, how: Shaping, extra: np.ndarray | None = None, rows: slice = slice(None)
) -> np.ndarray:
    """The commands ``shape`` gives, without its limit check: linear in q (so it takes an error as well
    as a reference); the driver checks each command it queues. ``rows``: only those samples'."""
    dt = how.dt
    base = t[rows] + (0.0 if extra is None else extra[rows])
    at = base[:, None] + how.advances()[None, :]  # (n, 6): each joint's own advance
    y0, ym, yp = _interp_joints(np.array([at, at - dt, at + dt]), t, q)
    kp, kd = how.gain_arrays
    out: np.ndarray = y0 + (kd * (y0 - ym) / dt + (yp - 2.0 * y0 + ym) / (dt * dt)) / kp
    return out


def _interp_joints(x: np.ndarray, t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """np.interp of each joint's column of q (N, 6) at x (..., 6), held at the ends, for all joints
    and times in one pass: the driver shapes a command per message, and six np.interp calls a
    sample cost it more than the message itself."""
    last = t.shape[0] - 1
    i = np.minimum(np.maximum(np.searchsorted(t, x, side="right") - 1, 0), max(last - 1, 0))
    j = np.minimum(i + 1, last)
    span = t[j] - t[i]
    w = np.minimum(np.maximum((x - t[i]) / np.where(span > 0, span, 1.0), 0.0), 1.0)
    cols = np.arange(q.shape[1])
    lo = q[i, cols]
    out: np.ndarray = lo + w * (q[j, cols] - lo)
    return out
