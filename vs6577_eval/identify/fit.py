"""One joint's servo fitted: natural frequency, damping, dead time and, where they act, its
velocity and acceleration limits; its encoder resolution and noise from what is left.

The steps, in the order ``fit_joint`` takes them: the peaks the joint reached (where a limit
acted, it is there); a search on coarse grids from the best points of a parameter grid, with and
without limits; the refinement down to the run's own grid, keeping only the limits the data
needs; standard errors; and the judgement of the fit (variance accounted for, how well the lag
splits into bandwidth, damping and delay).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vs6577_kinematics.model import JOINT_NAMES

from .problem import Problem, decimate, unpack
from .segment import Segment

MIN_RANGE_RAD = 2e-3  # a joint that moved less than this (0.11 deg) does not show its servo
# A relative standard error above this on the natural frequency or damping: the run showed the
# loop's lag but not how it splits into bandwidth, damping and delay.
WEAK_SPLIT = 0.05
# Below this variance accounted for, the model does not describe the joint (a disturbed run, a
# controller that is not a position loop): its parameters are reported as such, not as a fit.
POOR_FIT_VAF = 99.0


@dataclass
class JointFit:
    joint: str
    identified: bool
    note: str = ""
    natural_hz: float = math.nan
    damping: float = math.nan
    dead_time_s: float = math.nan
    stderr: dict[str, float] = field(default_factory=dict)
    residual_rms_rad: float = math.nan
    vaf_percent: float = math.nan
    velocity_limit: float | None = None  # rad/s, when the data shows it engaging
    acceleration_limit: float | None = None
    encoder_counts: int = 0
    noise_rad: float = 0.0
    samples: int = 0
    range_rad: float = 0.0
    lag_s: float = math.nan  # 2 zeta / omega_n + dead time: what a ramp lags by; well fitted even from smooth runs


def _encoder(y: np.ndarray) -> int:
    """Counts per revolution when every reading lies on one grid (0 when not)."""
    d = np.abs(np.diff(y))
    d = d[d > 1e-12]
    if d.size < 10:
        return 0
    step = float(d.min())
    counts = round(2.0 * math.pi / step)
    if counts < 64 or counts > 1 << 31:
        return 0
    st = 2.0 * math.pi / counts
    off = np.abs(y / st - np.round(y / st))
    return counts if float(off.max()) < 1e-3 else 0


def _smoothed_rate(y: np.ndarray, t: np.ndarray, half: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration by central differences over +-half seconds (noise-robust)."""
    idx_hi = np.searchsorted(t, t + half)
    idx_lo = np.searchsorted(t, t - half) - 1
    ok = (idx_lo >= 0) & (idx_hi < t.size)
    lo, hi = np.clip(idx_lo, 0, t.size - 1), np.clip(idx_hi, 0, t.size - 1)
    span = np.where(ok, t[hi] - t[lo], np.inf)
    v = np.where(ok, (y[hi] - y[lo]) / span, 0.0)
    slope_change = np.where(
        ok, (y[hi] - y) / np.maximum(t[hi] - t, 1e-12) - (y - y[lo]) / np.maximum(t - t[lo], 1e-12), 0.0
    )
    a = np.where(ok, slope_change * 2.0 / span, 0.0)
    return v, a


COARSE_SAMPLES = 60_000
FINE_SAMPLES = 120_000


# the fitted parameters of the loop: log f, log zeta, lag (dead time + 2 zeta / omega_n)
LINEAR: tuple[str, ...] = ("f", "z", "lag")
LIMITED: tuple[str, ...] = ("f", "z", "lag", "v", "a")  # ... and (log v, log a) of its limits


