"""The reference a run follows: the paper's experiment (home -> circle start -> 5 cm circle ->
home) by its timing profiles, or any path file, through the one engine of ``paths``.

The point-to-point phases move in joint space with a quintic time law and their reference pose
is the FK of that joint path, so the reference is exactly trackable. ``step=True`` instead holds
the *target* as the reference for the whole phase, as the paper's reference did (its ~0.2 m
transition "errors").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from vs6577_kinematics.model import VS6577, RobotModel
from vs6577_kinematics.selection import NoSolutionError

from .paths.check import check
from .paths.laws import LAWS
from .paths.sample import Trajectory, sample
from .paths.spec import PathError, PathSpec, Pose, Segment, load_path

PHASES = ("transition", "circle", "return")
CIRCLE_LAWS = LAWS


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


def paper_path(prof: ExperimentProfile) -> PathSpec:
    """The experiment as a path: the file ``config/paths/paper.yaml`` holds the same, with the
    three named profiles' durations (a test holds the two equal)."""
    cx, cy, cz = prof.centre_xyz
    return PathSpec(
        name=prof.name,
        start=Pose(prof.home_xyz, prof.home_rpy),
        rate_hz=prof.rate_hz,
        segments=(
            Segment(
                PHASES[0],
                "move_pose",
                pose=Pose(prof.start_xyz, prof.start_rpy),
                law="quintic",
                duration_s=prof.transition_s,
            ),
            Segment(
                PHASES[1],
                "arc",
                centre=(cx, cy, cz),
                normal=(0.0, 0.0, 1.0),
                radius=prof.radius_m,
                angle=2.0 * math.pi,
                law=prof.circle_law,
                ramp=prof.ramp_fraction,
                duration_s=prof.circle_s,
            ),
            Segment(PHASES[2], "move_joint", joints="start", law="quintic", duration_s=prof.return_s),
        ),
    )


def generate(prof: ExperimentProfile | str = "short", model: RobotModel = VS6577) -> Trajectory:
    """Sample the experiment at ``prof.rate_hz``."""
    if isinstance(prof, str):
        prof = profile(prof)
    return sample(paper_path(prof), model, step=prof.step, name=prof.name)


def load(
    path: str | Path | None = None,
    profile_name: str | None = None,
    step: bool = False,
    model: RobotModel = VS6577,
    rate_hz: float | None = None,
    **overrides: Any,
) -> Trajectory:
    """The reference a run follows, checked whole: the path file's (with its named profile's
    durations, else its own), or without a file the paper's experiment by profile (default short),
    with ``overrides`` of its fields. ``rate_hz``: the sampling rate, if not the path's own.
    PathError or ProfileError says what is wrong; nothing has started."""
    if path is None:
        rate = {} if rate_hz is None else {"rate_hz": rate_hz}
        traj = generate(profile(profile_name or "short", step=step, **rate, **overrides), model)
    else:
        if overrides:
            raise PathError(f"{sorted(overrides)} set the paper's experiment; a path file holds its own values")
        spec = load_path(path)
        if profile_name:
            spec = spec.with_profile(profile_name)
        if rate_hz is not None:
            spec = replace(spec, rate_hz=rate_hz)
        try:
            traj = sample(spec, model, step=step, name=spec.name + (f" ({profile_name})" if profile_name else ""))
        except NoSolutionError as exc:
            raise PathError(f"{path}: {exc}") from None
    check(traj, model)
    return traj
