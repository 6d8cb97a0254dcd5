"""Inverse kinematics of many poses at once: the closed form of ik.py on numpy arrays, block by
block, with the same branches, limits and singularity hints."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .ik_geometry import REACH_TOL, SHOULDER_EPS, TWO_PI, WRIST_EPS, Geometry, geometry
from .model import VS6577, RobotModel
from .pose import ORTHO_TOL, PoseError, check_transform

CHUNK = 4096  # poses per block: keeps the temporaries in cache (~2x faster than whole arrays)


def inverse_batch(T: Any, model: RobotModel = VS6577, hint: Any = None) -> np.ndarray:
    """Vectorised IK: (N, 4, 4) poses -> (N, 8, 6), NaN where a branch is invalid.

    Invalid means unreachable, or some joint has no 2 pi copy inside its
    limits. Of the copies, the principal value (-pi, pi] is kept when it fits,
    else the nearest one that does. ``hint`` ((N, 6) or (6,)) fills the free
    angles at singularities as in ``branches``. Input is validated like
    ``check_transform`` (finite, orthonormal, det +1, last row 0 0 0 1).
    """
    Ta = np.asarray(T, dtype=float)
    if Ta.ndim == 2:
        Ta = Ta[None]
    if Ta.ndim != 3 or Ta.shape[1:] != (4, 4):
        check_transform(Ta)  # raises with the shape
    g = geometry(model)
    if g.tool_inv is not None:
        Ta = Ta @ g.tool_inv
    n = Ta.shape[0]
    h = None if hint is None else np.broadcast_to(np.asarray(hint, dtype=float), (n, 6))
    out = np.empty((n, 8, 6))
    buf = np.empty((8, 6, min(n, CHUNK)))  # contiguous per joint; one transposing copy per block
    for a in range(0, n, CHUNK):
        b = min(a + CHUNK, n)
        blk = buf[:, :, : b - a]
        _ik_chunk(Ta[a:b], g, None if h is None else h[a:b], blk, a)
        out[a:b] = blk.transpose(2, 0, 1)
    return out


# long: the closed form of ik.branches_rows on arrays, step for step beside it
def _ik_chunk(Ta: np.ndarray, g: Geometry, h: np.ndarray | None, out: np.ndarray, first_index: int) -> None:
    """Solve one block into out, shaped (8 branches, 6 joints, block size)."""
    off = np.asarray(g.off)
    lower = np.asarray(g.lower)
    upper = np.asarray(g.upper)
    pi = math.pi
    r00, r01, r02, px = Ta[:, 0, 0], Ta[:, 0, 1], Ta[:, 0, 2], Ta[:, 0, 3]
    r10, r11, r12, py = Ta[:, 1, 0], Ta[:, 1, 1], Ta[:, 1, 2], Ta[:, 1, 3]
    r20, r21, r22, pz = Ta[:, 2, 0], Ta[:, 2, 1], Ta[:, 2, 2], Ta[:, 2, 3]
    _check_chunk(Ta, (r00, r10, r20), (r01, r11, r21), (r02, r12, r22), first_index)
    wx = px - g.d6 * r02
    wy = py - g.d6 * r12
    wz = pz - g.d6 * r22
    rxy = np.hypot(wx, wy)
    on_axis = rxy < SHOULDER_EPS
    t1f = np.arctan2(wy, wx)
    safe = np.where(on_axis, 1.0, rxy)
    c1f, s1f = wx / safe, wy / safe
    if np.any(on_axis):
        t_free = (h[:, 0] if h is not None else 0.0) + off[0] + np.zeros_like(rxy)
        t1f = np.where(on_axis, t_free, t1f)
        c1f = np.where(on_axis, np.cos(t_free), c1f)
        s1f = np.where(on_axis, np.sin(t_free), s1f)
    Y = g.d1 - wz
    Y2 = Y * Y
    for sh in (0, 1):
        if sh == 0:
            t1, c1, s1, X = t1f, c1f, s1f, rxy - g.a1
        else:
            t1, c1, s1, X = t1f + pi, -c1f, -s1f, -rxy - g.a1
        D = (X * X + Y2 - g.k_num) / g.k_den
        reach = np.abs(D) <= 1.0 + REACH_TOL
        D = np.clip(D, -1.0, 1.0)
        u0 = c1 * r00 + s1 * r10
        u2 = c1 * r02 + s1 * r12
        v0 = s1 * r00 - c1 * r10
        v2 = s1 * r02 - c1 * r12
        sq = np.sqrt(1.0 - D * D)
        atan_xy = np.arctan2(Y, X)
        q1 = _wrap_arr(t1 - off[0])
        LD = g.a2 + g.L * D
        for el in (0, 1):
            sp = sq if el == 0 else -sq
            t3 = np.arctan2(sp, D) - g.phi
            t2 = atan_xy - np.arctan2(g.L * sp, LD)
            t23 = t2 + t3
            c23, s23 = np.cos(t23), np.sin(t23)
            m00 = c23 * u0 - s23 * r20
            m02 = c23 * u2 - s23 * r22
            m20 = -s23 * u0 - c23 * r20
            m22 = -s23 * u2 - c23 * r22
            s5 = np.hypot(m02, v2)
            t5 = np.arctan2(s5, m22)
            t4 = np.arctan2(-v2, -m02)
            singular = s5 < WRIST_EPS
            s5safe = np.where(singular, 1.0, s5)
            c4, s4, c5 = -m02 / s5safe, -v2 / s5safe, m22
            if np.any(singular):
                base4 = (h[:, 3] if h is not None else 0.0) + off[3] + np.zeros_like(s5)
                if h is not None:
                    sigma_prev = h[:, 3] + off[3] + h[:, 5] + off[5]
                    split = base4 + 0.5 * _wrap_any(np.arctan2(v0, m00) - sigma_prev)
                    base4 = np.where(m22 > 0, split, base4)
                t5 = np.where(singular, np.where(m22 > 0, 0.0, pi), t5)
                t4 = np.where(singular, _wrap_any(base4), t4)
                c4 = np.where(singular, np.cos(t4), c4)
                s4 = np.where(singular, np.sin(t4), s4)
                c5 = np.where(singular, np.sign(m22), c5)
                s5 = np.where(singular, 0.0, s5)
            t6 = np.arctan2(c4 * v0 - s4 * m00, c5 * (c4 * m00 + s4 * v0) + s5 * m20)
            q2 = _wrap_arr(t2 - off[1])
            q3 = _wrap_arr(t3 - off[2])
            ok_arm = reach & (q1 >= lower[0]) & (q1 <= upper[0]) & (q2 >= lower[1]) & (q2 <= upper[1])
            ok_arm &= (q3 >= lower[2]) & (q3 <= upper[2])
            bi = sh * 4 + el * 2
            for wr in (0, 1):
                if wr == 0:
                    q4, q5, q6 = _wrap_arr(t4 - off[3]), _wrap_arr(t5 - off[4]), _wrap_arr(t6 - off[5])
                else:
                    q4, q5, q6 = _wrap_arr(t4 + pi - off[3]), _wrap_arr(-t5 - off[4]), _wrap_arr(t6 + pi - off[5])
                q4, ok4 = _into_limits(q4, lower[3], upper[3])
                q5, ok5 = _into_limits(q5, lower[4], upper[4])
                q6, ok6 = _into_limits(q6, lower[5], upper[5])
                dst = out[bi + wr]
                for j, qj in enumerate((q1, q2, q3, q4, q5, q6)):
                    dst[j] = qj
                dst[:, ~(ok_arm & ok4 & ok5 & ok6)] = np.nan


def _into_limits(q: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Move q by 2 pi where that brings it inside [lo, hi] (e.g. J6 +-360 deg); return q and the in-limits mask."""
    if lo < -pi_ or hi > pi_:
        q = np.where(q < lo, q + TWO_PI, np.where(q > hi, q - TWO_PI, q))
    return q, (q >= lo) & (q <= hi)


