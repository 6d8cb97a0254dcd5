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
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from .model import VS6577, RobotModel
from .pose import ORTHO_TOL, PoseError, check_transform

TWO_PI = 2.0 * math.pi
# |D| may exceed 1 by rounding for a pose exactly at the reach boundary
# (stretched or folded elbow); 1e-10 in D is ~4e-11 m of reach.
REACH_TOL = 1e-10
# Below this |sin(theta5)| the wrist is treated as singular: only theta4 +
# theta6 is defined and theta4 is taken from the hint (or 0).
WRIST_EPS = 1e-12
# Below this hypot(wx, wy) (m) the wrist centre is on the J1 axis: theta1 is free.
SHOULDER_EPS = 1e-12
# a joint value this close outside its limit is the limit (rounding), clamped onto it
COPY_TOL = 1e-12

BRANCH_NAMES = tuple(f"{s}/{e}/{w}" for s in ("front", "back") for e in ("up", "down") for w in ("noflip", "flip"))


@dataclass(frozen=True)
class _Geo:
    d1: float
    a1: float
    a2: float
    L: float
    phi: float
    d4: float
    d6: float
    k_num: float  # a2^2 + L^2
    k_den: float  # 2 a2 L
    off: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    tool_inv: np.ndarray | None
    narrow: tuple[bool, ...]  # joint range under a turn: a value inside it is its only copy
    # a principal value outside (cut_lo, cut_hi) has no in-limit copy: the range lies strictly
    # inside (-pi, pi) (padded by _copies' tolerance); +-inf where that does not hold
    cut_lo: tuple[float, ...]
    cut_hi: tuple[float, ...]
    # for inverse's fast path (the usual shape, _usual_wrist): l1..l6, h1..h6, J4's and J6's
    # limits padded by COPY_TOL; None for any other shape of limits
    fast: tuple[float, ...] | None


# the usual arm: J1-J3 and J5 within one turn, the wrist rolls J4 and J6 beyond it
_ONLY_J4_J6_WIDE = (True, True, True, False, True, False)


@lru_cache(maxsize=32)
def geometry(model: RobotModel) -> _Geo:
    L = math.hypot(model.a3, model.d4)
    tool_inv = np.linalg.inv(model.tool) if model.has_tool else None
    narrow = tuple(hi - lo < TWO_PI for lo, hi in zip(model.lower, model.upper))
    # the multiples of 2 pi a principal value of each joint may need to land inside its limits
    turns = tuple(
        tuple(
            k * TWO_PI
            for k in range(
                math.ceil((lo - COPY_TOL - math.pi) / TWO_PI), math.floor((hi + COPY_TOL + math.pi) / TWO_PI) + 1
            )
        )
        for lo, hi in zip(model.lower, model.upper)
    )
    lo, hi = model.lower, model.upper
    fast = (
        (*lo, *hi, lo[3] - COPY_TOL, hi[3] + COPY_TOL, lo[5] - COPY_TOL, hi[5] + COPY_TOL)
        if narrow == _ONLY_J4_J6_WIDE and all(_usual_wrist(lo[j], hi[j], turns[j]) for j in (3, 5))
        else None
    )
    return _Geo(
        d1=model.d1,
        a1=model.a1,
        a2=model.a2,
        L=L,
        phi=math.atan2(model.d4, model.a3),
        d4=model.d4,
        d6=model.d6,
        k_num=model.a2**2 + L**2,
        k_den=2.0 * model.a2 * L,
        off=model.offsets,
        lower=model.lower,
        upper=model.upper,
        tool_inv=tool_inv,
        narrow=narrow,
        cut_lo=tuple(
            lo - COPY_TOL if _inside_one_turn(lo, hi) else -math.inf for lo, hi in zip(model.lower, model.upper)
        ),
        cut_hi=tuple(
            hi + COPY_TOL if _inside_one_turn(lo, hi) else math.inf for lo, hi in zip(model.lower, model.upper)
        ),
        fast=fast,
    )


def _usual_wrist(lo: float, hi: float, turns: tuple[float, ...]) -> bool:
    """Every principal value is inside [lo, hi], and only its copies a turn below and above can be."""
    return lo <= -math.pi and math.pi <= hi and turns == (-TWO_PI, 0.0, TWO_PI)


def _inside_one_turn(lo: float, hi: float) -> bool:
    return -math.pi + 1e-9 < lo and hi < math.pi - 1e-9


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


def branches_rows(
    rows: list[list[float]], g: _Geo, hint: Sequence[float] | None, prune: bool = False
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


def _copies(value: float, lo: float, hi: float, tol: float = COPY_TOL) -> list[float]:
    """value + 2 pi k for every k that lands inside [lo, hi]."""
    k = math.ceil((lo - tol - value) / TWO_PI)
    k_hi = math.floor((hi + tol - value) / TWO_PI)
    out = []
    while k <= k_hi:  # a loop, not a comprehension: this runs several times per IK call
        x = value + k * TWO_PI
        out.append(lo if x < lo else hi if x > hi else x)
        k += 1
    return out


# below this |sin q5| rounding can put q4 or q6 past a limit by more than _copies' 1e-12 tolerance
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
    if s5 >= WRIST_SPLIT_SIN:  # well conditioned: _copies' own tolerance covers it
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


def _expand(b: Sequence[float], g: _Geo, flat: list[float]) -> None:
    """Append every in-limit 2 pi copy of branch b (any joint limits), six floats each."""
    per_joint = []
    for v, lo, hi, nar in zip(b, g.lower, g.upper, g.narrow):
        c = [v] if nar and lo <= v <= hi else _copies(v, lo, hi)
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
            # of). _copies for q4 and q6 written out, in ascending order: most of inverse's time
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
                per_joint = [_copies(split[j], g.lower[j], g.upper[j]) for j in range(6)]
                for combo in itertools.product(*per_joint):
                    if not any(
                        max(abs(x - y) for x, y in zip(combo, flat[j : j + 6])) < 1e-9 for j in range(0, len(flat), 6)
                    ):
                        flat += combo
    out = np.fromiter(flat, float, len(flat))  # a little faster than np.array for a flat list
    out.shape = (-1, 6)
    return out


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


def _ik_chunk(Ta: np.ndarray, g: _Geo, h: np.ndarray | None, out: np.ndarray, first_index: int) -> None:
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
