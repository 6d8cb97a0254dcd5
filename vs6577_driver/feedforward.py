"""Model-based feedforward: joint commands shaped so that a modelled servo's output follows the
reference, for a reference known ahead of time (the experiment's, a path's).

The servo of ``servo.py`` steps a position loop by semi-implicit Euler at its period dt:
a_k = kp (u_k - m_k) - kd v_k, v_(k+1) = v_k + a_k dt, m_(k+1) = m_k + v_(k+1) dt. For the motor to
follow y exactly, u_k = y_k + (kd (y_k - y_(k-1)) / dt + (y_(k+1) - 2 y_k + y_(k-1)) / dt^2) / kp:
the discrete inverse, exact away from the limits. The command waits the dead time and the
driver's command delay before the loop sees it, so each joint's command is that inverse taken
``advance`` ahead on the reference: the reference's future, which a reference published ahead
of its stamps has. Where a shaped command would leave the joint limits or the servo's velocity
and acceleration limits, ``shape`` holds the commands inside them (``saturation.held``) and says
where (``saturation.Saturation``).

A reference with corners or noise (poses sampled at 100 Hz and replayed piecewise linear, a
measured path) asks the inverse for impulses: its second difference over dt^2 / kp amplifies a
velocity step or a rounding 4 / (kp dt^2) times (some 6600 for 4 Hz at 1024 Hz). ``Shaping.filter_hz``
smooths the reference first by a zero-phase Gaussian (``gaussian_taps``), so the modelled servo
follows the smoothed reference; the filter takes its lag from the reference's future (it reaches
its half-width further ahead), so it adds none.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from vs6577_kinematics.model import VS6577, RobotModel

from .joint_trajectory import Plan
from .reference_filter import gaussian_taps
from .saturation import STREAM_GAP_NS, Saturation, Saturator, held, violation
from .servo import loop_gains
from .servo_params import ServoParams


def cycle_advance(command_delay_s: float, dt: float) -> float:
    """How far ahead of its stamp a streamed command meets the servo loop, beyond the model's dead
    time: the driver's command delay, then the wait for the next cycle (half a period on average:
    the cycles' phase against the stamps is not known), less one period, because the position a
    cycle reports is the one its own step reached, the answer to that cycle's command."""
    return command_delay_s + 0.5 * dt - dt


def stream_shaping(
    servo: ServoParams, dt: float, command_delay_s: float, link: bool = False, filter_hz: float = 0.0
) -> Shaping:
    """How the driver shapes its stream, at period dt: for its simulated servo's own cycles
    (``cycle_advance``), or on a controller link (``link``), where the model is `vs6577 identify`'s
    of a run on that link, whose dead time already holds the link's cycle and buffer (identify holds
    the commands for the command delay, as the driver does), so the command delay is the advance
    beyond it. The learning inverts the same. ``filter_hz``: ``Shaping.filter_hz``."""
    return Shaping(servo, dt, command_delay_s if link else cycle_advance(command_delay_s, dt), filter_hz)


class FeedforwardError(ValueError):
    """A shaped command would leave the arm's limits."""


@dataclass(frozen=True)
class Shaping:
    """How commands are shaped: the servo model, its period, how far ahead of its stamp a
    command reaches the loop beyond the model's own dead time (``cycle_advance``), and the cutoff of
    the reference's zero-phase filter (``gaussian_taps``; 0: none, the inverse exact)."""

    servo: ServoParams
    dt: float
    advance_s: float = 0.0
    filter_hz: float = 0.0

    @cached_property
    def taps(self) -> np.ndarray:
        """The filter's weights, of the samples -h..h periods about each ([1.0]: none)."""
        return gaussian_taps(self.filter_hz, self.dt) if self.filter_hz else np.ones(1)

    @property
    def half_width(self) -> int:
        """h: how many periods the filter reaches either side."""
        return (self.taps.shape[0] - 1) // 2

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

    @cached_property
    def offsets(self) -> np.ndarray:
        """Where the inverse reads the reference about a command's own time (s, beyond its advance):
        -h-1 .. h+1 periods, the filter's taps either side of the difference's three samples."""
        h = self.half_width
        out: np.ndarray = np.arange(-h - 1, h + 2) * self.dt
        return out

    def invert(self, y: np.ndarray) -> np.ndarray:
        """The commands from the reference read at ``offsets`` (axis 0): the filter's taps at the
        difference's three samples, then the discrete inverse of the servo loop."""
        h, dt = self.half_width, self.dt
        if h:
            ym, y0, yp = (np.tensordot(self.taps, y[m : m + 2 * h + 1], axes=1) for m in (0, 1, 2))
        else:
            ym, y0, yp = y
        kp, kd = self.gain_arrays
        out: np.ndarray = y0 + (kd * (y0 - ym) / dt + (yp - 2.0 * y0 + ym) / (dt * dt)) / kp
        return out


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


