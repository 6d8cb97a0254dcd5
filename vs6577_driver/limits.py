"""Motion limits: the braking curve, and the limiter that keeps set-points inside joint, velocity
and acceleration limits (used by the serial driver; the simulated servo applies the same curve)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from vs6577_kinematics.model import VS6577, RobotModel


def stopping_speed(room: float, amax: float, dt: float) -> float:
    """The largest speed v >= 0 with v*dt + v^2 / (2 amax) <= room: one more step at v, then braking
    at amax, still stops within ``room`` (the discrete braking curve)."""
    return max(0.0, -amax * dt + math.sqrt((amax * dt) ** 2 + 2.0 * amax * max(room, 0.0)))


class StepLimiter:
    """Turns targets into set-points that respect joint, velocity and acceleration limits.

    Each step moves toward the target as fast as allowed: speed at most vmax, speed change
    at most amax * dt, and never faster than it can still stop inside the joint limits or
    at the target (so it does not overshoot a command that jumped).
    """

    def __init__(self, q0: Sequence[float], model: RobotModel = VS6577, velocity_scale: float = 1.0) -> None:
        self.scale = velocity_scale
        self.q = [float(v) for v in q0]
        self.v = [0.0] * 6
        self.lower, self.upper = model.lower, model.upper
        self.vmax, self.amax = model.velocity, model.acceleration

    def step(self, target: Sequence[float], dt: float) -> list[float]:
        for j in range(6):
            t = min(max(float(target[j]), self.lower[j]), self.upper[j])
            a, vmax = self.amax[j], self.vmax[j] * self.scale
            d = t - self.q[j]
            # the fastest speed toward the target from which the joint can still stop there
            v = math.copysign(stopping_speed(abs(d), a, dt), d)
            v = max(-vmax, min(vmax, v))
            if abs(v) * dt > abs(d):  # arrives within this step
                v = d / dt
            v = min(max(v, self.v[j] - a * dt), self.v[j] + a * dt)
            q = min(max(self.q[j] + v * dt, self.lower[j]), self.upper[j])
            self.v[j] = (q - self.q[j]) / dt
            self.q[j] = q
        return self.q[:]
