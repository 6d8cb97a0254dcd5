"""`vs6577 identify`: the driver's servo model fitted to a run, joint by joint.

Input is what any run records: joint_command (what the arm was told) and joint_states
(what it did), from this package's bags, the emulator, a real controller or `ros2 bag
record`. Per joint, the servo of vs6577_driver/servo.py away from its limits is a linear
recursion (semi-implicit Euler at the servo period dt):

    y_k = kp dt^2 u_k + (2 - kp dt^2 - kd dt) y_{k-1} - (1 - kd dt) y_{k-2},
    kp = (2 pi f)^2, kd = 2 zeta (2 pi f),

driven by the commands held as the driver holds them (the newest one stamped at least
command_delay_s before the cycle) and seen dead_time_s later. Because that is linear and
time-invariant, a dead time is a shift of the simulated output, so each evaluation of the
output-error cost is one IIR filter pass (scipy's lfilter) and one interpolation: a
paper-length run (440,000 samples per joint) is fitted in seconds.

What is fitted, per joint: natural frequency, damping and dead time (output-error least
squares); the velocity and acceleration limits, where the recorded motion stays below
what the linear loop would have done (the limit engaged: it is the median measured speed
over those samples, which are then left out of the loop fit); encoder resolution (the
readings lie on a grid); measurement noise (from the second differences of the fit
residual, less the quantisation share). Backlash is not fitted: at the speeds of the
experiment its effect is indistinguishable from a change of the dead time.

Uncertainties are one standard error from the fit's Jacobian, scaled for the residual's
autocorrelation (an AR(1) effective sample count), so neighbouring samples are not
counted as independent evidence.
"""

from __future__ import annotations

import math
import signal
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vs6577_driver.servo import joint_response
from vs6577_driver.servo_params import ServoParams
from vs6577_kinematics.model import JOINT_NAMES, VS6577, RobotModel

from .bag.read import AnalysisError, BagData
from .offline import NS, command_delay, held_commands

MIN_RANGE_RAD = 2e-3  # a joint that moved less than this (0.11 deg) does not show its servo
# A relative standard error above this on the natural frequency or damping: the run showed the
# loop's lag but not how it splits into bandwidth, damping and delay.
WEAK_SPLIT = 0.05
# Below this variance accounted for, the model does not describe the joint (a disturbed run, a
# controller that is not a position loop): its parameters are reported as such, not as a fit.
POOR_FIT_VAF = 99.0


class IdentifyError(AnalysisError):
    """A bag that cannot be identified from: the message says what is missing."""


@dataclass
class Segment:
    """One run's data for one fit, on the servo's time grid."""

    dt: float  # servo period (s)
    u: np.ndarray  # (K, 6) held commands on the grid
    t_meas: np.ndarray  # (M,) measurement times, s from the grid start
    y_meas: np.ndarray  # (M, 6)
    buffer_s: float  # the driver's command_delay_s, applied before the servo
    mode: str
    lift: int = 1  # > 1: a coarse copy for the search, `lift` servo periods per grid step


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


@dataclass
class Identification:
    joints: list[JointFit]
    sources: list[str]
    modes: list[str]
    buffer_s: list[float]
    seconds: float = 0.0

    def servo(self, model: RobotModel = VS6577) -> ServoParams:
        """The fitted servo; a joint that could not be identified takes the median of the others."""
        fitted = [j for j in self.joints if j.identified]
        if not fitted:
            raise IdentifyError("no joint moved enough to identify its servo")

        def col(name: str) -> tuple[float, ...]:
            med = float(np.median([getattr(j, name) for j in fitted]))
            return tuple(float(getattr(j, name)) if j.identified else med for j in self.joints)

        counts = [j.encoder_counts for j in fitted]
        common = max(set(counts), key=counts.count)
        # never above the model's: a fitted limit beyond the arm's own is the model's bound that engaged
        vel = tuple(min(j.velocity_limit or math.inf, model.velocity[i]) for i, j in enumerate(self.joints))
        acc = tuple(min(j.acceleration_limit or math.inf, model.acceleration[i]) for i, j in enumerate(self.joints))
        return ServoParams(
            natural_hz=col("natural_hz"),
            damping=col("damping"),
            dead_time_s=tuple(max(0.0, d) for d in col("dead_time_s")),
            encoder_counts=tuple(j.encoder_counts if j.identified else common for j in self.joints),
            noise_rad=col("noise_rad"),
            velocity_limit=vel,
            acceleration_limit=acc,
        )


