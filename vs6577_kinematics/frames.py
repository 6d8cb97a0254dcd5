"""The arm's frame tree as the URDF has it, for TF: base_link -> link_1 ... link_6 -> flange -> tool0.

Each revolute joint i moves link_i relative to its parent by the joint's fixed origin (from the
DH table, urdf.joint_origins) followed by Rz(q_i); flange and tool0 hang on fixed joints. So the
product of the six moving transforms and the two static ones is exactly forward(q), which is
what a TF listener composing /tf and /tf_static gets.
"""

from __future__ import annotations

import numpy as np

from .model import VS6577, RobotModel
from .urdf import joint_origins

BASE = "base_link"
LINKS = tuple(f"link_{i}" for i in range(1, 7))
FLANGE = "flange"
TOOL = "tool0"
# (parent, child) of the six revolute joints, then of the two fixed ones
MOVING = tuple(zip((BASE, *LINKS[:-1]), LINKS, strict=True))
STATIC = ((LINKS[-1], FLANGE), (FLANGE, TOOL))


def moving_transforms(q: np.ndarray, model: RobotModel = VS6577) -> np.ndarray:
    """(N, 6, 4, 4): parent -> child of each revolute joint at the joint values q (N, 6) rad."""
    qa = np.asarray(q, dtype=float).reshape(-1, 6)
    origins = np.stack(joint_origins(model)[:6])  # (6, 4, 4)
    c, s = np.cos(qa), np.sin(qa)
    rz = np.zeros((qa.shape[0], 6, 4, 4))
    rz[..., 0, 0], rz[..., 0, 1], rz[..., 1, 0], rz[..., 1, 1] = c, -s, s, c
    rz[..., 2, 2] = rz[..., 3, 3] = 1.0
    out: np.ndarray = origins[None] @ rz
    return out


def static_transforms(model: RobotModel = VS6577) -> np.ndarray:
    """(2, 4, 4): link_6 -> flange and flange -> tool0."""
    return np.stack([joint_origins(model)[6], model.tool])
