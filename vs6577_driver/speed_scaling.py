"""Trajectory time under a speed scaling factor.

A followed trajectory is sampled at its own time tau, which runs at ``factor`` seconds per second
of the clock (joint_trajectory_controller's scaled time, ros2_controllers #1191: ``traj_time_ +=
period * scaling_factor``). The path is the same; only the time along it changes, so the set-point's
velocity is factor x the trajectory's and its acceleration factor^2 x the trajectory's plus
d(factor)/dt x the trajectory's velocity.

Where that controller applies a new factor at once, here the factor moves to a new value only as
fast as keeps that last term inside the joint acceleration limits at the present point of the
trajectory (and at most ``MAX_RATE`` per second): a jump of the factor would be a jump of the
velocity. Holding the factor is always allowed, since a checked trajectory's own acceleration is
inside the limits and factor <= 1.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

NS = 1_000_000_000
LOWEST, HIGHEST = 0.01, 1.0
# the fastest change of the factor (1/s): 0.5 -> 1 in a quarter of a second
MAX_RATE = 2.0
# of the acceleration left over by the trajectory, the share a change of factor may use
HEADROOM = 0.5


def scaling_error(value: float) -> str:
    """Why value is no speed scaling factor ('' when it is one)."""
    if not (LOWEST <= value <= HIGHEST):  # NaN fails too
        return f"speed_scaling must be in [{LOWEST:g}, {HIGHEST:g}], got {value!r}"
    return ""


class ScaledTime:
    """tau (ns) of the trajectory being followed, advanced from the clock."""

    def __init__(self, factor: float = 1.0) -> None:
        self.factor = factor  # the factor in use
        self.target = factor  # the factor asked for
        self.tau_ns = 0
        self._wall_ns: int | None = None

    def restart(self, wall_ns: int) -> None:
        """A trajectory starts at wall_ns: tau = 0."""
        self.tau_ns = 0
        self._wall_ns = wall_ns

    def advance(
        self, wall_ns: int, rates: Callable[[], tuple[Sequence[float], Sequence[float]]], limits: Sequence[float]
    ) -> int:
        """tau at wall_ns. ``rates()``: the trajectory's velocity and acceleration (per unit tau)
        where it is, asked for only while the factor changes (every cycle would cost the servo loop)."""
        if self._wall_ns is None:
            self._wall_ns = wall_ns
        dt = (wall_ns - self._wall_ns) / NS
        if dt <= 0.0:
            return self.tau_ns
        self._wall_ns = wall_ns
        s = self.factor
        if self.target != s:
            velocity, acceleration = rates()
            rate = self._allowed_rate(1.0 if self.target > s else -1.0, velocity, acceleration, limits)
            step = min(abs(self.target - s), rate * dt)
            self.factor = s = s + step if self.target > s else s - step
        self.tau_ns += round(s * dt * NS)
        return self.tau_ns

    def _allowed_rate(
        self, sign: float, velocity: Sequence[float], acceleration: Sequence[float], limits: Sequence[float]
    ) -> float:
        """The largest |d factor/dt| that keeps factor^2 a + d factor/dt v inside +-limit on every joint."""
        s2 = self.factor * self.factor
        rate = MAX_RATE
        for v, a, lim in zip(velocity, acceleration, limits):
            w = sign * v
            if abs(w) < 1e-12:
                continue
            spare = lim - s2 * a if w > 0 else lim + s2 * a  # what is left in the direction w pushes
            rate = min(rate, max(0.0, HEADROOM * spare / abs(w)))
        return rate