# a gap this long in joint_states ends one run (another run, or a stray sample stamped 0, lies beyond it)
RUN_GAP_NS = NS
# joint states kept beyond the trajectory's phase windows, each side: the arm settling
SETTLE_NS = 5 * NS


def run_span(data: BagData) -> tuple[int, int]:
    """The stamps (ns) of the run to identify: its phase windows and SETTLE_NS either side, or, in a
    bag without windows, the longest stretch of joint_states without a gap of RUN_GAP_NS. The
    servo's time grid spans only this, never a stray stamp far off."""
    assert data.joints is not None
    t = data.joints.t
    if data.windows_ns:
        return (
            min(a for a, _ in data.windows_ns.values()) - SETTLE_NS,
            max(b for _, b in data.windows_ns.values()) + SETTLE_NS,
        )
    order = np.sort(t)
    cuts = np.nonzero(np.diff(order) > RUN_GAP_NS)[0]
    starts, ends = np.r_[0, cuts + 1], np.r_[cuts, order.size - 1]
    k = int(np.argmax(order[ends] - order[starts]))
    return int(order[starts[k]]), int(order[ends[k]])


def segment(data: BagData, name: str = "bag") -> Segment:
    """The command and joint streams of one bag on the servo's grid."""
    if data.command is None or len(data.command) < 10:
        raise IdentifyError(f"{name}: no joint_command messages: identify needs what the arm was told")
    if data.joints is None or len(data.joints) < 10:
        raise IdentifyError(f"{name}: no joint_states messages: identify needs what the arm did")
    buffer_s = command_delay(data)
    lo, hi = run_span(data)
    cmd, js = data.command.between(lo - round(buffer_s * NS) - NS, hi), data.joints.between(lo, hi)
    if len(js) < 10 or len(cmd) < 10:
        raise IdentifyError(f"{name}: fewer than 10 joint_command or joint_states messages inside the run")
    mode = data.driver[0].mode if data.driver else "unknown"
    js_dt = float(np.median(np.diff(js.t))) / NS
    cmd_dt = float(np.median(np.diff(cmd.t))) / NS
    # A fast joint_states stream is the driver's own cycle (sim mode); a slow one (a controller
    # reporting over a serial link) is sampled from a servo that runs faster: model that at the
    # command rate, or 1 kHz.
    dt = js_dt if js_dt <= 0.005 else (cmd_dt if cmd_dt <= 0.005 else 0.001)
    # (A streaming link's own staircase - one set-point per slvMove cycle - is not modelled: its
    # delay is lumped into the dead time, which is what a simulation of that run needs to match it;
    # its ripple stays in the residual.)
    t0 = int(js.t[0])
    k = int((int(js.t[-1]) - t0) / (dt * NS)) + 1
    grid = t0 + np.round(np.arange(k) * dt * NS).astype(np.int64)
    u = held_commands(cmd.t, cmd.v, grid, buffer_s, js.v[0])
    return Segment(dt, u, (js.t - t0) / NS, js.v.copy(), buffer_s, mode)


def _at(y: np.ndarray, t: np.ndarray, tau: float, dt: float, idx: np.ndarray | None = None) -> np.ndarray:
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


def _unpack(p: np.ndarray, which: tuple[str, ...]) -> tuple[float, float, float, float, float]:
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


class _Problem:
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
                parts.append(ym - _at(y, t, tau, s.dt, idx))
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
            f, z, tau, vmax, amax = _unpack(full, names)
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


