"""The whole path checked before anything starts: every sample within the joint limits, the joint
speeds and accelerations within the model's limits, no jump between samples (a change of IK
branch), and the Cartesian segments clear of the wrist singularity. The first sample that fails
is named with its segment and the reason. A step reference (the paper's) is checked for its
limits only: it jumps on purpose."""

from __future__ import annotations

import math

import numpy as np

from vs6577_kinematics.model import VS6577, RobotModel

from .sample import Trajectory
from .spec import CARTESIAN, PathError

JUMP_RAD = 0.2  # a joint step between two samples this large is a change of branch, not motion
WRIST_MARGIN = math.sin(math.radians(2.0))  # |sin q5| a Cartesian segment keeps (q5 = 0: J4 and J6 align)


def _fail(traj: Trajectory, i: int, why: str) -> PathError:
    k = int(traj.phase[min(i, len(traj) - 1)])
    seg = traj.phases[k]
    return PathError(
        f"path {traj.name!r}: segment {k + 1} ({seg!r}, {traj.kinds[k]}), sample {i} at t = {traj.t[i]:.3f} s: {why}"
    )


def _first(mask: np.ndarray) -> tuple[int, int] | None:
    """(sample, joint) of the first True in an (N, 6) mask."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    i = int(rows[0])
    return i, int(np.flatnonzero(mask[i])[0])


def check(traj: Trajectory, model: RobotModel = VS6577) -> None:
    """PathError at the first sample that breaks a limit; nothing when the path can run."""
    q, dt = traj.q, 1.0 / traj.rate_hz
    names = model.joint_names
    lo, hi = (np.asarray(x) for x in model.limits_array())
    hit = _first((q < lo - 1e-9) | (q > hi + 1e-9))
    if hit:
        i, j = hit
        raise _fail(
            traj,
            i,
            f"{names[j]} at {math.degrees(q[i, j]):.2f} deg is outside its limits "
            f"[{math.degrees(lo[j]):g}, {math.degrees(hi[j]):g}] deg",
        )
    cart = np.isin(traj.phase, [k for k, kind in enumerate(traj.kinds) if kind in CARTESIAN])
    wrist = np.abs(np.sin(q[:, 4] + model.offsets[4]))
    near = np.flatnonzero(cart & (wrist < WRIST_MARGIN))
    if near.size:
        i = int(near[0])
        raise _fail(
            traj,
            i,
            f"the wrist is {math.degrees(math.asin(min(1.0, wrist[i]))):.2f} deg from its singularity "
            f"(joint_5 = 0, J4 and J6 aligned); a Cartesian segment keeps "
            f"{math.degrees(math.asin(WRIST_MARGIN)):g} deg (move the path or turn the tool)",
        )
    if traj.step:  # a step reference jumps on purpose; the driver's set-point limiter slews the arm
        return
    dq = np.diff(q, axis=0)
    hit = _first(np.abs(dq) > JUMP_RAD)
    if hit:
        i, j = hit
        raise _fail(
            traj,
            i + 1,
            f"{names[j]} jumps {math.degrees(dq[i, j]):.1f} deg in one sample: the inverse kinematics changed "
            "branch (the pose passes a singularity or leaves the reachable branch)",
        )
    v = np.asarray(model.velocity)
    hit = _first(np.abs(dq) / dt > v * (1 + 1e-9))
    if hit:
        i, j = hit
        raise _fail(
            traj,
            i + 1,
            f"{names[j]} moves at {math.degrees(abs(dq[i, j]) / dt):.1f} deg/s, over its limit "
            f"{math.degrees(v[j]):g} deg/s (slow the segment: a longer duration_s or a lower speed)",
        )
    a = np.asarray(model.acceleration)
    ddq = np.diff(dq, axis=0) / (dt * dt)
    hit = _first(np.abs(ddq) > a * (1 + 1e-9))
    if hit:
        i, j = hit
        raise _fail(
            traj,
            i + 1,
            f"{names[j]} accelerates at {math.degrees(abs(ddq[i, j])):.0f} deg/s^2, over its limit "
            f"{math.degrees(a[j]):g} deg/s^2 (a lower accel, a longer duration_s, or a smoother law)",
        )
