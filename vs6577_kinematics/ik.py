"""Closed-form inverse kinematics for the OPW arm of model.py.

Derivation, in DH angles theta_i = q_i + offset_i (fk.py has the forward form):
  * wrist centre w = p - d6 z_tool. The arm moves in the vertical plane through
    the J1 axis, so theta1 = atan2(wy, wx) ("front") or that + pi ("back"),
    with signed radius rho = +-hypot(wx, wy).
  * In that plane, X = rho - a1 and Y = d1 - wz satisfy
        (X, Y) = a2 (c2, s2) + L (cos(t23 + phi), sin(t23 + phi)),
    L = hypot(a3, d4), phi = atan2(d4, a3). The law of cosines gives
    cos(theta3 + phi) = D = (X^2 + Y^2 - a2^2 - L^2) / (2 a2 L); the "+acos"
    root puts the elbow above the shoulder-wrist line (elbow up).
  * R36 = R03^T R = Rz(theta4) Ry(-theta5) Rz(theta6), so theta5 comes from its
    third column and theta4 from the same column; theta6 is then solved from
    the rest *given* theta4. Solving theta6 that way keeps the round trip exact
    near the wrist singularity, where theta4 alone is ill-conditioned.

Branch index b = 4 * shoulder + 2 * elbow + wrist with shoulder 0 = front,
elbow 0 = up, wrist 0 = theta5 >= 0 (non-flipped).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .ik_geometry import REACH_TOL, SHOULDER_EPS, TWO_PI, WRIST_EPS, Geometry, copies, geometry
from .model import VS6577, RobotModel
from .pose import ORTHO_TOL, PoseError, check_transform

BRANCH_NAMES = tuple(f"{s}/{e}/{w}" for s in ("front", "back") for e in ("up", "down") for w in ("noflip", "flip"))


_LAST_ROW = [0.0, 0.0, 0.0, 1.0]


def _len(r: Any) -> int | str:
    return len(r) if isinstance(r, list) else "a number"


def rows_checked(T: Any) -> list[list[float]]:
    """T as nested float lists, validated in pure Python (numpy checks cost ~20 us)."""
    try:
        if isinstance(T, np.ndarray):
            if T.dtype.kind not in "biuf":
                raise TypeError(f"array of {T.dtype}")
            rows: list[list[float]] = T.tolist()
        else:
            rows = [list(map(float, r)) for r in T]
        shaped = len(rows) == 4 and len(rows[0]) == len(rows[1]) == len(rows[2]) == len(rows[3]) == 4
    except (TypeError, ValueError) as exc:
        raise PoseError(f"T: expected a 4x4 transform of numbers ({exc})") from None
    if not shaped:
        raise PoseError(
            f"T: expected a 4x4 transform (shape (4, 4)), got {len(rows)} rows of {[_len(r) for r in rows]}"
        )
    (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz), last = rows
    # Column dot products, written out: this runs on every scalar IK call. Their squares' sum
    # bounds the largest (a sum that passes means every one does; else the exact check decides).
    e0 = r00 * r00 + r10 * r10 + r20 * r20 - 1.0
    e1 = r01 * r01 + r11 * r11 + r21 * r21 - 1.0
    e2 = r02 * r02 + r12 * r12 + r22 * r22 - 1.0
    e3 = r00 * r01 + r10 * r11 + r20 * r21
    e4 = r00 * r02 + r10 * r12 + r20 * r22
    e5 = r01 * r02 + r11 * r12 + r21 * r22
    err = e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3 + e4 * e4 + e5 * e5
    # NaN or Inf anywhere fails one of these (a NaN err is not <=; a huge but finite position
    # sums to Inf and gets the exact check, which lets it through)
    if not err <= ORTHO_TOL * ORTHO_TOL or last != _LAST_ROW or not math.isfinite(px + py + pz):
        check_transform(np.asarray(rows))  # raises with the precise reason
    # Orthonormal columns: det is +1 or -1; (c0 x c1) . c2 tells which.
    if (r10 * r21 - r20 * r11) * r02 + (r20 * r01 - r00 * r21) * r12 + (r00 * r11 - r10 * r01) * r22 < 0:
        raise PoseError("T: rotation has determinant -1 (a reflection, not a rotation)")
    return rows


def branches(T: Any, model: RobotModel = VS6577, hint: Sequence[float] | None = None) -> list[tuple[float, ...] | None]:
    """All 8 closed-form branches for one pose, principal values, no limit check.

    Each entry is a joint tuple (rad) or None where the branch cannot reach the
    pose. ``hint`` (a joint vector) fills the free angles at singularities:
    J1 when the wrist centre is on the J1 axis, J4 at q5 = 0 (with the change of
    q4 + q6 since the hint split evenly between J4 and J6 so a path through the
    singularity does not jump).
    """
    g = geometry(model)
    rows = rows_checked(T)
    if g.tool_inv is not None:
        rows = (np.array(rows) @ g.tool_inv).tolist()
    return branches_rows(rows, g, hint)


# long: the closed form in one piece, in the order of the module docstring's derivation
def branches_rows(
    rows: list[list[float]], g: Geometry, hint: Sequence[float] | None, prune: bool = False
) -> list[tuple[float, ...] | None]:
    """branches() on validated rows; ``prune`` leaves None where a joint kept within one turn
    is outside its limits (``inverse`` then skips the rest of that branch's trigonometry)."""
    if prune:
        lo1, lo2, lo3, _, lo5, _ = g.cut_lo
        hi1, hi2, hi3, _, hi5, _ = g.cut_hi
    else:
        lo1 = lo2 = lo3 = lo5 = -math.inf
        hi1 = hi2 = hi3 = hi5 = math.inf
    (r00, _, r02, px), (r10, _, r12, py), (r20, _, r22, pz) = rows[0], rows[1], rows[2]
    o0, o1, o2, o3, o4, o5 = g.off
    pi = math.pi
    wrap = math.remainder  # C builtin: x wrapped to [-pi, pi] with one call
    wx = px - g.d6 * r02
    wy = py - g.d6 * r12
    wz = pz - g.d6 * r22
    rxy = math.hypot(wx, wy)
    if rxy < SHOULDER_EPS:
        t1f = (hint[0] + o0) if hint is not None else o0
        c1f, s1f = math.cos(t1f), math.sin(t1f)
    else:
        t1f = math.atan2(wy, wx)
        c1f, s1f = wx / rxy, wy / rxy
    Y = g.d1 - wz
    a1, a2, L, phi, k_num, k_den = g.a1, g.a2, g.L, g.phi, g.k_num, g.k_den
    out: list[tuple[float, ...] | None] = [None] * 8
    for sh in (0, 1):
        if sh == 0:
            t1, c1, s1, X = t1f, c1f, s1f, rxy - a1
        else:
            t1, c1, s1, X = t1f + pi, -c1f, -s1f, -rxy - a1
        q1 = wrap(t1 - o0, TWO_PI)
        if not lo1 <= q1 <= hi1:
            continue
        D = (X * X + Y * Y - k_num) / k_den
        if D > 1.0:
            if D > 1.0 + REACH_TOL:
                continue
            D = 1.0
        elif D < -1.0:
            if D < -1.0 - REACH_TOL:
                continue
            D = -1.0
        # Only these dot products of R03's columns with R are needed.
        u0 = c1 * r00 + s1 * r10  # (c1, s1, 0) . R[:, 0]
        u2 = c1 * r02 + s1 * r12
        v0 = s1 * r00 - c1 * r10  # column 1 of R03 is (s1, -c1, 0)
        v2 = s1 * r02 - c1 * r12
        sq = math.sqrt(1.0 - D * D)
        atan_xy = math.atan2(Y, X)
        # theta3 + phi = +-atan2(sq, D) for elbow up / down, and the shoulder's angle to the
        # elbow is +-atan2(L sq, a2 + L D): atan2 is odd in y, so each pair costs one call
        el_ang = math.atan2(sq, D)
        sh_ang = math.atan2(L * sq, a2 + L * D)
        for el in (0, 1):
            if el == 0:
                t3, t2 = el_ang - phi, atan_xy - sh_ang
            else:
                t3, t2 = -el_ang - phi, atan_xy + sh_ang
            q2 = wrap(t2 - o1, TWO_PI)
            q3 = wrap(t3 - o2, TWO_PI)
            if not (lo2 <= q2 <= hi2 and lo3 <= q3 <= hi3):
                continue
            t23 = t2 + t3
            c23, s23 = math.cos(t23), math.sin(t23)
            # R36 = R03^T R
            m00 = c23 * u0 - s23 * r20
            m02 = c23 * u2 - s23 * r22
            m20 = -s23 * u0 - c23 * r20
            m22 = -s23 * u2 - c23 * r22
            s5 = math.hypot(m02, v2)
            if s5 < WRIST_EPS:
                # Only theta4 + theta6 (theta6 - theta4 at theta5 = pi) is defined.
                t5 = 0.0 if m22 > 0 else pi
                if hint is None:
                    t4 = o3
                elif t5 == 0.0:
                    sigma_prev = hint[3] + o3 + hint[5] + o5
                    t4 = hint[3] + o3 + 0.5 * wrap(math.atan2(v0, m00) - sigma_prev, TWO_PI)
                else:
                    t4 = hint[3] + o3
                c4, s4, c5 = math.cos(t4), math.sin(t4), (1.0 if t5 == 0.0 else -1.0)
                s5 = 0.0
            else:
                t5 = math.atan2(s5, m22)
                t4 = math.atan2(-v2, -m02)
                c4, s4, c5 = -m02 / s5, -v2 / s5, m22
            # The flipped wrist is (theta4 + pi, -theta5, theta6 + pi).
            q5 = wrap(t5 - o4, TWO_PI)
            q5f = -q5 if o4 == 0.0 else wrap(-t5 - o4, TWO_PI)  # remainder is odd: exactly -q5
            keep, keep_f = lo5 <= q5 <= hi5, lo5 <= q5f <= hi5
            if not (keep or keep_f):
                continue
            t6 = math.atan2(c4 * v0 - s4 * m00, c5 * (c4 * m00 + s4 * v0) + s5 * m20)
            b = sh * 4 + el * 2
            if keep:
                out[b] = (q1, q2, q3, wrap(t4 - o3, TWO_PI), q5, wrap(t6 - o5, TWO_PI))
            if keep_f:
                out[b + 1] = (q1, q2, q3, wrap(t4 + pi - o3, TWO_PI), q5f, wrap(t6 + pi - o5, TWO_PI))
    return out


# (1e-13 / |sin q5| > 1e-12)
WRIST_SPLIT_SIN = 0.1
# |sin q5| < WRIST_SPLIT_SIN for a principal q5, without the sine
WRIST_SPLIT_Q = math.asin(WRIST_SPLIT_SIN) + 1e-12
WRIST_SPLIT_QPI = math.pi - WRIST_SPLIT_Q


def _wrist_splits_at_limits(b: Sequence[float], model: RobotModel) -> list[tuple[float, ...]]:
    """Near q5 = 0 (or pi), the same pose with q4 or q6 moved onto a limit it just misses.

    There only q4 + q6 (q4 - q6 at pi) is well conditioned: q4 and q6 each come out with an
    error ~eps / |sin q5|, so a configuration at a J4 or J6 limit lands just outside it and
    would be lost. Moving one by d and the other by -d (+d at pi) moves the pose by only
    ~|sin q5| * d.
    """
    # how far outside a limit rounding can put q4 or q6 at this q5 (no cut-off in q5: the
    # recovered q5 itself carries rounding, so a fixed threshold loses configurations just past it)
    s5 = abs(math.sin(b[4]))
    if s5 >= WRIST_SPLIT_SIN:  # well conditioned: copies' own tolerance covers it
        return []
    tol = min(1e-13 / max(s5, 1e-300), 1e-3)
    sign = -1.0 if math.cos(b[4]) > 0 else 1.0
    out: list[tuple[float, ...]] = []
    for j, other in ((3, 5), (5, 3)):
        lo, hi = model.lower[j], model.upper[j]
        for k in (-2, -1, 0, 1, 2):  # a principal value's copies reach +-5 pi: past any wrist limit
            v = b[j] + k * TWO_PI
            d = hi - v if hi < v <= hi + tol else (lo - v if lo - tol <= v < lo else 0.0)
            if d:
                c = list(b)
                c[j], c[other] = v + d, b[other] + sign * d
                out.append(tuple(c))
    return out


def _coincide(a: Sequence[float], b: Sequence[float]) -> bool:
    """The same configuration mod 2 pi (elbow branches at the reach boundary, where sin(theta3 + phi) = 0)."""
    rem = math.remainder
    return all(abs(rem(x - y, TWO_PI)) < 1e-9 for x, y in zip(a, b))


def _expand(b: Sequence[float], g: Geometry, flat: list[float]) -> None:
    """Append every in-limit 2 pi copy of branch b (any joint limits), six floats each."""
    per_joint = []
    for v, lo, hi, nar in zip(b, g.lower, g.upper, g.narrow):
        c = [v] if nar and lo <= v <= hi else copies(v, lo, hi)
        if not c:
            return
        per_joint.append(c)
    for combo in itertools.product(*per_joint):
        flat.extend(combo)


def inverse(T: Any, model: RobotModel = VS6577) -> np.ndarray:
    """Every solution within limits for one 4x4 pose, as a (k, 6) array (rad).

    All shoulder/elbow/wrist branches and every +-2 pi copy of each joint that
    fits its limits; duplicates (coincident branches at a boundary) removed.
    k = 0 for an unreachable pose. At a singularity the free angle is set to 0
    (J1 on the axis, J4 at q5 = 0); ``solve_nearest`` picks it from the path.
    """
    g = geometry(model)
    rows = rows_checked(T)
    if g.tool_inv is not None:
        rows = (np.array(rows) @ g.tool_inv).tolist()
    bs = branches_rows(rows, g, None, prune=True)
    flat: list[float] = []  # solutions, six floats each: one conversion to an array at the end
    fast = g.fast is not None
    if g.fast is not None:
        l1, l2, l3, l4, l5, l6, h1, h2, h3, h4, h5, h6, lt4, ht4, lt6, ht6 = g.fast
    for i, b in enumerate(bs):
        if b is None:
            continue
        # Shoulder branches differ by pi in q1 and wrist branches by pi in q4, so only the
        # two elbow branches can be one configuration (at the reach boundary).
        if i & 2:
            p = bs[i - 2]
            if p is not None and abs(math.remainder(b[2] - p[2], TWO_PI)) < 1e-9 and _coincide(b, p):
                continue
        q1, q2, q3, q4, q5, q6 = b
        if fast and l1 <= q1 <= h1 and l2 <= q2 <= h2 and l3 <= q3 <= h3 and l5 <= q5 <= h5:
            # the usual shape: J1-J3 and J5 inside one turn; J4 and J6 hold every principal value
            # and maybe its copy a turn below or above (put onto a limit it is within rounding
            # of). copies for q4 and q6 written out, in ascending order: most of inverse's time
            c_lo, c_hi = q6 - TWO_PI, q6 + TWO_PI
            cs: tuple[float, ...]
            if c_lo >= lt6:
                c_lo = l6 if c_lo < l6 else c_lo
                cs = (c_lo, q6, h6 if c_hi > h6 else c_hi) if c_hi <= ht6 else (c_lo, q6)
            elif c_hi <= ht6:
                cs = (q6, h6 if c_hi > h6 else c_hi)
            else:
                cs = (q6,)
            a = q4 - TWO_PI
            if a >= lt4:
                a = l4 if a < l4 else a
                for c in cs:
                    flat += (q1, q2, q3, a, q5, c)
            for c in cs:
                flat += (q1, q2, q3, q4, q5, c)
            a = q4 + TWO_PI
            if a <= ht4:
                a = h4 if a > h4 else a
                for c in cs:
                    flat += (q1, q2, q3, a, q5, c)
        else:
            _expand(b, g, flat)
        # near q5 = 0 or pi, a copy of q4 or q6 that rounding put just past a limit, moved onto it: rare,
        # so its solutions are compared one by one with those found
        if -WRIST_SPLIT_Q < q5 < WRIST_SPLIT_Q or not -WRIST_SPLIT_QPI < q5 < WRIST_SPLIT_QPI:
            for split in _wrist_splits_at_limits(b, model):
                per_joint = [copies(split[j], g.lower[j], g.upper[j]) for j in range(6)]
                for combo in itertools.product(*per_joint):
                    if not any(
                        max(abs(x - y) for x, y in zip(combo, flat[j : j + 6])) < 1e-9 for j in range(0, len(flat), 6)
                    ):
                        flat += combo
    out = np.fromiter(flat, float, len(flat))  # a little faster than np.array for a flat list
    out.shape = (-1, 6)
    return out