def _split_determined(prob: _Problem, start: dict[str, float], which: tuple[str, ...]) -> bool:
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


def _needed_limits(prob: _Problem, res: Any, which: tuple[str, ...]) -> tuple[str, ...]:
    """The fitted parameters without the limits the data does not need: leaving one out must make
    the fit clearly worse (by 25 times the residual variance, a 5-sigma change), else it never
    acted or only grazed and is not in the data."""
    f, z, tau, vmax, amax = _unpack(res.x, which)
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


def _decimate(s: Segment, k: int) -> Segment:
    """The same run on a grid of k servo periods, for the search: each block's mean command; the
    measurements at block ends, timed as the block (index n holds y after block n, as the filter)."""
    kk = s.u.shape[0] // k
    u = s.u[: kk * k].reshape(kk, k, 6).mean(axis=1)
    t = s.t_meas[k - 1 :: k] - (k - 1) * s.dt
    return Segment(s.dt * k, u, t, s.y_meas[k - 1 :: k], s.buffer_s, s.mode, lift=k)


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
    # the fastest the joint was seen to move and accelerate: where a limit acted, it is there
    # (over +-10 ms: a limit holds for longer, while encoder noise differentiated twice over a
    # shorter span would add a false peak)
    rates = [_smoothed_rate(s.y_meas[:, j], s.t_meas, max(3 * s.dt, 0.01)) for s in segs]
    v_peak = max(float(np.abs(v).max()) for v, _ in rates)
    a_peak = max(float(np.abs(a).max()) for _, a in rates)
    ym = np.concatenate([s.y_meas[:, j] for s in segs])
    # Search on coarser grids first (the exact servo over blocks of periods: see simulate's
    # lift), where the grid search and the decisions on the limits are cheap; then descend on a
    # <= 4 ms grid, then on the run's own comparing at most FINE_SAMPLES measurements.
    n_grid = sum(s.u.shape[0] for s in segs)
    dt0 = max(s.dt for s in segs)
    k_mid = max(1, int(0.004 / dt0))
    k_top = max(k_mid, min(int(0.016 / dt0), math.ceil(n_grid / COARSE_SAMPLES)))
    full = _Problem(segs, j, dead_time_bound_s, stride=max(1, math.ceil(n_meas / FINE_SAMPLES)))
    levels = [
        _Problem([_decimate(s, k) for s in segs], j, dead_time_bound_s)
        for k in sorted({k_top, k_mid}, reverse=True)
        if k > 1
    ]
    coarse = levels[0] if levels else full
    peaks = {"v": math.log(v_peak), "a": math.log(a_peak)}
    # The cost has local minima (a lag can be bought by a slower loop or a longer delay, and the
    # limits add more): from the best points of a coarse grid, with and without limits at the
    # peaks seen, a few steps each, then the best of each kind to convergence.
    fits: dict[bool, Any] = {}
    for limited in (False, True):
        vmax, amax = (v_peak, a_peak) if limited else (math.inf, math.inf)
        which: tuple[str, ...] = ("f", "z", "lag", "v", "a") if limited else ("f", "z", "lag")
        grid: list[tuple[float, dict[str, float]]] = []
        for f in (0.7, 1.5, 3.0, 6.0, 12.0, 25.0, 50.0):
            euler_dt = coarse.segs[0].dt if limited else coarse.segs[0].dt / coarse.segs[0].lift
            if 2.0 * math.pi * f * euler_dt > 1.5:
                continue  # Euler at that step would not be stable
            for z in (0.5, 1.0, 2.0):
                ys = coarse.sims(f, z, vmax, amax)[0]
                for tau in (0.0, 0.02, 0.05, 0.1, 0.2):
                    r = coarse.resid_of(ys, tau)
                    grid.append((float(r @ r), {"f": math.log(f), "z": math.log(z), "lag": tau + z / (math.pi * f)}))
        grid.sort(key=lambda item: item[0])
        best = min((coarse.fit(dict(peaks, **g), which, max_nfev=8) for _, g in grid[:3]), key=lambda r: r.cost)
        fits[limited] = coarse.fit(dict(peaks, **dict(zip(which, best.x))), which, tol=1e-6, max_nfev=40)
    limited = fits[True].cost < 0.5 * fits[False].cost
    res = fits[limited]
    which = ("f", "z", "lag", "v", "a") if limited else ("f", "z", "lag")
    start = dict(peaks, **dict(zip(which, res.x)))
    if limited:
        which = _needed_limits(coarse, res, which)
    for prob in [*levels[1:], full] if levels else ([full] if len(which) != len(res.x) else []):
        res = prob.fit(start, which, tol=1e-8 if prob is full else 1e-6, max_nfev=60 if prob is full else 40)
        start.update(zip(which, res.x))
    if len(which) > 3:
        # once more on the run's own grid: a limit the coarse model needed may only graze here
        needed = _needed_limits(full, res, which)
        if needed != which:
            which = needed
            res = full.fit(start, which, max_nfev=60)
    f, z, tau, vmax, amax = _unpack(res.x, which)
    r = res.fun
    n = r.size
    n_eff = max(len(which) + 2.0, n / _ar1_inflation(r))
    s2 = float(r @ r) / (n_eff - len(which))
    stderr: dict[str, float] = {}
    try:
        cov = np.linalg.inv(res.jac.T @ res.jac) * s2 * (n / n_eff)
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
    except np.linalg.LinAlgError:
        stderr = {"natural_hz": math.inf, "damping": math.inf, "dead_time_s": math.inf, "lag_s": math.inf}
    lag = 2.0 * z / (2.0 * math.pi * f) + tau
    every = full if full.y[0].shape[0] == segs[0].y_meas.shape[0] else _Problem(segs, j, dead_time_bound_s)
    r = every.resid_of(every.sims(f, z, vmax, amax)[0], tau)  # all measurements, for the fit quality and noise
    vaf = 100.0 * (1.0 - float(np.var(r)) / float(np.var(ym))) if np.var(ym) > 0 else math.nan
    counts = _encoder(ym)
    fast = all(_fast(s) for s in segs)
    noise = _noise(r, counts) if fast else 0.0
    notes = [] if fast else ["joint_states slower than the servo: noise not estimated"]
    weak = (
        not stderr.get("natural_hz", math.inf) < WEAK_SPLIT * f or not stderr.get("damping", math.inf) < WEAK_SPLIT * z
    )
    if not weak and "v" not in which and "a" not in which:
        weak = not _split_determined(coarse, start, which)
    if weak:
        notes.append(
            "only the lag is well determined: the motion was too smooth to separate natural frequency, damping "
            "and dead time (a run with --step does)"
        )
    if not vaf >= POOR_FIT_VAF:
        notes.insert(
            0, f"POOR FIT (variance accounted for {vaf:.2f} %): this motion is not the servo model's; do not use"
        )
    note = "; ".join(notes)
    return JointFit(
        name,
        True,
        note,
        natural_hz=f,
        damping=z,
        dead_time_s=tau,
        stderr=stderr,
        residual_rms_rad=float(np.sqrt(np.mean(r * r))),
        vaf_percent=vaf,
        velocity_limit=vmax if math.isfinite(vmax) else None,
        acceleration_limit=amax if math.isfinite(amax) else None,
        encoder_counts=counts,
        noise_rad=noise,
        samples=n,
        range_rad=rng,
        lag_s=lag,
    )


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


