"""Shaped or corrected commands held inside the arm's limits: the joint limits and the servo's
velocity and acceleration limits, by the controller link's rule (``limits.StepLimiter``), one
command at a time as the driver queues them (``Saturator``) or a whole run's as ``vs6577 offline``
and ``vs6577 learn`` hold them (``saturate``), and where they had to be (``Saturation``)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from vs6577_kinematics.model import VS6577, RobotModel

from .limits import StepLimiter, stopping_speeds
from .servo_params import ServoParams

# a gap between two streamed commands longer than this starts a new stream (StreamShaper, Saturator)
STREAM_GAP_NS = 50_000_000

# a speed or acceleration at its limit to rounding is at it (as the emulated controller's check,
# rc.SlaveCycle, allows)
ROUNDING = 1.0 + 1e-9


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
            f"{self.first}. The commands ask for more than the arm allows there: the arm lags the path (slow the "
            "path; where it has corners or noise, smooth it with the feedforward filter)"
        )

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Saturation:
        """``as_dict``'s inverse."""
        return cls(int(d["saturated"]), tuple(int(n) for n in d["per_joint"]), str(d["first"]))

    def as_dict(self) -> dict[str, object]:
        return {"saturated": self.samples, "per_joint": list(self.per_joint), "first": self.first}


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

    def restart(self, stamp_ns: int, q: list[float]) -> None:
        """Start again from the set-point q, at rest, as at stamp_ns: the next ``push`` is a step from it."""
        m = self.model
        self._lim = StepLimiter([min(max(x, lo), hi) for x, lo, hi in zip(q, m.lower, m.upper)], m)
        self._last_ns = self._t0_ns = stamp_ns

    def continues(self, stamp_ns: int) -> bool:
        """A command at stamp_ns continues the stream (else ``push`` starts again from it)."""
        return self._lim is not None and 0 < stamp_ns - self._last_ns <= self.gap_ns

    def push(self, stamp_ns: int, u: list[float]) -> list[float]:
        """The command to queue at stamp_ns for the command u."""
        dt_ns = stamp_ns - self._last_ns
        again = not self.continues(stamp_ns)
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
