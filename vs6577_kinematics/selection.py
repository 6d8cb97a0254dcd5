"""Choosing one IK solution: nearest to the previous configuration, and whole paths."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .ik import branches_rows, rows_checked
from .ik_batch import inverse_batch
from .ik_geometry import TWO_PI, geometry
from .model import VS6577, RobotModel
from .pose import PoseError, as_joint_vector, check_transform

LIMIT_TOL = 1e-12


class NoSolutionError(ValueError):
    """No IK solution exists (unreachable, or every branch outside the joint limits)."""


def _nearest_copy(v: float, ref: float, lo: float, hi: float) -> float | None:
    """The copy v + 2 pi k closest to ref that lies inside [lo, hi], or None."""
    x = v + round((ref - v) / TWO_PI) * TWO_PI
    if lo - LIMIT_TOL <= x <= hi + LIMIT_TOL:
        return min(max(x, lo), hi)
    best = None
    for y in (x - TWO_PI, x + TWO_PI):
        if lo - LIMIT_TOL <= y <= hi + LIMIT_TOL and (best is None or abs(y - ref) < abs(best - ref)):
            best = min(max(y, lo), hi)
    return best


# long: solve, choose the nearest, check the step: one pass that reads top to bottom
def solve_nearest(
    T: Any,
    q_prev: Sequence[float] | np.ndarray | None = None,
    weights: Sequence[float] | None = None,
    model: RobotModel = VS6577,
) -> np.ndarray:
    """The IK solution for pose T nearest to q_prev (rad), within limits.

    Distance is sum w_j (q_j - q_prev_j)^2 over the 2 pi copy of each joint
    nearest to q_prev (so J4/J6 never unwind needlessly). At q5 = 0 the change
    in q4 + q6 is split evenly between J4 and J6. Without q_prev, elbow up and
    the front shoulder are preferred, then the solution nearest the model's home.
    Raises NoSolutionError saying why when there is none.
    """
    g = geometry(model)
    rows = rows_checked(T)
    if g.tool_inv is not None:
        rows = (np.array(rows) @ g.tool_inv).tolist()
    if q_prev is not None:
        ref = q_prev.tolist() if type(q_prev) is np.ndarray else list(q_prev)
        try:
            total = ref[0] + ref[1] + ref[2] + ref[3] + ref[4] + ref[5]
            ok = len(ref) == 6 and total - total == 0.0  # False for NaN/Inf anywhere
        except (TypeError, IndexError):
            ok = False
        if not ok:
            ref = as_joint_vector(ref, "q_prev").tolist()  # raises with the reason
        hint: list[float] | None = ref
    else:
        ref = list(model.home)
        hint = None
    w = (1.0,) * 6 if weights is None else tuple(float(x) for x in weights)
    lower, upper = g.lower, g.upper
    pi = math.pi
    blocked: list[tuple[int, float]] = []

    def fit3(b: tuple[float, ...], j: int) -> tuple[float, float, float, float] | None:
        """Joints j..j+2 of branch b moved to their nearest in-limit copies, plus their cost."""
        x, y, z = b[j], b[j + 1], b[j + 2]
        dx, dy, dz = x - ref[j], y - ref[j + 1], z - ref[j + 2]
        # Common case first: each already the nearest copy and inside its limits.
        if not (-pi <= dx <= pi and lower[j] <= x <= upper[j]):
            fx = _fit_slow(x, j)
            if fx is None:
                return None
            x, dx = fx, fx - ref[j]
        if not (-pi <= dy <= pi and lower[j + 1] <= y <= upper[j + 1]):
            fy = _fit_slow(y, j + 1)
            if fy is None:
                return None
            y, dy = fy, fy - ref[j + 1]
        if not (-pi <= dz <= pi and lower[j + 2] <= z <= upper[j + 2]):
            fz = _fit_slow(z, j + 2)
            if fz is None:
                return None
            z, dz = fz, fz - ref[j + 2]
        return x, y, z, w[j] * dx * dx + w[j + 1] * dy * dy + w[j + 2] * dz * dz

    def _fit_slow(x: float, k: int) -> float | None:
        lo, hi = lower[k], upper[k]
        if hi - lo < TWO_PI:
            # A range narrower than a turn holds at most one copy: the one above lo.
            y = lo + (x - lo) % TWO_PI
            if y <= hi + LIMIT_TOL:
                return min(y, hi)
            if x - hi <= LIMIT_TOL and lo - x <= LIMIT_TOL:  # on the bound within tolerance
                return min(max(x, lo), hi)
            blocked.append((k, x))
            return None
        near = _nearest_copy(x, ref[k], lower[k], upper[k])
        if near is None:
            blocked.append((k, x))  # formatted only if no branch fits
        return near

    best: tuple[float, ...] | None = None
    best_cost = math.inf
    best_key: tuple[float, ...] = (math.inf,)
    reachable = False
    sols = branches_rows(rows, g, hint)
    # Branches come in wrist pairs that share J1-J3: score the arm once per pair.
    for pair in range(4):
        b = sols[2 * pair]
        if b is None:
            continue
        reachable = True
        arm = fit3(b, 0)
        if arm is None:
            continue
        for bw in (b, sols[2 * pair + 1]):
            assert bw is not None
            wrist = fit3(bw, 3)
            if wrist is None:
                continue
            cost = arm[3] + wrist[3]
            if q_prev is not None:
                if cost < best_cost:
                    best_cost, best = cost, (arm[0], arm[1], arm[2], wrist[0], wrist[1], wrist[2])
                continue
            key = (float(pair & 1), float(pair >> 1), cost)  # elbow up, then front shoulder, then near home
            if key < best_key:
                best_key, best = key, (arm[0], arm[1], arm[2], wrist[0], wrist[1], wrist[2])
    if best is None:
        if not reachable:
            raise NoSolutionError("pose is out of reach: no arm configuration puts the wrist centre there")
        why = sorted(
            {
                f"joint {k + 1} = {math.degrees(x):.2f} deg outside [{math.degrees(lower[k]):.0f}, "
                f"{math.degrees(upper[k]):.0f}]"
                for k, x in blocked
            }
        )
        raise NoSolutionError("pose is reachable only outside the joint limits: " + "; ".join(why))
    return np.array(best)


def solve_path(
    T: Any,
    q_start: Sequence[float] | np.ndarray | None = None,
    weights: Sequence[float] | None = None,
    model: RobotModel = VS6577,
    max_step: float = 0.05,
) -> np.ndarray:
    """Joint path for a pose sequence (N, 4, 4): the result of chaining solve_nearest.

    Fast path: away from singularities the nearest branch never changes
    between close samples, so one branch of inverse_batch, 2 pi-unwrapped,
    *is* the chained answer. It is used only when every sample is clear of the
    singular sets and every joint step is below ``max_step`` (rad); otherwise
    the samples are solved one by one, which is exact but slower.
    """
    Ta = np.asarray(T, dtype=float)
    if Ta.ndim == 2:
        Ta = Ta[None]
    if Ta.ndim != 3 or Ta.shape[1:] != (4, 4) or Ta.shape[0] == 0:
        check_transform(Ta)  # raises with the shape; inverse_batch validates the values
        raise PoseError(f"T: expected a non-empty (N, 4, 4) pose sequence, got shape {Ta.shape}")
    first = solve_nearest(Ta[0], q_start, weights, model)
    fast = _path_by_branch(Ta, first, model, max_step)
    if fast is not None:
        return fast
    out = np.empty((Ta.shape[0], 6))
    q = first
    out[0] = q
    for i in range(1, Ta.shape[0]):
        q = solve_nearest(Ta[i], q, weights, model)
        out[i] = q
    return out


def _path_by_branch(Ta: np.ndarray, first: np.ndarray, model: RobotModel, max_step: float) -> np.ndarray | None:
    sols = inverse_batch(Ta, model)
    d0 = np.abs(np.mod(sols[0] - first + math.pi, TWO_PI) - math.pi).max(axis=1)
    if np.all(np.isnan(d0)):
        return None
    b = int(np.nanargmin(d0))
    if d0[b] > 1e-6:
        return None
    path = sols[:, b]
    if np.any(np.isnan(path)):
        return None
    steps = np.diff(path, axis=0)
    wrapped = np.abs(steps) > math.pi
    if np.any(wrapped):  # a principal value crossed +-pi: undo the 2 pi jumps
        path = path[0] + np.concatenate(
            [np.zeros((1, 6)), np.cumsum(steps - TWO_PI * np.round(steps / TWO_PI), axis=0)]
        )
    path += np.round((first - path[0]) / TWO_PI) * TWO_PI
    lower, upper = model.limits_array()
    if np.any(path < lower - LIMIT_TOL) or np.any(path > upper + LIMIT_TOL):
        return None
    if path.shape[0] > 1 and np.abs(np.diff(path, axis=0)).max() > max_step:
        return None
    if not _clear_of_singularities(path, model):
        return None
    clipped: np.ndarray = np.clip(path, lower, upper)
    return clipped


def _clear_of_singularities(q: np.ndarray, model: RobotModel, margin: float = 1e-3) -> bool:
    """True when no sample is within ``margin`` of the wrist, shoulder or elbow singular sets."""
    g = geometry(model)
    off = np.asarray(model.offsets)
    th = q + off
    if np.any(np.abs(np.sin(th[:, 4])) < margin):
        return False
    if np.any(np.abs(np.sin(th[:, 2] + g.phi)) < margin):
        return False
    # Radius of the wrist centre from the J1 axis, from the planar arm geometry.
    t23 = th[:, 1] + th[:, 2]
    rho = model.a1 + model.a2 * np.cos(th[:, 1]) + model.a3 * np.cos(t23) - model.d4 * np.sin(t23)
    return bool(np.all(np.abs(rho) >= margin))
