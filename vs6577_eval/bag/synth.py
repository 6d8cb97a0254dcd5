"""Bags with known content: from the offline pipeline or from arrays, for tests and benchmarks."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from vs6577_common import cdr
from vs6577_common.driver_status import DriverStatus, Lateness
from vs6577_common.topics import (
    DRIVER_STATUS,
    FK_POSE,
    JOINT_COMMAND,
    JOINT_STATES,
    REFERENCE_POSE,
    TOPIC_TYPES,
    TRACKING_ERROR,
    TRAJECTORY_PHASE,
    TRAJECTORY_WINDOWS,
)
from vs6577_driver.servo_params import ServoParams
from vs6577_kinematics.model import JOINT_NAMES

from .. import reference
from .write import BagRecorder

NAMES = list(JOINT_NAMES)


def known_servo() -> ServoParams:
    """A servo unlike the default, known exactly, for identify's known-answer tests and benchmark:
    per-joint bandwidths, damping and dead times, J5's speed and J3's acceleration limited below
    the model's (a step to the circle saturates them), encoder quantisation and noise."""
    from vs6577_kinematics.model import VS6577

    vel, acc = list(VS6577.velocity), list(VS6577.acceleration)
    vel[4], acc[2] = 2.0, 12.0
    return ServoParams(
        natural_hz=(3.0, 5.5, 4.5, 8.0, 7.0, 9.0),
        damping=(0.8, 1.2, 0.9, 1.0, 0.7, 1.1),
        dead_time_s=(0.040, 0.025, 0.030, 0.020, 0.035, 0.045),
        encoder_counts=2**20,
        noise_rad=2e-5,
        seed=5,
        velocity_limit=tuple(vel),
        acceleration_limit=tuple(acc),
    )


def write_bag(
    path: Path,
    ref_t: np.ndarray,
    ref_pose: np.ndarray,
    out_t: np.ndarray,
    out_pose: np.ndarray,
    windows_ns: dict[str, tuple[int, int]],
    cmd_q: np.ndarray | None = None,
    js_t: np.ndarray | None = None,
    js_q: np.ndarray | None = None,
    storage: str = "mcap",
    receive_delay_ns: int = 1_000_000,
    shuffle_seed: int | None = None,
    tracking_error: bool = False,
    healthy: bool = True,
    command_delay_s: float = 0.03,
    js_names: Sequence[str] = NAMES,
) -> Path:
    """Write reference_pose / fk_pose (7 values each) and, if given, joint_command / joint_states.

    Receive times are stamp + receive_delay_ns; messages are written in receipt order, or
    with shuffle_seed in a shuffled order (receive times then not sorted by stamp). With ``healthy``
    the bag also has what an undisturbed run records for its health: the phases up to
    "done" and a driver_status that was ready before the start and saw every command
    receive_delay_ns after its stamp, inside its command_delay_s buffer. ``js_names``: the
    joint_states' names, in their order (a joint that is not the arm's reads 0), as arms with a
    gripper publish them.
    """
    rec = BagRecorder(Path(path), storage, threaded=False)
    names = (REFERENCE_POSE, FK_POSE, JOINT_COMMAND, JOINT_STATES, TRAJECTORY_WINDOWS, TRACKING_ERROR)
    for name in (*names, TRAJECTORY_PHASE, DRIVER_STATUS) if healthy else names:
        rec.add_topic("/" + name, TOPIC_TYPES[name])
    items: list[tuple[str, int, bytes]] = []
    t_first = int(min(ref_t[0], out_t[0]))
    rate = 1e9 / float(np.median(np.diff(ref_t)))
    info = {
        "t0_ns": int(ref_t[0]),
        "rate_hz": rate,
        "samples": len(ref_t),
        "windows_ns": {k: [int(a), int(b)] for k, (a, b) in windows_ns.items()},
    }
    items.append(("/" + TRAJECTORY_WINDOWS, t_first, cdr.pack_string(json.dumps(info))))
    if healthy:
        items += _health_records(windows_ns, ref_t, out_t, js_t, cmd_q is not None, receive_delay_ns, command_delay_s)

    def add(topic: str, stamps: np.ndarray, raws: list[bytes]) -> None:
        items.extend(zip(["/" + topic] * len(raws), (stamps + receive_delay_ns).tolist(), raws))

    pose = cdr.PoseStampedWriter("base_link")
    add(REFERENCE_POSE, ref_t, pose.pack_many(ref_t, ref_pose))
    add(FK_POSE, out_t, pose.pack_many(out_t, out_pose))
    if cmd_q is not None:
        add(JOINT_COMMAND, ref_t, cdr.JointStateWriter(NAMES).pack_many(ref_t, cmd_q))
    if js_q is not None and js_t is not None:
        states = cdr.JointStateWriter(list(js_names), velocities=True)
        cols = np.zeros((len(js_q), len(js_names)))
        for i, n in enumerate(js_names):
            if n in NAMES:
                cols[:, i] = js_q[:, NAMES.index(n)]
        add(JOINT_STATES, js_t, states.pack_many(js_t, cols, np.zeros_like(cols)))
    if tracking_error:
        from vs6577_eval.metrics import Track, error_series

        te_t, te = error_series(Track.of(ref_t, ref_pose), Track.of(out_t, out_pose))
        add(TRACKING_ERROR, te_t, cdr.Vector3StampedWriter("base_link").pack_many(te_t, te))
    if shuffle_seed is not None:
        order = np.random.default_rng(shuffle_seed).permutation(len(items))
        items = [items[i] for i in order]
    else:  # as a recorder writes them: in receipt order, so a cut file loses the end of the run
        items.sort(key=lambda item: item[1])
    for topic, t, raw in items:
        rec.write(topic, t, raw)
    rec.set_custom("vs6577_windows", info)
    rec.close()
    return Path(path)


