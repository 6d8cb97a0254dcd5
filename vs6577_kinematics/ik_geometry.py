"""The arm's geometry as the closed-form IK reads it (OPW parameters, offsets, limits, tool),
the constants both IK forms share, and a joint angle's 2 pi copies inside its limits."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .model import RobotModel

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


@dataclass(frozen=True)
class Geometry:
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
    # inside (-pi, pi) (padded by copies' tolerance); +-inf where that does not hold
    cut_lo: tuple[float, ...]
    cut_hi: tuple[float, ...]
    # for inverse's fast path (the usual shape, _usual_wrist): l1..l6, h1..h6, J4's and J6's
    # limits padded by COPY_TOL; None for any other shape of limits
    fast: tuple[float, ...] | None


# the usual arm: J1-J3 and J5 within one turn, the wrist rolls J4 and J6 beyond it
_ONLY_J4_J6_WIDE = (True, True, True, False, True, False)


@lru_cache(maxsize=32)
def geometry(model: RobotModel) -> Geometry:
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
    return Geometry(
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


def copies(value: float, lo: float, hi: float, tol: float = COPY_TOL) -> list[float]:
    """value + 2 pi k for every k that lands inside [lo, hi]."""
    k = math.ceil((lo - tol - value) / TWO_PI)
    k_hi = math.floor((hi + tol - value) / TWO_PI)
    out = []
    while k <= k_hi:  # a loop, not a comprehension: this runs several times per IK call
        x = value + k * TWO_PI
        out.append(lo if x < lo else hi if x > hi else x)
        k += 1
    return out


# below this |sin q5| rounding can put q4 or q6 past a limit by more than copies' 1e-12 tolerance
