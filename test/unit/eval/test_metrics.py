"""Metrics with known answers, and the CDR readers against rosbags' deserialiser."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vs6577_common import cdr
from vs6577_eval.bag.rosbag2_write import TYPESTORE
from vs6577_eval.metrics import MetricsError, Track, axis_stats, estimate_lag, evaluate

NS = 1_000_000_000


def _circle(t: np.ndarray) -> np.ndarray:
    return np.stack([0.3 + 0.05 * np.cos(t), 0.05 * np.sin(t), np.full_like(t, 0.6)], axis=1)


def test_known_offsets_per_axis_and_phase():
    t = np.arange(0, 10 * 1024) / 1024
    ts = (t * NS).astype(np.int64)
    ref = _circle(t)
    out = ref + np.array([0.001, -0.002, 0.0005])
    out[t >= 5] += np.array([0.001, 0.0, 0.0])  # second phase: x offset 2 mm
    windows = {"transition": (0, 5 * NS), "circle": (5 * NS, 10 * NS)}
    rep = evaluate(Track.of(ts, ref), Track.of(ts, out), windows, estimate_lags=False)
    a = rep["phases"]["transition"]
    assert a["rmse_m"]["x"] == pytest.approx(0.001, abs=1e-12)
    assert a["rmse_m"]["y"] == pytest.approx(0.002, abs=1e-12)
    assert a["rmse_m"]["z"] == pytest.approx(0.0005, abs=1e-12)
    assert a["rmse_m"]["3d"] == pytest.approx(math.sqrt(0.001**2 + 0.002**2 + 0.0005**2), abs=1e-12)
    assert a["mean_m"]["y"] == pytest.approx(-0.002, abs=1e-12)
    assert rep["phases"]["circle"]["rmse_m"]["x"] == pytest.approx(0.002, abs=1e-12)
    assert rep["phases"]["transition"]["n"] + rep["phases"]["circle"]["n"] == len(t)


def test_known_lag_is_recovered_and_compensated():
    rate = 1024
    t = np.arange(0, 8 * rate) / rate
    lag = 0.0831
    ts = (t * NS).astype(np.int64)
    ref = _circle(t)
    out = _circle(t - lag)  # the output follows 83.1 ms late
    rep = evaluate(Track.of(ts, ref), Track.of(ts, out), {"circle": (0, 8 * NS)})
    c = rep["phases"]["circle"]
    assert c["lag_s"] == pytest.approx(lag, abs=1e-5)
    assert c["rmse_compensated_m"]["3d"] < 1e-6 < c["rmse_m"]["3d"]


def test_noise_dropped_samples_other_rates_and_unsorted_stamps():
    rng = np.random.default_rng(1)
    t_ref = np.arange(0, 6 * 1024) / 1024
    ref = _circle(t_ref)
    t_out = np.sort(rng.uniform(0.01, 5.99, 2500))  # different, irregular rate, dropped samples
    out = _circle(t_out) + rng.normal(0, 1e-4, (2500, 3))
    perm = rng.permutation(2500)  # received out of order
    rep = evaluate(
        Track.of((t_ref * NS).astype(np.int64), ref),
        Track.of((t_out[perm] * NS).astype(np.int64), out[perm]),
        {"circle": (0, 6 * NS)},
        estimate_lags=False,
    )
    c = rep["phases"]["circle"]
    assert c["n"] == 2500
    for axis in "xyz":
        assert c["rmse_m"][axis] == pytest.approx(1e-4, rel=0.08)  # interpolation error is ~1e-8 m here


def test_no_extrapolation_and_clear_errors():
    ts = np.arange(100, dtype=np.int64) * 10**6
    ref = Track.of(ts, np.zeros((100, 3)))
    out = Track.of(ts + 50 * 10**6, np.ones((100, 3)))  # half the output after the reference ends
    rep = evaluate(ref, out, {"circle": (0, 200 * 10**6)}, estimate_lags=False)
    assert rep["samples"]["associated"] == 50
    with pytest.raises(MetricsError, match="do not overlap"):
        evaluate(ref, Track.of(ts + 10**9, np.ones((100, 3))), {"circle": (0, 10**10)})
    # a phase without output samples (a partial run) is reported with n = 0 and null figures
    part = evaluate(ref, out, {"transition": (0, 10), "circle": (10, 200 * 10**6)}, estimate_lags=False)
    assert part["phases"]["transition"]["n"] == 0
    assert part["phases"]["transition"]["rmse_m"] == {"x": None, "y": None, "z": None, "3d": None}
    assert part["phases"]["circle"]["n"] == 50 and part["phases"]["circle"]["rmse_m"]["x"] == pytest.approx(1.0)
    with pytest.raises(MetricsError, match="no samples"):
        axis_stats(np.zeros((0, 3)))


def test_estimate_lag_negative_lead():
    t = np.arange(0, 4096) / 1024
    ts = (t * NS).astype(np.int64)
    lag, cost = estimate_lag(Track.of(ts, _circle(t)), Track.of(ts, _circle(t + 0.02)))
    assert lag == pytest.approx(-0.02, abs=1e-5) and cost < 1e-6


def _ser(msgtype: str, **fields) -> bytes:
    cls = TYPESTORE.types[msgtype]
    return bytes(TYPESTORE.serialize_cdr(cls(**fields), msgtype))


def test_cdr_readers_equal_rosbags_deserialiser():
    T = TYPESTORE.types
    Time = T["builtin_interfaces/msg/Time"]
    Header = T["std_msgs/msg/Header"]
    for frame in ("", "a", "base_link", "x" * 13):
        hdr = Header(stamp=Time(sec=17, nanosec=123456789), frame_id=frame)
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=0.1, y=-0.2, z=0.3),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=1.0, z=0.0, w=0.0),
        )
        raw = _ser("geometry_msgs/msg/PoseStamped", header=hdr, pose=pose)
        t, v = cdr.pose_stamped(raw)
        assert t == 17 * NS + 123456789 and v == (0.1, -0.2, 0.3, 0.0, 1.0, 0.0, 0.0)
        js = _ser(
            "sensor_msgs/msg/JointState",
            header=hdr,
            name=["joint_1", "j2", "joint_three"],
            position=np.array([1.0, 2.0, 3.0]),
            velocity=np.array([], dtype=np.float64),
            effort=np.array([0.5, 0.25, 0.125]),
        )
        t, names, pos, vel = cdr.joint_state(js)
        assert names == ["joint_1", "j2", "joint_three"] and pos == (1.0, 2.0, 3.0) and vel == ()
        vec = _ser(
            "geometry_msgs/msg/Vector3Stamped", header=hdr, vector=T["geometry_msgs/msg/Vector3"](x=1.5, y=2.5, z=-3.5)
        )
        assert cdr.vector3_stamped(vec) == (17 * NS + 123456789, (1.5, 2.5, -3.5))
    s = _ser("std_msgs/msg/String", data="circle")
    assert cdr.string(s) == "circle"
    with pytest.raises(cdr.CdrError):
        cdr.pose_stamped(b"\x00\x01\x00\x00" + b"\x00" * 8)


def test_epoch_stamps_keep_nanosecond_resolution():
    # Stamps from a real clock (~1.8e18 ns): interpolation must not round them to 256 ns.
    t0 = 1_797_000_000_123_456_789
    ts = t0 + np.arange(2000, dtype=np.int64) * 1_000_000
    ref = np.stack([0.3 + 1e-5 * np.arange(2000), np.zeros(2000), np.full(2000, 0.6)], axis=1)  # 10 mm/s ramp
    out = ref + np.array([0.001, 0.0, 0.0])
    rep = evaluate(Track.of(ts + 7, ref), Track.of(ts + 7, out), {"circle": (t0, t0 + 3 * NS)}, estimate_lags=False)
    assert rep["phases"]["circle"]["rmse_m"]["x"] == pytest.approx(0.001, abs=1e-12)


def test_no_interpolation_across_a_phase_boundary():
    # a reference that jumps 0.2 m where one phase ends and the next begins, sampled at 1 kHz;
    # an output sample half a period before the boundary belongs to the first phase and must
    # not be compared with a reference drawn across the jump
    ms = 1_000_000
    t = np.arange(0, 20) * ms
    ref = np.zeros((20, 3))
    ref[10:, 0] = 0.2
    windows = {"circle": (0, 10 * ms), "return": (10 * ms, 19 * ms)}
    out_t = np.array([5 * ms, 9 * ms + ms // 2, 10 * ms, 15 * ms])
    out = np.zeros((4, 3))
    out[2:, 0] = 0.2
    rep = evaluate(Track(t, ref), Track(out_t, out), windows, estimate_lags=False)
    assert rep["phases"]["circle"]["max_abs_m"]["3d"] == 0.0  # 9.5 ms: past circle's last sample, left out
    assert rep["phases"]["circle"]["n"] == 1
    assert rep["phases"]["return"]["max_abs_m"]["3d"] == 0.0 and rep["phases"]["return"]["n"] == 2


def test_step_runs_start_at_home_and_lag_is_not_a_saturated_number():
    from vs6577_eval import offline, reference

    step = offline.run(reference.profile("short", step=True), command_delay_s=0.03).report["phases"]
    smooth = offline.run(reference.profile("short"), command_delay_s=0.03).report["phases"]
    # the arm starts at home while the step reference already holds the circle start
    home = np.array(reference.profile("short").home_xyz)
    start = np.array(reference.profile("short").start_xyz)
    assert step["transition"]["max_abs_m"]["3d"] == pytest.approx(np.linalg.norm(home - start), rel=1e-6)
    assert step["transition"]["rmse_m"]["3d"] > 0.01
    # the circle is the same circle: no sample compared across the circle->return jump
    assert step["circle"]["max_abs_m"]["3d"] == pytest.approx(smooth["circle"]["max_abs_m"]["3d"], abs=1e-9)
    assert step["circle"]["lag_s"] == pytest.approx(smooth["circle"]["lag_s"], abs=1e-9)
    # a held target has no motion to time a lag against: said so, not a +-1 s number
    for phase in ("transition", "return"):
        assert step[phase]["lag_s"] is None and "not meaningful" in step[phase]["lag_note"]