_SHARED: list[Segment] = []
_BLAS_SETTERS = ("openblas_set_num_threads", "scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads")


def _one_blas_thread() -> None:
    """Run OpenBLAS single-threaded in this process (numpy's and scipy's copies).

    The fit's matrices (1e5 x 5) are too small for BLAS threads: with them a paper-length run
    took 10.8 s on one process and 13.6 s on two (threads of both fighting over 2 cores);
    without, 7.9 s and 4.9 s. Best effort: a BLAS that is not OpenBLAS is left as it is.
    """
    import ctypes

    # scipy has an OpenBLAS of its own, mapped only once scipy.linalg is imported: before, this
    # found numpy's alone, and the fit's SVDs ran two threads in each of two workers (6.8 s
    # for the six joints of a paper-length run on two processes, 4.7 s with both set)
    import scipy.linalg  # noqa: F401

    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower() and line.rstrip().endswith(".so")}
    except OSError:
        return
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _BLAS_SETTERS:
            if hasattr(lib, name):
                getattr(lib, name)(1)


_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _fit_group(joints: list[int], out: Any) -> None:
    """A fit worker: the joints' fits through ``out``. It ignores Ctrl-C and SIGTERM: the command
    ends it (SIGKILL) when it is interrupted, so a worker never dies half-way through a write and
    never prints a traceback of its own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
    try:
        out.send(("ok", [fit_joint(_SHARED, j) for j in joints]))
    except Exception as exc:
        out.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        out.close()


def _fit_all(segs: list[Segment], workers: int) -> list[JointFit]:
    """The six joints' fits, on `workers` processes (forked: they share the runs' arrays, nothing is copied)."""
    import multiprocessing as mp
    import os

    workers = min(workers, os.cpu_count() or 1, 6)
    if workers <= 1 or "fork" not in mp.get_all_start_methods():
        return [fit_joint(segs, j) for j in range(6)]
    ctx = mp.get_context("fork")
    # J1..J6 dealt round: the two that move least (J4, J6 in the experiment) land apart
    groups = [list(range(6))[i::workers] for i in range(workers)]
    started: list[tuple[Any, Any, list[int]]] = []
    _SHARED[:] = segs
    try:
        # A signal while the workers are forked waits until they stand (with their own handlers),
        # so that it ends them all rather than a half-made set.
        signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
        try:
            for g in groups:
                recv, send = ctx.Pipe(duplex=False)
                p = ctx.Process(target=_fit_group, args=(g, send), daemon=True)
                p.start()
                send.close()
                started.append((p, recv, g))
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
        fits: dict[int, JointFit] = {}
        for _p, recv, g in started:
            status, value = recv.recv()  # EOFError if a worker died
            if status != "ok":
                raise IdentifyError(f"the fit of joints {[j + 1 for j in g]} failed: {value}")
            fits.update(zip(g, value))
        return [fits[j] for j in range(6)]
    finally:
        for p, recv, _g in started:
            if p.is_alive():
                p.kill()
            p.join()
            recv.close()
        _SHARED.clear()


def identify(
    datas: Sequence[BagData], names: Sequence[str], model: RobotModel = VS6577, workers: int = 2
) -> Identification:
    import time

    t0 = time.perf_counter()
    _one_blas_thread()
    segs = [segment(d, n) for d, n in zip(datas, names)]
    fits = _fit_all(segs, workers)
    return Identification(
        joints=fits,
        sources=list(names),
        modes=[s.mode for s in segs],
        buffer_s=[s.buffer_s for s in segs],
        seconds=time.perf_counter() - t0,
    )


def table(ident: Identification) -> str:
    """Per joint: the parameters with one standard error, and the fit quality."""
    lines = [
        f"{'joint':<8} {'natural Hz':>16} {'damping':>15} {'dead time ms':>16} {'lag ms':>15} {'resid rad':>9} "
        f"{'VAF %':>8} {'v lim':>13} {'a lim':>13} {'counts':>8} {'noise rad':>9}"
    ]
    for jf in ident.joints:
        if not jf.identified:
            lines.append(f"{jf.joint:<8} {jf.note}")
            continue
        se = jf.stderr
        lines.append(
            f"{jf.joint:<8} {jf.natural_hz:8.4f} ±{se.get('natural_hz', math.inf):6.4f} {jf.damping:7.4f} "
            f"±{se.get('damping', math.inf):6.4f} {1e3 * jf.dead_time_s:8.3f} "
            f"±{1e3 * se.get('dead_time_s', math.inf):6.3f} "
            f"{1e3 * jf.lag_s:7.3f} ±{1e3 * se.get('lag_s', math.inf):6.3f} {jf.residual_rms_rad:9.2e} "
            f"{jf.vaf_percent:8.4f} {_limit(jf.velocity_limit, se.get('velocity_limit')):>13} "
            f"{_limit(jf.acceleration_limit, se.get('acceleration_limit')):>13} {jf.encoder_counts or '-':>8} "
            f"{jf.noise_rad:9.2e}"
        )
        if jf.note:
            lines.append(f"{'':<8} note: {jf.note}")
    lines.append(
        "± one standard error (residual autocorrelation accounted for). lag = 2 zeta/omega_n + dead time, what "
        "a ramp lags by. v/a lim (rad/s, rad/s^2): fitted where the data shows the limit acting, '-' where it "
        "never did. Dead time is what follows the driver's command_delay_s "
        f"({', '.join(f'{b:g}' for b in ident.buffer_s)} s). Backlash is not fitted."
    )
    return "\n".join(lines)


def _limit(v: float | None, se: float | None) -> str:
    return "-" if v is None else f"{v:.3f}±{se if se is not None else math.inf:.3f}"


def as_dict(ident: Identification) -> dict[str, Any]:
    """JSON-able: every joint's fit, the sources and the time taken."""
    from dataclasses import asdict

    return {
        "sources": ident.sources,
        "modes": ident.modes,
        "command_delay_s": ident.buffer_s,
        "seconds": ident.seconds,
        "joints": [_finite(asdict(j)) for j in ident.joints],
    }


