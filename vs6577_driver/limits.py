"""Motion limits: the braking curve, and the limiter that keeps set-points inside joint, velocity
and acceleration limits (used by the serial driver; the simulated servo applies the same curve)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from vs6577_kinematics.model import VS6577, RobotModel


def stopping_speed(room: float, amax: float, dt: float) -> float:
    """The largest speed v >= 0 with v*dt + v^2 / (2 amax) <= room: one more step at v, then braking
    at amax, still stops within ``room`` (the discrete braking curve)."""
    return max(0.0, -amax * dt + math.sqrt((amax * dt) ** 2 + 2.0 * amax * max(room, 0.0)))


def stopping_speeds(room: np.ndarray, amax: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """``stopping_speed`` of arrays, element by element."""
    out: np.ndarray = np.maximum(0.0, -amax * dt + np.sqrt((amax * dt) ** 2 + 2.0 * amax * np.maximum(room, 0.0)))
    return out


class StepLimiter:
    """Turns targets into set-points that respect joint, velocity and acceleration limits.

    A target the joint can reach this step within its limits, arriving at the target's own speed
    (so that it can go on following it), is taken exactly: a smooth command passes unchanged, no
    lag added. Otherwise the step moves toward the target as fast as allowed: speed at most vmax,
    speed change at most amax * dt, and never faster than it can still stop at the target (so it
    does not overshoot a command that jumped). In both cases it never moves faster than it can
    still stop inside the joint limits.
    """

    def __init__(self, q0: Sequence[float], model: RobotModel = VS6577, velocity_scale: float = 1.0) -> None:
        self.scale = velocity_scale
        self.q = [float(v) for v in q0]
        self.v = [0.0] * 6
        self.last_target = self.q[:]
        self.target_v = [0.0] * 6  # the target's speed over the last step
        self.lower, self.upper = model.lower, model.upper
        self.vmax, self.amax = model.velocity, model.acceleration

    def step(self, target: Sequence[float], dt: float) -> list[float]:
        for j in range(6):
            lo, hi = self.lower[j], self.upper[j]
            t = min(max(float(target[j]), lo), hi)
            a, vmax = self.amax[j], self.vmax[j] * self.scale
            q0, v0 = self.q[j], self.v[j]
            d = t - q0
            dv = a * dt
            # the braking curve to the joint limit ahead: the fastest speed that still stops there
            v_up = stopping_speed(hi - q0, a, dt)
            v_down = stopping_speed(q0 - lo, a, dt)
            v = d / dt
            vt = (t - self.last_target[j]) / dt
            self.last_target[j] = t
            vt_before, self.target_v[j] = self.target_v[j], vt
            if abs(v) <= vmax and abs(v - v0) <= dv and abs(v - vt) <= dv and -v_down <= v <= v_up:
                q = t
            else:
                # Out of reach this step: closed along the braking curve, relative to the target's
                # own speed where the target moves within the limits (a target once out of reach
                # would otherwise be lagged by vt^2 / (2 amax) for as long as it moves), and to
                # where it is where it jumped (so a jumped target is never overshot).
                base = vt if abs(vt) <= vmax and abs(vt - vt_before) <= dv else 0.0
                g = d - base * dt  # the gap as seen moving with the target
                w = math.copysign(stopping_speed(abs(g), a, dt), g)
                if abs(w) * dt > abs(g):  # arrives within this step
                    w = g / dt
                v = max(-vmax, min(vmax, base + w))
                v = min(max(v, v0 - dv), v0 + dv)
                v = min(max(v, -v_down), v_up)
                q = min(max(q0 + v * dt, lo), hi)
            self.v[j] = (q - q0) / dt
            self.q[j] = q
        return self.q[:]
