"""The experiment without ROS: trajectory -> IK -> the same servo model -> FK -> the same metrics.

Timing is modelled as the ROS pipeline has it: the reference is sampled at
rate_hz from t0; the driver cycles at driver_rate_hz and uses the newest
command whose stamp is at least ``command_delay_s`` old; its outputs carry the cycle's
stamp. That is exactly the driver's behaviour with the same command_delay_s
(> 0) whenever the transport is faster than the delay, so then the two reports
agree to the driver's sub-period phase (see test_pipeline.py for the tolerance).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

import vs6577_kinematics as kin
from vs6577_driver.feedforward import cycle_waits, inverse, preroll, stream_shaping
from vs6577_driver.saturation import Saturation, held
from vs6577_driver.servo import ServoModel, quantised, simulate_linear
from vs6577_driver.servo_params import ServoParams

from . import reference
from .bag.read import AnalysisError, BagData
from .metrics import Track, evaluate
from .paths.sample import Trajectory

NS = 1_000_000_000


@dataclass(frozen=True)
class Replay:
    report: dict
    out_t: np.ndarray  # servo cycle stamps (ns)
    out_q: np.ndarray  # measured joints
    out_pose: np.ndarray  # FK of the measured joints (N, 4, 4)


DRIVER_RATE_HZ = 1024.0  # the simulated driver's servo rate (config/experiment.yaml's rate_hz)


def held_commands(
    cmd_t: np.ndarray, cmd_q: np.ndarray, cycle_t: np.ndarray, command_delay_s: float, q0: Sequence[float]
) -> np.ndarray:
    """What the driver's servo is told at each cycle: the newest command stamped at least command_delay_s
    (the driver's parameter) before it; before the first, where the arm started."""
    idx = np.searchsorted(cmd_t, cycle_t - round(command_delay_s * NS), side="right") - 1
    return np.where((idx >= 0)[:, None], cmd_q[np.maximum(idx, 0)], np.asarray(q0, dtype=float))


def command_delay(data: BagData) -> float:
    """The run's driver command_delay_s (from its driver_status); 0 when the bag has none."""
    return data.driver[0].command_delay_s if data.driver else 0.0


@dataclass(frozen=True)
class OfflineResult(Replay):
    trajectory: Trajectory
    saturation: Saturation | None = None  # where shaped or corrected commands were held inside the limits


def run(
    prof: reference.ExperimentProfile | Trajectory,
    servo: ServoParams | None = None,
    driver_rate_hz: float = DRIVER_RATE_HZ,
    command_delay_s: float = 0.0,
    settle_s: float = 1.0,
    lead_s: float = 0.5,
    estimate_lags: bool = True,
    feedforward: ServoParams | None = None,
    correction: np.ndarray | None = None,
    feedforward_filter_hz: float = 0.0,
) -> OfflineResult:
    """The run offline: the experiment of a profile, or any checked reference (``reference.load``).
    ``feedforward``: a servo model the commands are shaped for (``feedforward.shape``), with the
    reference smoothed at ``feedforward_filter_hz`` (``Shaping.filter_hz``; 0: not);
    ``correction``: (N, 6) rad added to the command of each reference sample (``learn``)."""
    servo = servo or ServoParams()
    traj = prof if isinstance(prof, Trajectory) else reference.generate(prof)
    t0 = 10 * NS  # any origin: only differences matter
    ref_t = t0 + np.round(traj.t * NS).astype(np.int64)
    period = round(NS / driver_rate_hz)
    first = t0 - round(lead_s * NS)
    n_cycles = int((ref_t[-1] + round(settle_s * NS) - first) // period)
    cyc_t = first + (np.arange(1, n_cycles + 1, dtype=np.int64)) * period
    # the arm starts where the path does, as the driver does (initial_joints): with the step
    # reference the first command is already the first target, which the arm must travel to
    q0 = traj.start_q.tolist()
    cmd_t, cmd_q = ref_t, traj.q
    saturation = None
    if feedforward is not None:
        how = stream_shaping(feedforward, period / NS, command_delay_s, filter_hz=feedforward_filter_hz)
        t_ext, q_ext = preroll(traj.t, traj.q, how)
        cmd_t = t0 + np.round(t_ext * NS).astype(np.int64)
        extra = cycle_waits(cmd_t, round(command_delay_s * NS), int(cyc_t[0]), period)
        cmd_q = inverse(t_ext, q_ext, how, extra)
    if correction is not None:
        if correction.shape != traj.q.shape:
            raise ValueError(f"a correction of shape {correction.shape} for a reference of {traj.q.shape}")
        cmd_q = cmd_q.copy()
        cmd_q[len(cmd_q) - len(traj.q) :] += correction  # after the preroll, sample by sample
    if feedforward is not None or correction is not None:
        # held inside the limits after the correction, as the driver holds what it queues
        cmd_q, saturation = held((cmd_t - cmd_t[0]) / NS, cmd_q, feedforward or servo)
    u = held_commands(cmd_t, cmd_q, cyc_t, command_delay_s, q0)
    out_q = _servo_response(servo, period / NS, u, q0)
    rep, poses = _report(traj, t0, cyc_t, out_q, estimate_lags)
    if saturation is not None:
        rep["saturation"] = saturation.as_dict()
    return OfflineResult(report=rep, trajectory=traj, out_t=cyc_t, out_q=out_q, out_pose=poses, saturation=saturation)


@dataclass(frozen=True)
class StampJitter:
    """How a run's joint_states stamps scatter about their own regular grid: the grid's period and
    each stamp's offset from it (``stamp_jitter``)."""

    period_ns: float
    offsets_ns: np.ndarray


def stamp_jitter(t_ns: np.ndarray) -> StampJitter:
    """The regular grid that stamps t_ns (increasing, a reading a period, a few missing) lie on, fitted
    by least squares, and their offsets from it. A driver that stamps each reading when it arrives
    (a controller link) scatters them about the controller's cycle; one that stamps its own servo
    cycle does not."""
    t = np.asarray(t_ns, dtype=float)
    if t.shape[0] < 3:
        raise ValueError(f"stamp_jitter needs at least 3 stamps, got {t.shape[0]}")
    # each reading's cycle is the nearest on the grid fitted so far, over twice as many readings a
    # round: the fit's period error then never carries the grid half a period off (a stamp is off
    # its cycle by much less). The first guess is the mean step between readings, those steps that
    # skip a cycle left out: the median step is off the period by a stamp's offset where the steps
    # take two values (replies that alternate between two delays), enough to carry 64 readings
    # more than half a period off
    dt = np.diff(t)
    med = float(np.median(dt))
    m = min(t.shape[0], 8)
    slope, icpt = float(np.mean(dt[dt < 1.5 * med])), float(t[0])
    while True:
        k = np.round((t[:m] - icpt) / slope)
        slope, icpt = (float(x) for x in np.polyfit(k, t[:m], 1))
        if m == t.shape[0]:
            return StampJitter(slope, t - (icpt + slope * k))
        m = min(t.shape[0], 2 * m)


def cycle_scatter(data: BagData) -> StampJitter | None:
    """How a run's joint_states stamps scatter about the controller's cycle (``stamp_jitter`` of
    those inside the run's windows), where they come one a cycle, as in slave mode: their grid's
    period within 0.1 % of the cycle and their scatter within a quarter of it. None for readings
    at another rate (the simulated driver's servo cycle, a serial line's polls between via-points)."""
    from vs6577_driver.bcap.rc import CYCLE_NS

    span = data.span_ns
    if data.joints is None or span is None:
        return None
    t = data.joints.t
    t = t[(t >= span[0]) & (t <= span[1])]
    if t.shape[0] < 3:
        return None
    j = stamp_jitter(t)
    if abs(j.period_ns - CYCLE_NS) > 1e-3 * CYCLE_NS or float(np.std(j.offsets_ns)) > CYCLE_NS / 4:
        return None
    return j


def measurement_floor(traj: Trajectory, servo: ServoParams, jitter: StampJitter | None = None) -> dict:
    """The report of a perfect tracker read through the servo's encoders: the joints exactly the
    reference at each of its samples, with the servo's measurement noise and then its quantisation
    (as ``ServoModel.measured`` reads them). No compensation measures below it on that servo: the
    noise is in every reading, not in the motion. ``jitter``: the readings one a period instead,
    each stamped off its time by a draw from a run's offsets (``stamp_jitter``), as that run's
    driver stamped them."""
    rng = np.random.default_rng(servo.seed)
    t0 = 10 * NS
    ref_t = t0 + np.round(traj.t * NS).astype(np.int64)
    if jitter is None:
        q, stamps = traj.q.copy(), ref_t
    else:
        at = ref_t[0] + np.arange(0.0, float(ref_t[-1] - ref_t[0]), jitter.period_ns)
        q = np.column_stack([np.interp(at, ref_t, traj.q[:, j]) for j in range(6)])
    noise = np.asarray(servo.joint("noise_rad"), dtype=float)
    if noise.any():
        q += rng.normal(0.0, 1.0, q.shape) * noise
    q = quantised(q, servo)
    if jitter is not None:
        stamps = np.round(at + rng.choice(jitter.offsets_ns, at.shape[0])).astype(np.int64)
        order = np.argsort(stamps, kind="stable")  # offsets near half a period can swap two readings
        stamps, q = stamps[order], q[order]
    return _report(traj, t0, stamps, q, estimate_lags=False)[0]


def _report(
    traj: Trajectory, t0: int, out_t: np.ndarray, out_q: np.ndarray, estimate_lags: bool
) -> tuple[dict, np.ndarray]:
    """The report of joints out_q measured at out_t (ns) against the reference started at t0 (ns),
    and their poses."""
    ref_t = t0 + np.round(traj.t * NS).astype(np.int64)
    poses = kin.forward_batch(out_q)
    ref_track = Track(ref_t, np.hstack([traj.positions, kin.matrix_to_quaternion(traj.poses)]))
    output = Track(out_t, np.hstack([poses[:, :3, 3], kin.matrix_to_quaternion(poses)]))
    windows = {name: (t0 + round(a * NS), t0 + round(b * NS)) for name, (a, b) in traj.windows.items()}
    rep = evaluate(ref_track, output, windows, Track(ref_t, traj.q), Track(out_t, out_q), estimate_lags=estimate_lags)
    return rep, poses


def replay(
    data: BagData,
    servo: ServoParams,
    rate_hz: float = DRIVER_RATE_HZ,
    command_delay_s: float | None = None,
    estimate_lags: bool = False,
) -> Replay:
    """A bag's own commands through a simulated servo: what that servo would have done in that run.

    The driver's sim mode, offline: cycles at rate_hz from the first joint state, each using the
    newest command stamped at least command_delay_s (default: the run's command_delay_s) before it,
    the arm starting where the run's arm started. Compared with the bag's reference and phases.
    """
    if data.command is None or data.joints is None or not len(data.command) or not len(data.joints):
        raise AnalysisError("replay needs joint_command and joint_states in the bag")
    if command_delay_s is None:
        command_delay_s = command_delay(data)
    cmd = data.command
    period = round(NS / rate_hz)
    start, end = int(data.joints.t[0]), int(data.joints.t[-1])
    cyc_t = start + np.arange((end - start) // period + 1, dtype=np.int64) * period
    q0 = data.joints.v[0].tolist()
    u = held_commands(cmd.t, cmd.v, cyc_t, command_delay_s, q0)
    out_q = _servo_response(servo, period / NS, u, q0)
    poses = kin.forward_batch(out_q)
    output = Track(cyc_t, np.hstack([poses[:, :3, 3], kin.matrix_to_quaternion(poses)]))
    rep = evaluate(data.reference, output, data.windows_ns, cmd, Track(cyc_t, out_q), estimate_lags=estimate_lags)
    return Replay(report=rep, out_t=cyc_t, out_q=out_q, out_pose=poses)


def _servo_response(servo: ServoParams, dt: float, u: np.ndarray, q0: list[float]) -> np.ndarray:
    """The same servo, all at once when no limit engages (exact to ~1e-14 rad), else step by step."""
    out_q = simulate_linear(servo, dt, u, q0)
    if out_q is None:
        model = ServoModel(servo, dt, q0)
        out_q = np.empty((u.shape[0], 6))
        for k, c in enumerate(u.tolist()):
            model.step(c)
            out_q[k] = model.measured()
    return out_q
