"""ISO 9283 path and pose characteristics from commanded and attained positions (metres).

The path figures cut the attained paths with planes normal to the commanded path (ISO 9283:1998,
8.2): at each calculation point c_i on the command, with tangent t_i, every attained path is cut
by the plane through c_i normal to t_i; the cuts of the n runs have a barycentre G_i.

- AT_p = max_i |G_i - c_i| (path position accuracy, 8.4.1);
- RT_p = max_i (mean_j l_ij + 3 S_l,i), l_ij = |x_ij - G_i|, S with n - 1 (path repeatability, 8.5.1);
- CR and CO at a corner (8.6): the smallest distance from the corner point to the attained path,
  and how far the path goes beyond the second side's line once past the corner;
- AV, RV, FV (8.7): the mean attained speed against the command, three standard deviations of
  the runs' mean speeds, and the largest spread of one run's speed, in % of the commanded speed;
- AP_p and RP_l (7.2.1, 7.2.2): of the attained positions of a pose reached n times.

Because the cuts are geometric, a lag changes none of the path figures: it is tracking error,
a separate figure. Where the standard's text was not at hand, docs/iso9283.md says what is inferred.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


class IsoError(ValueError):
    """Inputs the characteristics cannot be computed from."""


def tangents(command: np.ndarray) -> np.ndarray:
    """(N, 3) unit tangents of a sampled command path (central differences; one-sided at the ends)."""
    d = np.gradient(command, axis=0)
    n = np.linalg.norm(d, axis=1, keepdims=True)
    if np.any(n == 0.0):
        raise IsoError("the command path stands still at some calculation point: cut only where it moves")
    out: np.ndarray = d / n
    return out


def cut(attained: np.ndarray, point: np.ndarray, normal: np.ndarray) -> np.ndarray | None:
    """Where a polyline crosses the plane through ``point`` normal to ``normal``: the crossing nearest
    the point (linear between the two samples either side), or None when it never crosses."""
    s = (attained - point) @ normal
    k = np.flatnonzero((s[:-1] <= 0.0) & (s[1:] > 0.0) | (s[:-1] >= 0.0) & (s[1:] < 0.0))
    if k.size == 0:
        return None
    f = s[k] / (s[k] - s[k + 1])
    x = attained[k] + f[:, None] * (attained[k + 1] - attained[k])
    return x[int(np.argmin(np.linalg.norm(x - point, axis=1)))]


@dataclass(frozen=True)
class PathFigures:
    at_m: float  # AT_p
    rt_m: float  # RT_p
    at_at: np.ndarray  # (m,) |G_i - c_i|
    rt_at: np.ndarray  # (m,) l_i + 3 S_l,i
    points: int  # calculation points cut by every run


def path_figures(command: np.ndarray, attained: Sequence[np.ndarray], points: int = 200) -> PathFigures:
    """AT_p and RT_p of n attained paths against one command, at ``points`` calculation points spaced
    evenly along the command's length."""
    if len(attained) < 1:
        raise IsoError("no attained path")
    c = np.asarray(command, dtype=float)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])
    if arc[-1] <= 0.0:
        raise IsoError("the command path has no length")
    at_arc = np.linspace(0.0, arc[-1], points + 2)[1:-1]  # the ends are where a cut may miss the attained path
    idx = np.clip(np.searchsorted(arc, at_arc), 1, len(c) - 1)
    f = (at_arc - arc[idx - 1]) / np.maximum(arc[idx] - arc[idx - 1], 1e-300)
    cp = c[idx - 1] + f[:, None] * (c[idx] - c[idx - 1])
    tn = tangents(c)[idx]
    at, rt = [], []
    for i in range(points):
        x = [cut(np.asarray(a, dtype=float), cp[i], tn[i]) for a in attained]
        if any(v is None for v in x):
            continue
        X = np.array(x)
        G = X.mean(axis=0)
        at.append(float(np.linalg.norm(G - cp[i])))
        if len(attained) > 1:
            lij = np.linalg.norm(X - G, axis=1)
            rt.append(float(lij.mean() + 3.0 * lij.std(ddof=1)))
    if not at:
        raise IsoError("no calculation point cuts every attained path")
    rts = np.array(rt) if rt else np.zeros(len(at))
    return PathFigures(at_m=max(at), rt_m=float(rts.max()), at_at=np.array(at), rt_at=rts, points=len(at))


def corner_figures(
    corner: np.ndarray, first: np.ndarray, second: np.ndarray, attained: np.ndarray
) -> tuple[float, float]:
    """(CR, CO) of one attained path (in time order) at a corner between sides of directions
    ``first`` and ``second``: CR the smallest distance from the corner point to the path; CO the
    farthest the path goes beyond the second side's line, in the direction the first side was
    travelling, from its nearest approach to the corner on (0 when it never crosses that line)."""
    p = np.asarray(attained, dtype=float) - corner
    u = np.asarray(second, dtype=float) / np.linalg.norm(second)
    d = np.asarray(first, dtype=float) / np.linalg.norm(first)
    beyond = d - (d @ u) * u
    if np.linalg.norm(beyond) < 1e-9:
        raise IsoError("the two sides are parallel: no corner")
    beyond /= np.linalg.norm(beyond)
    dist = np.linalg.norm(p, axis=1)
    k = int(np.argmin(dist))
    after = p[k:]
    after = after[after @ u >= 0.0]
    co = max(0.0, float((after @ beyond).max())) if after.shape[0] else 0.0
    return float(dist[k]), co


def velocity_figures(commanded_mps: float, speeds: Sequence[np.ndarray]) -> tuple[float, float, float]:
    """(AV, RV, FV) in % of the commanded speed, from each run's attained speed samples along the
    constant-speed part of the path."""
    if commanded_mps <= 0.0:
        raise IsoError("the commanded speed must be positive")
    means = np.array([float(np.mean(s)) for s in speeds])
    av = 100.0 * (means.mean() - commanded_mps) / commanded_mps
    rv = 100.0 * 3.0 * float(means.std(ddof=1)) / commanded_mps if len(means) > 1 else 0.0
    fv = 100.0 * max(float(np.max(s) - np.min(s)) for s in speeds) / commanded_mps
    return float(av), rv, fv


def pose_figures(commanded: np.ndarray, attained: np.ndarray) -> tuple[float, float]:
    """(AP_p, RP_l) of the (n, 3) attained positions of one commanded position."""
    X = np.asarray(attained, dtype=float)
    G = X.mean(axis=0)
    ap = float(np.linalg.norm(G - np.asarray(commanded, dtype=float)))
    lj = np.linalg.norm(X - G, axis=1)
    rp = float(lj.mean() + 3.0 * lj.std(ddof=1)) if len(X) > 1 else 0.0
    return ap, rp