pi_ = math.pi


Column = tuple[np.ndarray, np.ndarray, np.ndarray]


def _check_chunk(Ta: np.ndarray, c0: Column, c1: Column, c2: Column, first_index: int) -> None:
    def dot(a: Column, b: Column) -> np.ndarray:
        d: np.ndarray = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
        return d

    with np.errstate(invalid="ignore", over="ignore"):  # Inf * 0 and the like: refused below, not warned
        err = np.maximum.reduce(
            [
                np.abs(dot(c0, c0) - 1.0),
                np.abs(dot(c1, c1) - 1.0),
                np.abs(dot(c2, c2) - 1.0),
                np.abs(dot(c0, c1)),
                np.abs(dot(c0, c2)),
                np.abs(dot(c1, c2)),
                np.abs(Ta[:, 3, 0]) + np.abs(Ta[:, 3, 1]) + np.abs(Ta[:, 3, 2]) + np.abs(Ta[:, 3, 3] - 1.0),
            ]
        )
        position = Ta[:, 0, 3] + Ta[:, 1, 3] + Ta[:, 2, 3]
    # NaN compares False, so test the negation to catch NaN/Inf as well.
    bad = ~(err <= ORTHO_TOL) | ~np.isfinite(position)
    if np.any(bad):
        i = int(np.argmax(bad))
        check_transform(Ta[i], name=f"T[{first_index + i}]")
    det = (
        (c0[1] * c1[2] - c0[2] * c1[1]) * c2[0]
        + (c0[2] * c1[0] - c0[0] * c1[2]) * c2[1]
        + (c0[0] * c1[1] - c0[1] * c1[0]) * c2[2]
    )
    if np.any(det < 0):
        i = int(np.argmax(det < 0))
        raise PoseError(f"T[{first_index + i}]: rotation has determinant -1 (a reflection, not a rotation)")


def _wrap_arr(x: np.ndarray) -> np.ndarray:
    """Wrap to (-pi, pi] for inputs within (-3 pi, 3 pi], the range the solver produces."""
    x = np.where(x > pi_, x - TWO_PI, x)
    return np.where(x <= -pi_, x + TWO_PI, x)


def _wrap_any(x: np.ndarray) -> np.ndarray:
    return pi_ - np.mod(pi_ - x, TWO_PI)