def _finite(d: dict[str, Any]) -> dict[str, Any]:
    """NaN / inf (a joint that was not identified) as null, so the JSON is standard."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out[k] = _finite(v)
        elif isinstance(v, float) and not math.isfinite(v):
            out[k] = None
        else:
            out[k] = v
    return out


def _digits(values: Sequence[float], digits: int = 8) -> list[float]:
    return [float(f"{float(v):.{digits}g}") for v in values]


def to_yaml(ident: Identification, model: RobotModel = VS6577) -> str:
    """A servo file for driver.servo_config and `vs6577 offline --servo`, with the fit beside it."""
    import yaml

    sp = ident.servo(model)
    servo: dict[str, Any] = {
        "natural_hz": _digits(sp.joint("natural_hz")),
        "damping": _digits(sp.joint("damping")),
        "dead_time_s": _digits(sp.joint("dead_time_s")),
        "encoder_counts": [int(v) for v in sp.joint("encoder_counts")],
        "noise_rad": _digits(sp.joint("noise_rad")),
        "velocity_limit": _digits(sp.velocity_limit),
        "acceleration_limit": _digits(sp.acceleration_limit),
    }
    fit = {
        jf.joint: (
            {
                "stderr": {k: float(f"{v:.3g}") for k, v in jf.stderr.items()},
                "residual_rms_rad": float(f"{jf.residual_rms_rad:.4g}"),
                "vaf_percent": round(jf.vaf_percent, 5),
                "velocity_limit_engaged": jf.velocity_limit is not None,
                "acceleration_limit_engaged": jf.acceleration_limit is not None,
                "samples": jf.samples,
            }
            if jf.identified
            else {"identified": False, "note": jf.note + "; takes the median of the other joints"}
        )
        for jf in ident.joints
    }
    head = (
        "# Servo identified by `vs6577 identify` from " + ", ".join(ident.sources) + ".\n"
        "# Load it with the driver's servo_config parameter or `vs6577 offline --servo FILE`;\n"
        "# only the `servo:` mapping is read, `fit:` records how well each joint was fitted.\n"
    )
    return head + yaml.safe_dump({"servo": servo, "fit": fit}, sort_keys=False, width=120, default_flow_style=None)