def fit_joint(segs: Sequence[Segment], j: int, dead_time_bound_s: float = 1.0) -> JointFit:
    """Natural frequency, damping, dead time and (where they act) limits of joint j over one or more runs."""
    name = JOINT_NAMES[j]
    rng = max(float(np.ptp(s.u[:, j])) for s in segs)
    n_meas = sum(s.y_meas.shape[0] for s in segs)
    if rng < MIN_RANGE_RAD:
        return JointFit(
            name,
            False,
            f"not identifiable: commanded range {rng:.2e} rad < {MIN_RANGE_RAD:g} rad (the joint hardly moved)",
            samples=n_meas,
            range_rad=rng,
        )
    full, levels = _problems(segs, j, dead_time_bound_s, n_meas)
    coarse = levels[0] if levels else full
    res, which, start = _search(coarse, *_peaks(segs, j))
    res, which = _refine(levels, full, res, which, start)
    f, z, tau, vmax, amax = unpack(res.x, which)
    stderr = _stderr(res, which)
    # all measurements, for the fit quality and the noise
    every = full if full.y[0].shape[0] == segs[0].y_meas.shape[0] else Problem(segs, j, dead_time_bound_s)
    r = every.resid_of(every.sims(f, z, vmax, amax)[0], tau)
    ym = np.concatenate([s.y_meas[:, j] for s in segs])
    vaf = 100.0 * (1.0 - float(np.var(r)) / float(np.var(ym))) if np.var(ym) > 0 else math.nan
    counts = _encoder(ym)
    fast = all(_fast(s) for s in segs)
    weak = (
        not stderr.get("natural_hz", math.inf) < WEAK_SPLIT * f or not stderr.get("damping", math.inf) < WEAK_SPLIT * z
    )
    if not weak and which == LINEAR:
        weak = not _split_determined(coarse, start, which)
    return JointFit(
        name,
        True,
        _notes(fast, weak, vaf),
        natural_hz=f,
        damping=z,
        dead_time_s=tau,
        stderr=stderr,
        residual_rms_rad=float(np.sqrt(np.mean(r * r))),
        vaf_percent=vaf,
        velocity_limit=vmax if math.isfinite(vmax) else None,
        acceleration_limit=amax if math.isfinite(amax) else None,
        encoder_counts=counts,
        noise_rad=_noise(r, counts) if fast else 0.0,
        samples=res.fun.size,
        range_rad=rng,
        lag_s=2.0 * z / (2.0 * math.pi * f) + tau,
    )


def _peaks(segs: Sequence[Segment], j: int) -> tuple[float, float]:
    """The fastest the joint was seen to move and accelerate: where a limit acted, it is there
    (over +-10 ms: a limit holds for longer, while encoder noise differentiated twice over a
    shorter span would add a false peak)."""
    rates = [_smoothed_rate(s.y_meas[:, j], s.t_meas, max(3 * s.dt, 0.01)) for s in segs]
    return max(float(np.abs(v).max()) for v, _ in rates), max(float(np.abs(a).max()) for _, a in rates)


def _problems(segs: Sequence[Segment], j: int, dead_time_bound_s: float, n_meas: int) -> tuple[Problem, list[Problem]]:
    """The fit on the run's own grid (comparing at most FINE_SAMPLES measurements), and coarser
    copies to search on first (the exact servo over blocks of periods: joint_response's lift),
    coarsest first: a <= 16 ms grid of at most COARSE_SAMPLES, then a <= 4 ms one."""
    n_grid = sum(s.u.shape[0] for s in segs)
    dt0 = max(s.dt for s in segs)
    k_mid = max(1, int(0.004 / dt0))
    k_top = max(k_mid, min(int(0.016 / dt0), math.ceil(n_grid / COARSE_SAMPLES)))
    full = Problem(segs, j, dead_time_bound_s, stride=max(1, math.ceil(n_meas / FINE_SAMPLES)))
    levels = [
        Problem([decimate(s, k) for s in segs], j, dead_time_bound_s)
        for k in sorted({k_top, k_mid}, reverse=True)
        if k > 1
    ]
    return full, levels


