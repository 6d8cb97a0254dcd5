"""Geometric Jacobian and singularity measures."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .fk import dh_chain
from .ik_geometry import geometry
from .model import VS6577, RobotModel
from .pose import as_joint_vector


def jacobian(q: Any, model: RobotModel = VS6577) -> np.ndarray:
    """6x6 geometric Jacobian at the TCP in base_link: rows (vx, vy, vz, wx, wy, wz)."""
    qa = as_joint_vector(q)
    frames = dh_chain(qa, model.dh, model.tool)
    p = frames[-1][:3, 3]
    J = np.empty((6, 6))
    for i in range(6):
        z = frames[i][:3, 2]
        o = frames[i][:3, 3]
        J[:3, i] = np.cross(z, p - o)
        J[3:, i] = z
    return J


def manipulability(q: Any, model: RobotModel = VS6577) -> float:
    """Yoshikawa's measure sqrt(det(J J^T)); 0 at a singularity."""
    J = jacobian(q, model)
    return float(math.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


@dataclass(frozen=True)
class Singularity:
    """How far a configuration is from each singular set (0 = on it)."""

    wrist: float  # |sin(theta5)|: J4 and J6 aligned
    elbow: float  # |sin(theta3 + phi)|: forearm stretched or folded (reach boundary)
    shoulder_m: float  # distance of the wrist centre from the J1 axis (m)
    manipulability: float

    def nearest(self, tol: float = 1e-3) -> list[str]:
        names = []
        if self.wrist < tol:
            names.append("wrist")
        if self.elbow < tol:
            names.append("elbow")
        if self.shoulder_m < tol:
            names.append("shoulder")
        return names


def singularity(q: Any, model: RobotModel = VS6577) -> Singularity:
    qa = as_joint_vector(q)
    th = qa + np.asarray(model.offsets)
    g = geometry(model)
    t23 = th[1] + th[2]
    rho = model.a1 + model.a2 * math.cos(th[1]) + model.a3 * math.cos(t23) - model.d4 * math.sin(t23)
    return Singularity(
        wrist=abs(math.sin(th[4])),
        elbow=abs(math.sin(th[2] + g.phi)),
        shoulder_m=abs(rho),
        manipulability=manipulability(qa, model),
    )