def cycle_waits(stamps_ns: np.ndarray, command_delay_ns: int, first_cycle_ns: int, period_ns: int) -> np.ndarray:
    """How much each command's wait for its servo cycle differs from the half period
    ``cycle_advance`` assumes (s), for cycles at first_cycle_ns + k period_ns."""
    wait = (first_cycle_ns - (np.asarray(stamps_ns, dtype=np.int64) + command_delay_ns)) % period_ns
    out: np.ndarray = (wait - 0.5 * period_ns) / 1e9
    return out


def check(t: np.ndarray, u: np.ndarray, servo: ServoParams, model: RobotModel = VS6577) -> None:
    """FeedforwardError at the first ``violation``."""
    why = violation(t, u, servo, model)
    if why:
        raise FeedforwardError(
            f"feedforward: the shaped command for {why}; the model asks for more than the arm allows there "
            "(slow the path)"
        )


def _reach_periods(how: Shaping) -> int:
    """How many periods past its stamp a command's inverse reaches (its advance, the filter's
    half-width, the difference and a cycle's wait), and so how long before its motion a reference
    must be known."""
    return max(1, math.ceil(float(how.advances().max()) / how.dt) + how.half_width + 3)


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
        self.back_ns = round((max(0.0, -float(how.advances().min())) + (how.half_width + 2.0) * how.dt) * 1e9)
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


class PlanShaper:
    """``inverse`` of a followed trajectory (``command_path.CommandPath``): its whole future is
    known, so each set-point is shaped from the trajectory itself, read in its own time under the
    speed scaling factor, and held inside the limits (``Saturator``). ``how.advance_s`` is how far
    ahead of the time it is asked for a set-point meets the loop, beyond the model's dead time:
    in sim -dt (the cycle steps on the set-point of its own time, and reports what that step
    reached), on a controller link 0 (identify's dead time holds the link and its buffer). Where
    the trajectory starts, the motion its first advance holds cannot be led: the set-point steps
    there, within the limits."""

    def __init__(self, how: Shaping, model: RobotModel = VS6577) -> None:
        self.how = how
        self.saturator = Saturator(how.servo, model)
        # each joint's reading times about a set-point, ns of the trajectory's time at factor 1
        self._reach_ns = (how.advances()[None, :] + how.offsets[:, None]) * 1e9
        self._period_ns = round(how.dt * 1e9)

    def start(self, t_ns: int, here: list[float]) -> None:
        """A trajectory starts at t_ns from the set-point ``here``: the limiter steps from it. (Asked
        a period or a slave-mode cycle apart, it then holds each set-point to the one before; asked
        for via-points, further apart than a stream's gap, it starts again at each, and the link's
        segments keep the limits.)"""
        self.saturator.restart(t_ns - self._period_ns, here)

    def command(self, plan: Plan, tau_ns: int, factor: float, t_ns: int) -> list[float]:
        """The set-point at t_ns, where the trajectory's own time is tau_ns."""
        u = self.how.invert(plan.positions_at(tau_ns + factor * self._reach_ns))
        return self.saturator.push(t_ns, u.tolist())


def inverse(
    t: np.ndarray, q: np.ndarray, how: Shaping, extra: np.ndarray | None = None, rows: slice = slice(None)
) -> np.ndarray:
    """The commands ``shape`` gives, without its limit check: linear in q (so it takes an error as well
    as a reference); the driver checks each command it queues. ``rows``: only those samples'."""
    base = t[rows] + (0.0 if extra is None else extra[rows])
    at = base[:, None] + how.advances()[None, :]  # (n, 6): each joint's own advance
    return how.invert(_interp_joints(at[None] + how.offsets[:, None, None], t, q))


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