def paper_bag(
    path: Path,
    profile: str | reference.ExperimentProfile = "paper",
    servo: ServoParams | None = None,
    command_delay_s: float = 0.03,
    step: bool = False,
    tracking_error: bool = True,
    js_names: Sequence[str] = NAMES,
) -> Path:
    """The offline experiment written as a bag (~2.2 M messages for 'paper'), with a servo you choose:
    a stand-in for a run of a robot whose servo is known exactly. ``profile``: a name or a profile."""
    import vs6577_kinematics as kin
    from vs6577_eval import offline

    prof = reference.profile(profile, step=step) if isinstance(profile, str) else replace(profile, step=step)
    res = offline.run(prof, servo=servo, command_delay_s=command_delay_s, estimate_lags=False)
    traj = res.trajectory
    t0 = 10 * 1_000_000_000
    ref_t = t0 + np.round(traj.t * 1e9).astype(np.int64)
    ref_pose = np.hstack([traj.positions, kin.matrix_to_quaternion(traj.poses)])
    out_pose = np.hstack([res.out_pose[:, :3, 3], kin.matrix_to_quaternion(res.out_pose)])
    windows = {k: tuple(v) for k, v in res.report["windows_ns"].items()}
    return write_bag(
        path,
        ref_t,
        ref_pose,
        res.out_t,
        out_pose,
        windows,
        cmd_q=traj.q,
        js_t=res.out_t,
        js_q=res.out_q,
        tracking_error=tracking_error,
        command_delay_s=command_delay_s,
        js_names=js_names,
    )


def _health_records(
    windows_ns: dict[str, tuple[int, int]],
    ref_t: np.ndarray,
    out_t: np.ndarray,
    js_t: np.ndarray | None,
    commanded: bool,
    receive_delay_ns: int,
    command_delay_s: float,
) -> list[tuple[str, int, bytes]]:
    """What an undisturbed run records for its health: the phases up to "done", and a driver_status
    ready before the start and one after the end that saw every command on time."""
    t_first, t_last = int(min(ref_t[0], out_t[0])), int(max(ref_t[-1], out_t[-1]))
    items = [
        ("/" + TRAJECTORY_PHASE, t_first + k, cdr.pack_string(name))
        for k, name in enumerate((*sorted(windows_ns, key=lambda n: windows_ns[n][0]), "done"))
    ]
    cycle = 1e9 / float(np.median(np.diff(js_t if js_t is not None and len(js_t) > 1 else out_t)))
    base = DriverStatus(
        stamp_ns=t_first - 10**8,
        mode="sim",
        accepting=True,
        enabled=True,
        publishing=True,
        cycle_hz=cycle,
        regular_stamps=True,
        command_delay_s=command_delay_s,
    )
    late = Lateness(
        int(ref_t[0]),
        ((ref_t - ref_t[0]) // 1000).tolist() if commanded else [],
        [receive_delay_ns // 1000] * (len(ref_t) if commanded else 0),
    )
    for st in (base, replace(base, stamp_ns=t_last + 10**8, lateness=late)):
        items.append(("/" + DRIVER_STATUS, st.stamp_ns, cdr.pack_string(st.to_json())))
    return items
