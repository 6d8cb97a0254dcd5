"""Paths: a file of named segments (``spec``), their time laws (``laws``), the one engine that
samples them into a reference and its joint path (``sample``), and the whole-path check run before
anything moves (``check``). Each segment is a phase of every report."""

from .check import check
from .sample import Trajectory, sample
from .spec import PathError, PathSpec, Pose, Segment, load_path, parse

__all__ = ["PathError", "PathSpec", "Pose", "Segment", "Trajectory", "check", "load_path", "parse", "sample"]
