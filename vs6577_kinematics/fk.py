"""Forward kinematics.

Two implementations on purpose: a closed form specialised to the OPW twist
pattern (fast, used everywhere), and a plain product of standard-DH matrices
(slow, obviously correct, used for joint frames, the Jacobian and to check the
closed form in tests).

Closed form, with theta_i = q_i + offset_i and c23 = cos(theta2 + theta3):
    R03 = [[c1 c23, s1, -c1 s23], [s1 c23, -c1, -s1 s23], [-s23, 0, -c23]]
    R36 = Rz(theta4) Ry(-theta5) Rz(theta6)
    wrist centre = (c1 (a1 + x), s1 (a1 + x), d1 - y) + d4 R03[:, 2]
    with x = a2 c2 + a3 c23, y = a2 s2 + a3 s23; flange = wrist + d6 R[:, 2].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .model import VS6577, DHRow, RobotModel
from .pose import as_joint_vector


def dh_matrix(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Standard DH: Rz(theta) Tz(d) Tx(a) Rx(alpha)."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_chain(
    q: Sequence[float] | np.ndarray, rows: Sequence[DHRow], tool: np.ndarray | None = None
) -> list[np.ndarray]:
    """Frames 0..6 (and the TCP if a tool is given) of a generic DH chain, in the base frame."""
    frames = [np.eye(4)]
    for qi, row in zip(q, rows):
        frames.append(frames[-1] @ dh_matrix(qi + row.offset, row.d, row.a, row.alpha))
    if tool is not None:
        frames.append(frames[-1] @ tool)
    return frames


def forward_dh(q: Sequence[float], model: RobotModel = VS6577) -> np.ndarray:
    """TCP pose by multiplying the six DH matrices (reference implementation)."""
    return dh_chain(q, model.dh, model.tool)[-1]


def forward_flat(q: Sequence[float], model: RobotModel) -> list[float]:
    o = model.offsets
    d1, a1, a2, a3, d4, d6 = model.d1, model.a1, model.a2, model.a3, model.d4, model.d6
    t1 = q[0] + o[0]
    t2 = q[1] + o[1]
    t23 = t2 + q[2] + o[2]
    t4 = q[3] + o[3]
    t5 = q[4] + o[4]
    t6 = q[5] + o[5]
    c1, s1 = math.cos(t1), math.sin(t1)
    c2, s2 = math.cos(t2), math.sin(t2)
    c23, s23 = math.cos(t23), math.sin(t23)
    c4, s4 = math.cos(t4), math.sin(t4)
    c5, s5 = math.cos(t5), math.sin(t5)
    c6, s6 = math.cos(t6), math.sin(t6)
    # R36 = Rz(t4) Ry(-t5) Rz(t6)
    c4c5 = c4 * c5
    s4c5 = s4 * c5
    b00 = c4c5 * c6 - s4 * s6
    b01 = -c4c5 * s6 - s4 * c6
    b02 = -c4 * s5
    b10 = s4c5 * c6 + c4 * s6
    b11 = -s4c5 * s6 + c4 * c6
    b12 = -s4 * s5
    b20 = s5 * c6
    b21 = -s5 * s6
    b22 = c5
    # R03 rows
    a00, a01, a02 = c1 * c23, s1, -c1 * s23
    a10, a11, a12 = s1 * c23, -c1, -s1 * s23
    a20, a22 = -s23, -c23
    r00 = a00 * b00 + a01 * b10 + a02 * b20
    r01 = a00 * b01 + a01 * b11 + a02 * b21
    r02 = a00 * b02 + a01 * b12 + a02 * b22
    r10 = a10 * b00 + a11 * b10 + a12 * b20
    r11 = a10 * b01 + a11 * b11 + a12 * b21
    r12 = a10 * b02 + a11 * b12 + a12 * b22
    r20 = a20 * b00 + a22 * b20
    r21 = a20 * b01 + a22 * b21
    r22 = a20 * b02 + a22 * b22
    rho = a1 + a2 * c2 + a3 * c23
    z = d1 - a2 * s2 - a3 * s23
    px = c1 * rho + d4 * a02 + d6 * r02
    py = s1 * rho + d4 * a12 + d6 * r12
    pz = z + d4 * a22 + d6 * r22
    return [r00, r01, r02, px, r10, r11, r12, py, r20, r21, r22, pz, 0.0, 0.0, 0.0, 1.0]


def forward(q: Any, model: RobotModel = VS6577) -> np.ndarray:
    """TCP pose in base_link: (6,) joint angles (rad) -> (4, 4); (N, 6) -> (N, 4, 4)."""
    if type(q) is np.ndarray and q.shape == (6,):
        ql = q.tolist()
    elif type(q) in (list, tuple) and len(q) == 6:
        ql = q
    else:
        qa = as_joint_vector(q)
        return forward_batch(qa, model) if qa.ndim == 2 else forward(qa, model)
    try:
        total = ql[0] + ql[1] + ql[2] + ql[3] + ql[4] + ql[5]
        finite = total - total == 0.0  # False for NaN and +-Inf anywhere
    except TypeError:
        finite = False
    if not finite:
        as_joint_vector(ql)  # raises with the detail
        ql = [float(v) for v in ql]
    T = np.array(forward_flat(ql, model)).reshape(4, 4)
    if model.has_tool:
        T = T @ model.tool
    return T


CHUNK = 4096  # joint vectors per block: keeps temporaries in cache


def forward_batch(q: Any, model: RobotModel = VS6577) -> np.ndarray:
    """Vectorised FK: (N, 6) -> (N, 4, 4)."""
    qa = as_joint_vector(q)
    if qa.ndim == 1:
        qa = qa[None, :]
    n = qa.shape[0]
    T = np.empty((n, 4, 4))
    off = np.asarray(model.offsets)
    for a in range(0, n, CHUNK):
        b = min(a + CHUNK, n)
        _fk_chunk(qa[a:b] + off, model, T[a:b])
    if model.has_tool:
        T = T @ model.tool
    return T


def _fk_chunk(th: np.ndarray, model: RobotModel, T: np.ndarray) -> None:
    t23 = th[:, 1] + th[:, 2]
    c = np.cos(th)
    s = np.sin(th)
    c1, s1, c2, s2 = c[:, 0], s[:, 0], c[:, 1], s[:, 1]
    c4, s4, c5, s5, c6, s6 = c[:, 3], s[:, 3], c[:, 4], s[:, 4], c[:, 5], s[:, 5]
    c23, s23 = np.cos(t23), np.sin(t23)
    c4c5 = c4 * c5
    s4c5 = s4 * c5
    b00 = c4c5 * c6 - s4 * s6
    b01 = -c4c5 * s6 - s4 * c6
    b02 = -c4 * s5
    b10 = s4c5 * c6 + c4 * s6
    b11 = c4 * c6 - s4c5 * s6
    b12 = -s4 * s5
    b20 = s5 * c6
    b21 = -s5 * s6
    a00, a02 = c1 * c23, -c1 * s23
    a10, a12 = s1 * c23, -s1 * s23
    # R = R03 R36, with R03[0,1] = s1, R03[1,1] = -c1, R03[2,1] = 0
    r02 = a00 * b02 + s1 * b12 + a02 * c5
    r12 = a10 * b02 - c1 * b12 + a12 * c5
    r22 = -s23 * b02 - c23 * c5
    T[:, 0, 0] = a00 * b00 + s1 * b10 + a02 * b20
    T[:, 0, 1] = a00 * b01 + s1 * b11 + a02 * b21
    T[:, 0, 2] = r02
    T[:, 1, 0] = a10 * b00 - c1 * b10 + a12 * b20
    T[:, 1, 1] = a10 * b01 - c1 * b11 + a12 * b21
    T[:, 1, 2] = r12
    T[:, 2, 0] = -s23 * b00 - c23 * b20
    T[:, 2, 1] = -s23 * b01 - c23 * b21
    T[:, 2, 2] = r22
    dh = model.dh
    rho = dh[0].a + dh[1].a * c2 + dh[2].a * c23
    d4, d6 = dh[3].d, dh[5].d
    T[:, 0, 3] = c1 * rho + d4 * a02 + d6 * r02
    T[:, 1, 3] = s1 * rho + d4 * a12 + d6 * r12
    T[:, 2, 3] = dh[0].d - dh[1].a * s2 - dh[2].a * s23 - d4 * c23 + d6 * r22
    T[:, 3, :3] = 0.0
    T[:, 3, 3] = 1.0


def wrist_centre(q: Any, model: RobotModel = VS6577) -> np.ndarray:
    """Intersection of the wrist axes (origin of frames 4 and 5) in base_link."""
    return dh_chain(as_joint_vector(q), model.dh)[4][:3, 3]
