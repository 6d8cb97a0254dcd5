"""Model-based feedforward: joint commands shaped so that a modelled servo's output follows the
reference, for a reference known ahead of time (the experiment's, a path's).

The servo of ``servo.py`` steps a position loop by semi-implicit Euler at its period dt:
a_k = kp (u_k - m_k) - kd v_k, v_(k+1) = v_k + a_k dt, m_(k+1) = m_k + v_(k+1) dt. For the motor to
follow y exactly, u_k = y_k + (kd (y_k - y_(k-1)) / dt + (y_(k+1) - 2 y_k + y_(k-1)) / dt^2) / kp:
the discrete inverse, exact away from the limits. The command waits the dead time and the
driver's command delay before the loop sees it, so each joint's command is that inverse taken
``advance`` ahead on the reference: the reference's future, which a reference published ahead
of its stamps has. The shaped commands are checked against the joint limits and the servo's
velocity and acceleration limits; one that would leave them is refused, never clipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vs6577_kinematics.model import VS6577, RobotModel

from .servo import loop_gains
from .servo_params import ServoParams


def cycle_advance(command_delay_s: float, dt: float) -> float:
    """How far ahead of its stamp a streamed command meets the servo loop, beyond the model's dead
    time: the driver's command delay, then the wait for the next cycle (half a period on average:
    the cycles' phase against the stamps is not known), less one period, because the position a
    cycle reports is the one its own step reached, the answer to that cycle's command."""
    return command_delay_s + 0.5 * dt - dt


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


def shape(t: np.ndarray, q: np.ndarray, how: Shaping, model: RobotModel = VS6577) -> np.ndarray:
    """(N, 6) commands to stamp at t (s, increasing) for the joint reference q (N, 6)."""
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if t.ndim != 1 or q.shape != (t.shape[0], 6) or t.shape[0] < 3:
        raise FeedforwardError(f"expected times (N,) and joints (N, 6) with N >= 3, got {t.shape} and {q.shape}")
    dt = how.dt
    out = np.empty_like(q)
    for j, (f, z) in enumerate(zip(how.servo.joint("natural_hz"), how.servo.joint("damping"), strict=True)):
        kp, kd = loop_gains(f, z)
        at = t + how.advances()[j]
        y0, ym, yp = (np.interp(at + s, t, q[:, j]) for s in (0.0, -dt, dt))  # held at the ends
        out[:, j] = y0 + (kd * (y0 - ym) / dt + (yp - 2.0 * y0 + ym) / (dt * dt)) / kp
    check(t, out, how.servo, model)
    return out


def check(t: np.ndarray, u: np.ndarray, servo: ServoParams, model: RobotModel = VS6577) -> None:
    """FeedforwardError at the first shaped command outside the joint limits, or changing faster
    than the servo's velocity limit or its acceleration limit between samples."""
    lo, hi = (np.asarray(x) for x in model.limits_array())
    names = model.joint_names

    def fail(i: int, j: int, why: str) -> FeedforwardError:
        return FeedforwardError(
            f"feedforward: the shaped command for {names[j]} at t = {t[i] - t[0]:.3f} s {why}; "
            "the model asks for more than the arm allows there (slow the path)"
        )

    bad = np.argwhere((u < lo) | (u > hi))
    if bad.size:
        i, j = (int(x) for x in bad[0])
        raise fail(
            i, j, f"is {math.degrees(u[i, j]):.2f} deg, outside [{math.degrees(lo[j]):g}, {math.degrees(hi[j]):g}]"
        )
    dts = np.diff(t)[:, None]
    v = np.diff(u, axis=0) / dts
    bad = np.argwhere(np.abs(v) > np.asarray(servo.velocity_limit))
    if bad.size:
        i, j = (int(x) for x in bad[0])
        raise fail(i + 1, j, f"moves at {math.degrees(abs(v[i, j])):.1f} deg/s, over the servo's velocity limit")
    a = np.diff(v, axis=0) / dts[1:]
    bad = np.argwhere(np.abs(a) > np.asarray(servo.acceleration_limit))
    if bad.size:
        i, j = (int(x) for x in bad[0])
        raise fail(i + 1, j, f"accelerates at {math.degrees(abs(a[i, j])):.0f} deg/s^2, over the servo's limit")
