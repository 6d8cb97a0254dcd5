"""Tracking metrics: reference vs output by header stamp, per phase (the paper's Table 2 and more).

Error convention: e = output - reference, in base_link, metres. The reference
is interpolated linearly at the output's stamps; output samples outside the
reference's time span are not used (no extrapolation).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

AXES = ("x", "y", "z", "3d")


class MetricsError(ValueError):
    """Inputs the metrics cannot be computed from (no overlap, empty phase ...)."""


@dataclass(frozen=True)
class Track:
    """A stamped series: t in ns (N,), values (N, k). Sorted by stamp, duplicates dropped."""

    t: np.ndarray
    v: np.ndarray

    @classmethod
    def of(cls, t: Any, v: Any) -> Track:
        ta = np.asarray(t, dtype=np.int64)
        va = np.asarray(v, dtype=float)
        if va.ndim == 1:
            va = va[:, None]
        if ta.shape[0] != va.shape[0]:
            raise MetricsError(f"{ta.shape[0]} stamps but {va.shape[0]} values")
        order = np.argsort(ta, kind="stable")
        ta, va = ta[order], va[order]
        if ta.size > 1:
            keep = np.concatenate([[True], np.diff(ta) > 0])
            ta, va = ta[keep], va[keep]
        return cls(ta, va)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def between(self, lo_ns: int, hi_ns: int) -> Track:
        """The samples stamped in [lo_ns, hi_ns]."""
        a, b = int(np.searchsorted(self.t, lo_ns, "left")), int(np.searchsorted(self.t, hi_ns, "right"))
        return Track(self.t[a:b], self.v[a:b])


def interpolate(
    ref: Track, t: np.ndarray, shift_ns: float = 0.0, cols: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Reference values (the first ``cols`` columns) at stamps t - shift (linear), and the mask of
    stamps inside its span."""
    # Subtract in int64 first: epoch stamps (~1.8e18 ns) as float64 are only good to 256 ns.
    rt = (ref.t - ref.t[0]).astype(float)
    tq = (np.asarray(t, dtype=np.int64) - ref.t[0]).astype(float) - shift_ns
    inside = (tq >= rt[0]) & (tq <= rt[-1])
    ncol = ref.v.shape[1] if cols is None else min(cols, ref.v.shape[1])
    out = np.empty((t.shape[0], ncol))
    for k in range(ncol):
        out[:, k] = np.interp(tq, rt, ref.v[:, k])
    return out, inside


def axis_stats(e: np.ndarray) -> dict[str, Any]:
    """n, RMSE, max |e|, mean, p95 of |e| per axis and in 3-D for errors e (M, 3)."""
    n = int(e.shape[0])
    if n == 0:
        raise MetricsError("no samples")
    norm = np.linalg.norm(e, axis=1)
    cols = [e[:, 0], e[:, 1], e[:, 2]]
    rmse = [float(np.sqrt(np.mean(c * c))) for c in cols] + [float(np.sqrt(np.mean(norm * norm)))]
    mx = [float(np.max(np.abs(c))) for c in cols] + [float(norm.max())]
    mean = [float(np.mean(c)) for c in cols] + [float(norm.mean())]
    p95 = [float(np.percentile(np.abs(c), 95)) for c in cols] + [float(np.percentile(norm, 95))]
    return {
        "n": n,
        "rmse_m": dict(zip(AXES, rmse)),
        "max_abs_m": dict(zip(AXES, mx)),
        "mean_m": dict(zip(AXES, mean)),
        "p95_m": dict(zip(AXES, p95)),
    }


def empty_stats() -> dict[str, Any]:
    """The figures of a phase without samples (an interrupted or partial run): n = 0, metrics null."""
    none = dict.fromkeys(AXES)
    return {"n": 0, "rmse_m": dict(none), "max_abs_m": dict(none), "mean_m": dict(none), "p95_m": dict(none)}


# The lag search spans +-MAX_LAG_S; an estimate this close to either end found no minimum inside.
MAX_LAG_S = 1.0
# a phase whose reference moves less than this (m) has no motion to time a lag against
LAG_MIN_MOTION_M = 1e-6
LAG_EDGE_S = 0.011


def lag_at_limit(lag_s: float | None, max_lag_s: float = MAX_LAG_S) -> bool:
    return lag_s is not None and abs(lag_s) >= max_lag_s - LAG_EDGE_S