def _search(coarse: Problem, v_peak: float, a_peak: float) -> tuple[Any, tuple[str, ...], dict[str, float]]:
    """The coarse fit, with limits if they halve the cost: (its result, the parameters it needs,
    their values).

    The cost has local minima (a lag can be bought by a slower loop or a longer delay, and the
    limits add more): from the best points of a coarse grid, with and without limits at the
    peaks seen, a few steps each, then the best of each kind to convergence."""
    peaks = {"v": math.log(v_peak), "a": math.log(a_peak)}
    fits = {limited: _from_grid(coarse, peaks, v_peak, a_peak, limited) for limited in (False, True)}
    limited = fits[True].cost < 0.5 * fits[False].cost
    res = fits[limited]
    which = LIMITED if limited else LINEAR
    start = dict(peaks, **dict(zip(which, res.x)))
    if limited:
        which = _needed_limits(coarse, res, which)
    return res, which, start


def _from_grid(coarse: Problem, peaks: dict[str, float], v_peak: float, a_peak: float, limited: bool) -> Any:
    vmax, amax = (v_peak, a_peak) if limited else (math.inf, math.inf)
    which = LIMITED if limited else LINEAR
    s0 = coarse.segs[0]
    euler_dt = s0.dt if limited else s0.dt / s0.lift
    grid: list[tuple[float, dict[str, float]]] = []
    for f in (0.7, 1.5, 3.0, 6.0, 12.0, 25.0, 50.0):
        if 2.0 * math.pi * f * euler_dt > 1.5:
            continue  # Euler at that step would not be stable
        for z in (0.5, 1.0, 2.0):
            ys = coarse.sims(f, z, vmax, amax)[0]
            for tau in (0.0, 0.02, 0.05, 0.1, 0.2):
                r = coarse.resid_of(ys, tau)
                grid.append((float(r @ r), {"f": math.log(f), "z": math.log(z), "lag": tau + z / (math.pi * f)}))
    grid.sort(key=lambda item: item[0])
    best = min((coarse.fit(dict(peaks, **g), which, max_nfev=8) for _, g in grid[:3]), key=lambda r: r.cost)
    return coarse.fit(dict(peaks, **dict(zip(which, best.x))), which, tol=1e-6, max_nfev=40)


def _refine(
    levels: list[Problem], full: Problem, res: Any, which: tuple[str, ...], start: dict[str, float]
) -> tuple[Any, tuple[str, ...]]:
    """Down the finer grids to the run's own, ``start`` updated at each; once more there if a limit
    the coarse model needed only grazes on the fine grid."""
    for prob in [*levels[1:], full] if levels else ([full] if len(which) != len(res.x) else []):
        res = prob.fit(start, which, tol=1e-8 if prob is full else 1e-6, max_nfev=60 if prob is full else 40)
        start.update(zip(which, res.x))
    if len(which) > len(LINEAR):
        needed = _needed_limits(full, res, which)
        if needed != which:
            which = needed
            res = full.fit(start, which, max_nfev=60)
    return res, which


def _stderr(res: Any, which: tuple[str, ...]) -> dict[str, float]:
    """One standard error of each reported value, from the fit's Jacobian with the residual's
    autocorrelation accounted for (an AR(1) effective sample count)."""
    f, z, _tau, vmax, amax = unpack(res.x, which)
    r = res.fun
    n = r.size
    n_eff = max(len(which) + 2.0, n / _ar1_inflation(r))
    s2 = float(r @ r) / (n_eff - len(which))
    stderr: dict[str, float] = {}
    try:
        cov = np.linalg.inv(res.jac.T @ res.jac) * s2 * (n / n_eff)
    except np.linalg.LinAlgError:
        return {"natural_hz": math.inf, "damping": math.inf, "dead_time_s": math.inf, "lag_s": math.inf}
    # from the fitted (log f, log zeta, lag, log v, log a) to the reported values
    grads = {
        "natural_hz": {"f": f},
        "damping": {"z": z},
        "dead_time_s": {"f": z / (math.pi * f), "z": -z / (math.pi * f), "lag": 1.0},
        "lag_s": {"lag": 1.0},
        "velocity_limit": {"v": vmax},
        "acceleration_limit": {"a": amax},
    }
    for key, g in grads.items():
        if all(k in which for k in g):
            gv = np.array([g.get(k, 0.0) for k in which])
            stderr[key] = float(math.sqrt(max(float(gv @ cov @ gv), 0.0)))
    return stderr


