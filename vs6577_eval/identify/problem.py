"""The output-error least-squares problem of one joint: the servo simulated (``joint_response``)
from a parameter vector, its output seen a dead time later at the measurement times, and the fit
over the parameters that matter."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from vs6577_driver.servo import joint_response

from .segment import Segment


def seen_at(y: np.ndarray, t: np.ndarray, tau: float, dt: float, idx: np.ndarray | None = None) -> np.ndarray:
    """The grid response seen tau later, at times t (s from the grid start), linearly interpolated.

    idx: t as integer grid indices, when the measurements are the grid's own instants (cheaper).
    """
    n = y.shape[0]
    if idx is not None:
        sh = tau / dt
        i0 = math.floor(sh)
        w = sh - i0
        # y at index i - sh = (1 - w) y[i - i0] + w y[i - i0 - 1], held at y[0] before the start
        a = np.clip(idx - i0, 0, n - 1)
        b = np.clip(idx - i0 - 1, 0, n - 1)
        return (1.0 - w) * y[a] + w * y[b]
    pos = np.clip((t - tau) / dt, 0.0, n - 1.000001)
    i = pos.astype(np.int64)
    frac = pos - i
    return y[i] + frac * (y[i + 1] - y[i])


def unpack(p: np.ndarray, which: tuple[str, ...]) -> tuple[float, float, float, float, float]:
    """(natural Hz, damping, dead time, v limit, a limit) from the fitted vector.

    Fitted as the ramp lag (2 zeta / omega + dead time) rather than the dead time: on a smooth
    run the cost is a long valley along constant lag, which this makes an axis of the search.
    """
    vals = dict(zip(which, p))
    vmax = math.exp(vals["v"]) if "v" in vals else math.inf
    amax = math.exp(vals["a"]) if "a" in vals else math.inf
    f, z = math.exp(vals["f"]), math.exp(vals["z"])
    return f, z, float(vals["lag"]) - z / (math.pi * f), vmax, amax


_BOUNDS = {
    "f": (math.log(0.1), math.log(200.0)),
    "z": (math.log(0.1), math.log(10.0)),
    "lag": (0.0, 11.0),
    "v": (math.log(1e-3), math.log(100.0)),
    "a": (math.log(1e-2), math.log(1e4)),
}


class Problem:
    """Output-error least squares for one joint over some runs.

    stride > 1 compares every stride-th measurement only (the servo is still simulated at every
    period): on a long run the fit's own arithmetic then costs less than the simulation.
    """

    def __init__(self, segs: Sequence[Segment], j: int, dead_time_bound_s: float, stride: int = 1) -> None:
        self.segs, self.j = list(segs), j
        self.dead_time_bound_s = dead_time_bound_s
        self.u = [np.ascontiguousarray(s.u[:, j]) for s in self.segs]
        self.t = [np.ascontiguousarray(s.t_meas[::stride]) for s in self.segs]
        self.y = [np.ascontiguousarray(s.y_meas[::stride, j]) for s in self.segs]
        # measurements at the grid's own instants (a driver's cycle stamps): integer grid indices
        self.idx: list[np.ndarray | None] = []
        for s, t in zip(self.segs, self.t):
            pos = t / s.dt
            on = np.round(pos)
            self.idx.append(on.astype(np.int64) if float(np.abs(pos - on).max(initial=0.0)) < 1e-6 else None)

    def sims(self, f: float, z: float, vmax: float, amax: float) -> tuple[list[np.ndarray], int]:
        out, clipped = [], 0
        for s, u in zip(self.segs, self.u):
            y, c = joint_response(u, f, z, s.dt, vmax, amax, s.lift)
            out.append(y)
            clipped += c
        return out, clipped

    def resid_of(self, ys: list[np.ndarray], tau: float) -> np.ndarray:
        parts = []
        for s, y, t, ym, idx in zip(self.segs, ys, self.t, self.y, self.idx):
            if not math.isfinite(float(y[-1])):
                parts.append(np.full(ym.shape[0], 1e3))  # a loop unstable on this grid: a large, finite cost
            else:
                parts.append(ym - seen_at(y, t, tau, s.dt, idx))
        return np.concatenate(parts) if len(parts) > 1 else parts[0]

    def fit(
        self,
        start: dict[str, float],
        which: tuple[str, ...],
        tol: float = 1e-8,
        max_nfev: int | None = None,
        fixed_f: float | None = None,
    ) -> Any:
        """Least squares over the parameters `which` from `start`; fixed_f: log natural frequency held
        (then `which` has no "f")."""
        from scipy.optimize import least_squares

        def residuals(p: np.ndarray) -> np.ndarray:
            full, names = (p, which) if fixed_f is None else (np.concatenate([[fixed_f], p]), ("f", *which))
            f, z, tau, vmax, amax = unpack(full, names)
            r = self.resid_of(self.sims(f, z, vmax, amax)[0], tau)
            # dead time beyond its bounds: a penalty that grows with the excess keeps the search inside
            excess = max(0.0, -tau, tau - self.dead_time_bound_s)
            return r + excess if excess else r

        lo = np.array([_BOUNDS[k][0] for k in which])
        hi = np.array([_BOUNDS[k][1] for k in which])
        p0 = np.clip(np.array([start[k] for k in which]), lo + 1e-9, hi - 1e-9)
        scale = np.array([0.005 if k == "lag" else 0.1 for k in which])
        return least_squares(
            residuals, p0, bounds=(lo, hi), x_scale=scale, xtol=tol, ftol=tol, gtol=tol, max_nfev=max_nfev
        )


def decimate(s: Segment, k: int) -> Segment:
    """The same run on a grid of k servo periods, for the search: each block's mean command; the
    measurements at block ends, timed as the block (index n holds y after block n, as the filter)."""
    kk = s.u.shape[0] // k
    u = s.u[: kk * k].reshape(kk, k, 6).mean(axis=1)
    t = s.t_meas[k - 1 :: k] - (k - 1) * s.dt
    return Segment(s.dt * k, u, t, s.y_meas[k - 1 :: k], s.command_delay_s, s.mode, lift=k)