def estimate_lag(ref: Track, out: Track, max_lag_s: float = MAX_LAG_S) -> tuple[float, float]:
    """The delay L (s) for which out(t) best matches ref(t - L): (L, 3-D RMSE there).

    A coarse 10 ms grid on a subsample, golden-section refinement on a finer
    subsample (the cost is smooth in the shift), and the RMSE at the result on all samples.
    """

    # Stamps relative to the reference start, as float64, computed once for every trial shift.
    rt = (ref.t - ref.t[0]).astype(float)
    ot = (out.t - ref.t[0]).astype(float)
    rv = [np.ascontiguousarray(ref.v[:, k]) for k in range(3)]
    ov = out.v[:, :3]

    def cost(lag_s: float, stride: int = 1) -> float:
        tq = ot[::stride] - lag_s * 1e9
        inside = (tq >= rt[0]) & (tq <= rt[-1])
        if inside.sum() < 2:
            return math.inf
        tq = tq[inside]
        o = ov[::stride][inside]
        total = 0.0
        for k in range(3):
            d = o[:, k] - np.interp(tq, rt, rv[k])
            total += float(np.dot(d, d))
        return math.sqrt(total / tq.shape[0])

    stride = max(1, len(out) // 2000)
    fine = max(1, len(out) // 20000)
    grid = np.arange(-max_lag_s, max_lag_s + 1e-12, 0.01)
    costs = [cost(float(g), stride) for g in grid]
    i = int(np.argmin(costs))
    a, b = float(grid[max(i - 1, 0)]), float(grid[min(i + 1, len(grid) - 1)])
    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = cost(c, fine), cost(d, fine)
    while b - a > 1e-6:
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = cost(c, fine)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = cost(d, fine)
    lag = 0.5 * (a + b)
    return lag, cost(lag)


def quaternion_angle_deg(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Rotation angle between unit quaternions (N, 4) (x, y, z, w), degrees."""
    dot = np.abs(np.sum(qa * qb, axis=1)) / (np.linalg.norm(qa, axis=1) * np.linalg.norm(qb, axis=1))
    return np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))


def phase_masks(t: np.ndarray, windows: Mapping[str, tuple[int, int]]) -> dict[str, np.ndarray]:
    """Stamps in each window [start, end); the last phase also takes its end stamp."""
    masks = {}
    last = max(windows, key=lambda k: windows[k][1]) if windows else None
    for name, (a, b) in windows.items():
        masks[name] = (t >= a) & ((t <= b) if name == last else (t < b))
    return masks


def reference_at(
    reference: Track, t: np.ndarray, windows: Mapping[str, tuple[int, int]] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The reference at stamps t and the mask of those it covers, never across a phase boundary.

    A phase boundary can be a discontinuity (the step reference jumps 0.2 m there): an output
    stamp in a phase is interpolated between reference samples of that phase only, and one that
    falls after the phase's last reference sample (inside the last period) is left out rather
    than compared with a reference drawn across the jump. Stamps outside every window are
    interpolated over the whole reference, as without windows.
    """
    if not windows:
        return interpolate(reference, t)
    omasks = phase_masks(t, windows)
    rest = np.ones(t.shape[0], dtype=bool)
    for omask in omasks.values():
        rest &= ~omask
    # each stamp is interpolated once: over the whole reference outside every window, else below
    ref_at = np.full((t.shape[0], reference.v.shape[1]), np.nan)
    inside = np.zeros(t.shape[0], dtype=bool)
    if rest.any():
        ref_at[rest], inside[rest] = interpolate(reference, t[rest])
    rmasks = phase_masks(reference.t, windows)
    for name, omask in omasks.items():
        k = rmasks[name]
        if not omask.any():
            continue
        if k.sum() < 2:
            inside[omask] = False
            continue
        seg = Track(reference.t[k], reference.v[k])
        vals, ok = interpolate(seg, t[omask])
        ref_at[omask] = vals
        inside[omask] = ok
    return ref_at, inside


def evaluate(
    reference: Track,
    output: Track,
    windows: Mapping[str, tuple[int, int]],
    command: Track | None = None,
    joints: Track | None = None,
    estimate_lags: bool = True,
) -> dict[str, Any]:
    """The report: per phase and overall. reference/output values are (px, py, pz[, qx, qy, qz, qw])."""
    if len(reference) < 2:
        raise MetricsError(f"the reference has {len(reference)} samples; need at least 2")
    if len(output) == 0:
        raise MetricsError("the output (fk_pose) has no samples")
    ref_at, inside = reference_at(reference, output.t, windows)
    if not inside.any():
        raise MetricsError(
            "reference and output do not overlap in time: reference "
            f"[{reference.t[0]}, {reference.t[-1]}] ns, output [{output.t[0]}, {output.t[-1]}] ns"
        )
    t = output.t[inside]
    e = output.v[inside, :3] - ref_at[inside, :3]
    has_q = reference.v.shape[1] >= 7 and output.v.shape[1] >= 7
    ang = None
    if has_q:
        ang = quaternion_angle_deg(output.v[inside, 3:7], ref_at[inside, 3:7])
    joint_err = None
    joint_t = None
    if command is not None and joints is not None and len(command) >= 2 and len(joints) > 0:
        cmd_at, jin = interpolate(command, joints.t)
        joint_t = joints.t[jin]
        joint_err = joints.v[jin, :6] - cmd_at[jin, :6]

    def block(mask: np.ndarray, jmask: np.ndarray | None, win: tuple[int, int] | None) -> dict[str, Any]:
        if not mask.any():
            return empty_stats()
        res = axis_stats(e[mask])
        if ang is not None:
            a = ang[mask]
            res["orientation_deg"] = {
                "rmse": float(np.sqrt(np.mean(a * a))),
                "max": float(a.max()),
                "mean": float(a.mean()),
            }
        if joint_err is not None and jmask is not None and jmask.any():
            je = joint_err[jmask]
            res["joint_rmse_rad"] = [float(v) for v in np.sqrt(np.mean(je * je, axis=0))]
            res["joint_max_abs_rad"] = [float(v) for v in np.abs(je).max(axis=0)]
        if estimate_lags and mask.sum() >= 10:
            res.update(_lag_figures(reference, Track(output.t[inside][mask], output.v[inside][mask]), win))
        return res

    phases: dict[str, Any] = {}
    masks = phase_masks(t, windows)
    jmasks = phase_masks(joint_t, windows) if joint_t is not None else {}
    for name in sorted(masks, key=lambda n: windows[n][0]):  # the path's order
        phases[name] = block(masks[name], jmasks.get(name), windows[name])
    all_win = (min(w[0] for w in windows.values()), max(w[1] for w in windows.values())) if windows else None
    overall_mask = np.ones(t.shape[0], dtype=bool)
    if all_win is not None:
        overall_mask = (t >= all_win[0]) & (t <= all_win[1])
    phases["overall"] = block(overall_mask, np.ones(joint_t.shape[0], bool) if joint_t is not None else None, all_win)
    return {
        "phases": phases,
        "samples": {"reference": len(reference), "output": len(output), "associated": int(inside.sum())},
        "windows_ns": {k: [int(a), int(b)] for k, (a, b) in windows.items()},
        "error_convention": "output - reference, metres, base_link; reference interpolated at output stamps",
    }


def _lag_figures(reference: Track, sub: Track, win: tuple[int, int] | None) -> dict[str, Any]:
    """A phase's lag behind its reference, and its RMSE once that lag is taken out; or why not."""
    if win is not None:
        # the reference of this window only: a shift must not reach across a phase
        # boundary (a step reference jumps there, and the estimate ran to its limit)
        k = (reference.t >= win[0]) & (reference.t <= win[1])
        ref_sub = Track(reference.t[k], reference.v[k]) if k.sum() >= 2 else reference
    else:
        ref_sub = reference
    moves = float(np.ptp(ref_sub.v[:, :3], axis=0).max()) > LAG_MIN_MOTION_M
    lag, _ = estimate_lag(ref_sub, sub) if moves else (math.nan, math.nan)
    if not moves or lag_at_limit(lag):
        # no motion to time against (a held step target), or no minimum inside the search
        note = (
            "not meaningful: the reference does not move in this phase"
            if not moves
            else f"not meaningful: the best shift is at the search limit (+-{MAX_LAG_S:g} s)"
        )
        return {"lag_s": None, "lag_at_search_limit": moves, "lag_note": note}
    shifted, ok = interpolate(ref_sub, sub.t, lag * 1e9, cols=3)
    return {"lag_s": lag, "rmse_compensated_m": axis_stats(sub.v[ok, :3] - shifted[ok])["rmse_m"]}


def error_series(
    reference: Track, output: Track, windows: Mapping[str, tuple[int, int]] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(stamps, errors (M, 3)) of the associated samples, for tracking_error and plots."""
    ref_at, inside = reference_at(reference, output.t, windows)
    return output.t[inside], output.v[inside, :3] - ref_at[inside, :3]