def _notes(fast: bool, weak: bool, vaf: float) -> str:
    notes = [] if fast else ["joint_states slower than the servo: noise not estimated"]
    if weak:
        notes.append(
            "only the lag is well determined: the motion was too smooth to separate natural frequency, damping "
            "and dead time (a run with --step does)"
        )
    if not vaf >= POOR_FIT_VAF:
        notes.insert(
            0, f"POOR FIT (variance accounted for {vaf:.2f} %): this motion is not the servo model's; do not use"
        )
    return "; ".join(notes)


def _split_determined(prob: Problem, start: dict[str, float], which: tuple[str, ...]) -> bool:
    """Does the run tell the natural frequency to WEAK_SPLIT?

    The Jacobian's standard error is a local, quadratic view; on a smooth run the cost is a
    curved valley along constant lag and that view is too optimistic (a fit 4 standard errors
    from the truth cost less than 1 sigma^2 more). So ask the data directly: with the natural
    frequency held WEAK_SPLIT above and below the fit and the rest refitted, the cost must rise
    by at least 4 residual variances (2 sigma) on both sides.
    """
    best = prob.fit(start, which, tol=1e-6, max_nfev=15)
    r = best.fun
    var = float(r @ r) / r.size * _ar1_inflation(r)
    fitted = dict(zip(which, best.x))
    rest = tuple(k for k in which if k != "f")
    for sign in (1.0, -1.0):
        other = prob.fit(fitted, rest, tol=1e-6, max_nfev=15, fixed_f=fitted["f"] + math.log1p(sign * WEAK_SPLIT))
        if 2.0 * (other.cost - best.cost) < 4.0 * var:
            return False
    return True


def _needed_limits(prob: Problem, res: Any, which: tuple[str, ...]) -> tuple[str, ...]:
    """The fitted parameters without the limits the data does not need: leaving one out must make
    the fit clearly worse (by 25 times the residual variance, a 5-sigma change), else it never
    acted or only grazed and is not in the data."""
    f, z, tau, vmax, amax = unpack(res.x, which)
    r = res.fun
    var = float(r @ r) / r.size * _ar1_inflation(r)
    kept = []
    for key in ("v", "a"):
        if key not in which:
            continue
        lims = (math.inf, amax) if key == "v" else (vmax, math.inf)
        without = prob.resid_of(prob.sims(f, z, *lims)[0], tau)
        if float(without @ without) - float(r @ r) > 25.0 * var:
            kept.append(key)
    return ("f", "z", "lag", *kept)


def _ar1_inflation(r: np.ndarray) -> float:
    """n / effective n for AR(1) residuals: neighbouring samples are not independent evidence."""
    if r.size < 4 or not np.std(r) > 0:
        return 1.0
    rho = float(np.clip(np.corrcoef(r[:-1], r[1:])[0, 1], 0.0, 0.999))
    return (1.0 + rho) / (1.0 - rho)


def _fast(s: Segment) -> bool:
    return float(np.median(np.diff(s.t_meas))) <= 1.5 * s.dt


def _noise(r: np.ndarray, counts: int) -> float:
    """White measurement noise from the residual's second differences (the fit removes the motion)."""
    d2 = np.diff(r, 2)
    var = float(np.mean(d2 * d2)) / 6.0
    if counts:
        st = 2.0 * math.pi / counts
        var -= st * st / 12.0  # quantisation error, white when the noise spans a count or more
    return math.sqrt(var) if var > 0 else 0.0
