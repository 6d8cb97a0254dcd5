"""Pose helpers and input validation.

Conventions (REP-103): rpy is roll about x, pitch about y, yaw about z, applied
as R = Rz(yaw) Ry(pitch) Rx(roll); quaternions are (x, y, z, w) as in
geometry_msgs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

ORTHO_TOL = 1e-6


class PoseError(ValueError):
    """A pose or joint vector that cannot be used: says what was wrong."""


def as_joint_vector(q: Any, name: str = "q") -> np.ndarray:
    """Return q as a float (6,) array or (N, 6) batch, refusing NaN/Inf and bad shapes."""
    arr = np.asarray(q, dtype=float)
    if arr.ndim not in (1, 2) or arr.shape[-1] != 6:
        raise PoseError(f"{name}: expected 6 joint angles (shape (6,) or (N, 6)), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise PoseError(
            f"{name}: joint values must be finite (rad); found {arr[tuple(bad)]} at index {tuple(int(i) for i in bad)}"
        )
    return arr


def check_transform(T: Any, name: str = "T", tol: float = ORTHO_TOL) -> np.ndarray:
    """Validate a (4, 4) or (N, 4, 4) homogeneous transform.

    The rotation must be orthonormal with det +1 within ``tol`` and the last
    row must be (0, 0, 0, 1); NaN/Inf anywhere is refused.
    """
    arr = np.asarray(T, dtype=float)
    if arr.ndim not in (2, 3) or arr.shape[-2:] != (4, 4):
        raise PoseError(f"{name}: expected a 4x4 transform (shape (4, 4) or (N, 4, 4)), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise PoseError(f"{name}: transform contains NaN or Inf")
    batch = arr.reshape(-1, 4, 4)
    if np.abs(batch[:, 3, :] - (0.0, 0.0, 0.0, 1.0)).max() > tol:
        raise PoseError(f"{name}: last row must be (0, 0, 0, 1)")
    rot = batch[:, :3, :3]
    err = np.abs(np.einsum("nij,nkj->nik", rot, rot) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(rot)
    worst = int(np.argmax(err))
    if err[worst] > tol:
        where = "" if arr.ndim == 2 else f" (pose {worst})"
        raise PoseError(f"{name}: rotation is not orthonormal{where}: |R R^T - I| = {err[worst]:.3g} > {tol:g}")
    if np.any(det < 0):
        raise PoseError(f"{name}: rotation has determinant -1 (a reflection, not a rotation)")
    return arr


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(rpy: Sequence[float]) -> np.ndarray:
    roll, pitch, yaw = (float(v) for v in rpy)
    R: np.ndarray = rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)
    return R


def matrix_to_rpy(R: Any) -> np.ndarray:
    """Inverse of rpy_to_matrix; at pitch = +-90 deg roll is set to 0 and yaw carries the rotation."""
    R = np.asarray(R, dtype=float)[:3, :3]
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-12:
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    else:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def quaternion_to_matrix(quat: Sequence[float], tol: float = 1e-6) -> np.ndarray:
    """(x, y, z, w) unit quaternion -> 3x3 rotation. A norm off 1 by more than tol is refused."""
    x, y, z, w = (float(v) for v in quat)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n):
        raise PoseError("quaternion contains NaN or Inf")
    if abs(n - 1.0) > tol:
        raise PoseError(f"quaternion must have unit norm (|q| = 1 +- {tol:g}), got |q| = {n:.6g}")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quaternions_to_matrices(quats: Any) -> np.ndarray:
    """(N, 4) quaternions (x, y, z, w), normalised here -> (N, 3, 3) rotations: vectorised, the
    inverse of ``matrix_to_quaternion``; ``quaternion_to_matrix`` checks one and stays scalar."""
    q = np.asarray(quats, dtype=float)
    x, y, z, w = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    out: np.ndarray = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=1,
    )
    return out


def matrix_to_quaternion(R: Any) -> np.ndarray:
    """3x3 rotation (or (N, 3, 3) / (N, 4, 4)) -> (x, y, z, w), w >= 0. Vectorised, branch-stable."""
    M = np.asarray(R, dtype=float)
    single = M.ndim == 2
    M = M.reshape(-1, M.shape[-2], M.shape[-1])[:, :3, :3]
    m00, m01, m02 = M[:, 0, 0], M[:, 0, 1], M[:, 0, 2]
    m10, m11, m12 = M[:, 1, 0], M[:, 1, 1], M[:, 1, 2]
    m20, m21, m22 = M[:, 2, 0], M[:, 2, 1], M[:, 2, 2]
    # Each of the four candidate formulas is well conditioned when its
    # diagonal term is the largest; pick per row to avoid dividing by ~0.
    cands = np.stack([1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22, 1 + m00 + m11 + m22], axis=1)
    k = np.argmax(cands, axis=1)
    s = 0.5 / np.sqrt(np.maximum(cands[np.arange(len(k)), k], 1e-300))
    qx = np.stack([0.25 / s, (m01 + m10) * s, (m02 + m20) * s, (m21 - m12) * s], axis=1)
    qy = np.stack([(m01 + m10) * s, 0.25 / s, (m12 + m21) * s, (m02 - m20) * s], axis=1)
    qz = np.stack([(m02 + m20) * s, (m12 + m21) * s, 0.25 / s, (m10 - m01) * s], axis=1)
    qw = np.stack([(m21 - m12) * s, (m02 - m20) * s, (m10 - m01) * s, 0.25 / s], axis=1)
    table = np.stack([qx, qy, qz, qw], axis=1)  # (N, 4 cases, 4 comps)
    q = table[np.arange(len(k)), k]
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    out: np.ndarray = q[0] if single else q
    return out


def pose_matrix(
    position: Sequence[float],
    rpy: Sequence[float] | None = None,
    quaternion: Sequence[float] | None = None,
) -> np.ndarray:
    """Build a 4x4 transform from a position and either rpy (rad) or a quaternion (x, y, z, w)."""
    if rpy is not None and quaternion is not None:
        raise PoseError("give either rpy or quaternion, not both")
    T = np.eye(4)
    pos = np.asarray(position, dtype=float)
    if pos.shape != (3,) or not np.all(np.isfinite(pos)):
        raise PoseError(f"position must be 3 finite values (m), got {position!r}")
    T[:3, 3] = pos
    if rpy is not None:
        T[:3, :3] = rpy_to_matrix(rpy)
    elif quaternion is not None:
        T[:3, :3] = quaternion_to_matrix(quaternion)
    return T


def rotation_angle(Ra: Any, Rb: Any) -> np.ndarray:
    """Angle (rad) of the rotation between Ra and Rb; works on (3,3) or (N,3,3)/(N,4,4)."""
    A = np.asarray(Ra, dtype=float)[..., :3, :3]
    B = np.asarray(Rb, dtype=float)[..., :3, :3]
    tr = np.einsum("...ij,...ij->...", A, B)
    # arccos loses precision near 0; use the atan2 form on the skew part.
    D = np.swapaxes(A, -1, -2) @ B
    v = np.stack([D[..., 2, 1] - D[..., 1, 2], D[..., 0, 2] - D[..., 2, 0], D[..., 1, 0] - D[..., 0, 1]], axis=-1)
    angle: np.ndarray = np.arctan2(np.linalg.norm(v, axis=-1), tr - 1.0)
    return angle


def quaternion_of_flat(m: Sequence[float]) -> tuple[float, float, float, float]:
    """(x, y, z, w), w >= 0, of a row-major rotation given as a flat 4x4 or 3x3 list; pure Python.

    The nodes call this once per message, where numpy's per-call overhead
    (~100 us for one matrix) would cost more than the arithmetic.
    """
    if len(m) == 16:
        m00, m01, m02, m10, m11, m12, m20, m21, m22 = m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]
    else:
        m00, m01, m02, m10, m11, m12, m20, m21, m22 = m[:9]
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 0.5 / math.sqrt(tr + 1.0)
        q = ((m21 - m12) * s, (m02 - m20) * s, (m10 - m01) * s, 0.25 / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)
    return q if q[3] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def rows_of_pose(position: Sequence[float], quat: Sequence[float]) -> list[list[float]]:
    """4x4 transform as nested lists from a position and a *unit* quaternion (x, y, z, w); pure Python."""
    x, y, z, w = quat
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w), float(position[0])],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w), float(position[1])],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y), float(position[2])],
        [0.0, 0.0, 0.0, 1.0],
    ]
