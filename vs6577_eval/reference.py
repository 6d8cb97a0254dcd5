"""The paper's experiment as a sampled reference: home -> circle start -> 5 cm circle -> home.

Point-to-point phases move in joint space with a quintic time law and their
reference pose is the FK of that joint path, so the reference is exactly
trackable. ``step=True`` instead holds the *target* as the reference for the
whole phase, as the paper's reference did (its ~0.2 m transition "errors").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from vs6577_kinematics.fk import forward_batch
from vs6577_kinematics.model import VS6577, RobotModel
from vs6577_kinematics.pose import pose_matrix
from vs6577_kinematics.selection import solve_nearest, solve_path

PHASES = ("transition", "circle", "return")
CIRCLE_LAWS = ("trapezoid", "quintic", "constant")


class ProfileError(ValueError):
    """An experiment profile with values outside what is allowed."""


@dataclass(frozen=True)
class ExperimentProfile:
    """Timing and geometry of the experiment. Lengths m, angles rad, times s."""

    name: str = "short"
    transition_s: float = 5.0
    circle_s: float = 20.0
    return_s: float = 5.0
    rate_hz: float = 1024.0
    home_xyz: tuple[float, float, float] = (0.598, 0.0, 0.790)
    home_rpy: tuple[float, float, float] = (0.0, math.pi / 2, 0.0)
    start_xyz: tuple[float, float, float] = (0.35, 0.0, 0.60)
    start_rpy: tuple[float, float, float] = (0.0, math.pi, 0.0)
    radius_m: float = 0.05
    step: bool = False
    circle_law: str = "trapezoid"
    ramp_fraction: float = 0.05

    def __post_init__(self) -> None:
        for key in ("transition_s", "circle_s", "return_s"):
            v = getattr(self, key)
            if not (math.isfinite(v) and 0.0 < v <= 3600.0):
                raise ProfileError(f"profile {self.name!r}: {key} must be in (0, 3600] s, got {v}")
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 10000.0):
            raise ProfileError(f"profile {self.name!r}: rate_hz must be in [1, 10000], got {self.rate_hz}")
        if not (math.isfinite(self.radius_m) and 0.0 < self.radius_m <= 0.5):
            raise ProfileError(f"profile {self.name!r}: radius_m must be in (0, 0.5] m, got {self.radius_m}")
        if self.circle_law not in CIRCLE_LAWS:
            raise ProfileError(
                f"profile {self.name!r}: circle_law must be one of {CIRCLE_LAWS}, got {self.circle_law!r}"
            )
        if not (0.0 <= self.ramp_fraction <= 0.5):
            raise ProfileError(f"profile {self.name!r}: ramp_fraction must be in [0, 0.5], got {self.ramp_fraction}")

    @property
    def duration_s(self) -> float:
        return self.transition_s + self.circle_s + self.return_s

    @property
    def centre_xyz(self) -> tuple[float, float, float]:
        # The start point sits at angle 0 of the circle.
        x, y, z = self.start_xyz
        return (x - self.radius_m, y, z)


PROFILES: dict[str, ExperimentProfile] = {
    "short": ExperimentProfile(),
    # The paper's real-robot run: 0-22.465 s, 22.465-391.331 s, 391.331-430.645 s.
    "paper": ExperimentProfile(
        name="paper", transition_s=22.465, circle_s=391.331 - 22.465, return_s=430.645 - 391.331
    ),
    # The paper's simulation: 0-50 s, 50-410 s, 410-500 s.
    "paper_sim": ExperimentProfile(name="paper_sim", transition_s=50.0, circle_s=360.0, return_s=90.0),
}


def profile(name: str, **overrides: Any) -> ExperimentProfile:
    """A named profile, optionally with fields replaced (e.g. step=True)."""
    try:
        base = PROFILES[name]
    except KeyError:
        raise ProfileError(f"unknown profile {name!r}; choose one of {sorted(PROFILES)}") from None
    return replace(base, **overrides) if overrides else base


@dataclass(frozen=True)
class Trajectory:
    t: np.ndarray  # (N,) s from the start
    poses: np.ndarray  # (N, 4, 4) reference TCP poses in base_link
    q: np.ndarray  # (N, 6) joint path (rad) that realises the reference
    phase: np.ndarray  # (N,) index into PHASES
    windows: dict[str, tuple[float, float]]  # phase -> (start, end) s
    profile: ExperimentProfile

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def positions(self) -> np.ndarray:
        return self.poses[:, :3, 3]


def quintic(tau: np.ndarray) -> np.ndarray:
    """Rest-to-rest time law s(tau), tau in [0, 1]: zero velocity and acceleration at both ends."""
    t = np.clip(tau, 0.0, 1.0)
    s: np.ndarray = t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
    return s


QUINTIC_PEAK_SPEED = 1.875  # max ds/dtau of the quintic


def smooth_trapezoid(tau: np.ndarray, ramp: float) -> np.ndarray:
    """Constant speed with (1 - cos) velocity ramps of length ``ramp`` (fraction of the duration)."""
    t: np.ndarray = np.clip(tau, 0.0, 1.0)
    if ramp <= 0.0:
        return t
    v = 1.0 / (1.0 - ramp)

    def up(x: np.ndarray) -> np.ndarray:
        return v * (0.5 * x - ramp / (2.0 * math.pi) * np.sin(math.pi * x / ramp))

    return np.where(t < ramp, up(t), np.where(t > 1.0 - ramp, 1.0 - up(1.0 - t), v * (0.5 * ramp + (t - ramp))))


def circle_angle(tau: np.ndarray, prof: ExperimentProfile) -> np.ndarray:
    if prof.circle_law == "quintic":
        s = quintic(tau)
    elif prof.circle_law == "constant":
        s = np.clip(tau, 0.0, 1.0)
    else:
        s = smooth_trapezoid(tau, prof.ramp_fraction)
    return 2.0 * math.pi * s


def circle_poses(angle: np.ndarray, prof: ExperimentProfile) -> np.ndarray:
    cx, cy, cz = prof.centre_xyz
    T = np.broadcast_to(pose_matrix(prof.start_xyz, rpy=prof.start_rpy), (angle.shape[0], 4, 4)).copy()
    T[:, 0, 3] = cx + prof.radius_m * np.cos(angle)
    T[:, 1, 3] = cy + prof.radius_m * np.sin(angle)
    T[:, 2, 3] = cz
    return T


def generate(prof: ExperimentProfile | str = "short", model: RobotModel = VS6577) -> Trajectory:
    """Sample the experiment at ``prof.rate_hz``."""
    if isinstance(prof, str):
        prof = profile(prof)
    T_home = pose_matrix(prof.home_xyz, rpy=prof.home_rpy)
    T_start = pose_matrix(prof.start_xyz, rpy=prof.start_rpy)
    q_home = solve_nearest(T_home, None, model=model)
    q_start = solve_nearest(T_start, q_home, model=model)

    t1 = prof.transition_s
    t2 = t1 + prof.circle_s
    t_end = t2 + prof.return_s
    n = round(t_end * prof.rate_hz) + 1
    t = np.arange(n) / prof.rate_hz
    phase = np.where(t < t1, 0, np.where(t < t2, 1, 2)).astype(np.int8)
    i1 = int(np.searchsorted(t, t1))
    i2 = int(np.searchsorted(t, t2))

    q = np.empty((n, 6))
    poses = np.empty((n, 4, 4))

    # circle: IK of the geometric path, continuity from the circle start
    ang = circle_angle((t[i1:i2] - t1) / prof.circle_s, prof)
    poses[i1:i2] = circle_poses(ang, prof)
    q[i1:i2] = solve_path(poses[i1:i2], q_start, model=model)
    q_circle_end = solve_nearest(
        circle_poses(np.array([2.0 * math.pi]), prof)[0], q[i2 - 1] if i2 > i1 else q_start, model=model
    )

    if prof.step:
        q[:i1] = q_start
        poses[:i1] = T_start
        q[i2:] = q_home
        poses[i2:] = T_home
    else:
        s = quintic(t[:i1] / t1)[:, None]
        q[:i1] = q_home + s * (q_start - q_home)
        s = quintic((t[i2:] - t2) / prof.return_s)[:, None]
        q[i2:] = q_circle_end + s * (q_home - q_circle_end)
        poses[:i1] = forward_batch(q[:i1], model)
        poses[i2:] = forward_batch(q[i2:], model)

    windows = {"transition": (0.0, t1), "circle": (t1, t2), "return": (t2, t_end)}
    return Trajectory(t=t, poses=poses, q=q, phase=phase, windows=windows, profile=prof)
