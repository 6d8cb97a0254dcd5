"""Time laws: the fraction s(tau) of a segment covered at the fraction tau of its duration.

Each is rest to rest (zero speed at both ends) except ``constant``.
"""

from __future__ import annotations

import math

import numpy as np

LAWS = ("trapezoid", "quintic", "constant")

QUINTIC_PEAK_SPEED = 1.875  # max ds/dtau of the quintic
QUINTIC_PEAK_ACCEL = 10.0 / math.sqrt(3.0)  # max |d2s/dtau2| of the quintic


def quintic(tau: np.ndarray) -> np.ndarray:
    """Rest-to-rest time law s(tau), tau in [0, 1]: zero velocity and acceleration at both ends."""
    t = np.clip(tau, 0.0, 1.0)
    s: np.ndarray = t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
    return s


def smooth_trapezoid(tau: np.ndarray, ramp: float) -> np.ndarray:
    """Constant speed with (1 - cos) velocity ramps of length ``ramp`` (fraction of the duration)."""
    t: np.ndarray = np.clip(tau, 0.0, 1.0)
    if ramp <= 0.0:
        return t
    v = 1.0 / (1.0 - ramp)

    def up(x: np.ndarray) -> np.ndarray:
        return v * (0.5 * x - ramp / (2.0 * math.pi) * np.sin(math.pi * x / ramp))

    return np.where(t < ramp, up(t), np.where(t > 1.0 - ramp, 1.0 - up(1.0 - t), v * (0.5 * ramp + (t - ramp))))


def progress(law: str, tau: np.ndarray, ramp: float) -> np.ndarray:
    """s(tau) of the named law; ``ramp`` is the trapezoid's ramp fraction."""
    if law == "quintic":
        return quintic(tau)
    if law == "constant":
        out: np.ndarray = np.clip(tau, 0.0, 1.0)
        return out
    return smooth_trapezoid(tau, ramp)
