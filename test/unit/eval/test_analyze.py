"""`vs6577 analyze` / `recover` against bags with known answers and bad bags."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli
from rosbags.rosbag2 import Reader

from vs6577_eval import analyze
from vs6577_eval import bag as bags
from vs6577_eval.bag import synth

NS = 1_000_000_000


def _circle(t: np.ndarray) -> np.ndarray:
    xyz = np.stack([0.3 + 0.05 * np.cos(t), 0.05 * np.sin(t), np.full_like(t, 0.6)], axis=1)
    return np.hstack([xyz, np.tile([0.0, 1.0, 0.0, 0.0], (len(t), 1))])


def _bag(
    path: Path,
    offset=(0.0, 0.0, 0.0),
    lag=0.0,
    noise=0.0,
    out_rate=1024.0,
    drop=0.0,
    seed=1,
    storage="mcap",
    shuffle=None,
) -> Path:
    rng = np.random.default_rng(seed)
    t_ref = np.arange(0, 6 * 1024 + 1) / 1024
    t_out = np.arange(0, int(6 * out_rate) + 1) / out_rate
    if drop:
        t_out = t_out[rng.random(t_out.shape[0]) >= drop]
    out = _circle(t_out - lag)
    out[:, :3] += np.array(offset) + rng.normal(0, noise, (len(t_out), 3)) * (noise > 0)
    ref_t = 5 * NS + np.round(t_ref * NS).astype(np.int64)
    out_t = 5 * NS + np.round(t_out * NS).astype(np.int64)
    windows = {"transition": (5 * NS, 7 * NS), "circle": (7 * NS, 11 * NS)}
    q = np.zeros((len(t_ref), 6))
    js = np.zeros((len(t_out), 6)) + 0.01  # joint error 0.01 rad on every joint
    return synth.write_bag(
        path,
        ref_t,
        _circle(t_ref),
        out_t,
        out,
        windows,
        cmd_q=q,
        js_t=out_t,
        js_q=js,
        storage=storage,
        shuffle_seed=shuffle,
    )


def test_known_offsets_per_axis(tmp_path):
    data = bags.load(_bag(tmp_path / "b", offset=(0.001, -0.002, 0.0005)))
    rep = analyze.analyse(data, lag=False)
    for phase in ("transition", "circle", "overall"):
        r = rep["phases"][phase]["rmse_m"]
        assert (
            r["x"] == pytest.approx(0.001, abs=1e-12)
            and r["y"] == pytest.approx(0.002, abs=1e-12)
            and r["z"] == pytest.approx(0.0005, abs=1e-12)
        )
        assert rep["phases"][phase]["mean_m"]["y"] == pytest.approx(-0.002, abs=1e-12)
    np.testing.assert_allclose(rep["phases"]["overall"]["joint_rmse_rad"], 0.01, atol=1e-12)
    assert rep["phases"]["circle"]["n"] == 4 * 1024 + 1  # the last window includes its end stamp


def test_known_lag_noise_dropped_samples_other_rate_and_shuffled_receipts(tmp_path):
    bag = _bag(tmp_path / "b", lag=0.0625, noise=2e-5, out_rate=500.0, drop=0.2, shuffle=7)
    rep = analyze.analyse(bags.load(bag))
    c = rep["phases"]["circle"]
    assert c["lag_s"] == pytest.approx(0.0625, abs=2e-4)
    for axis in "xyz":
        assert c["rmse_compensated_m"][axis] == pytest.approx(2e-5, rel=0.1)  # only the noise is left
    # uncompensated: the 62.5 ms lag on a 0.05 m circle at 1 rad/s
    assert c["rmse_m"]["3d"] == pytest.approx(2 * 0.05 * math.sin(0.0625 / 2), rel=0.01)
    assert 0.75 * 2000 < c["n"] < 0.85 * 2000  # 500 Hz over 4 s, 20 % dropped


def test_sqlite3_and_single_file_inputs(tmp_path):
    a = analyze.analyse(bags.load(_bag(tmp_path / "m", offset=(0.001, 0, 0))), lag=False)
    b = analyze.analyse(bags.load(_bag(tmp_path / "s", offset=(0.001, 0, 0), storage="sqlite3")), lag=False)
    c = analyze.analyse(bags.load(next((tmp_path / "m").glob("*.mcap"))), lag=False)
    assert a["phases"] == b["phases"] == c["phases"]


def test_cli_outputs_comparison_and_repeatability(tmp_path):
    d = 0.0005
    bags = [_bag(tmp_path / f"run{i}", offset=(dx, 0.0, 0.0)) for i, dx in enumerate((d, 0.0, -d))]
    proc = run_cli("analyze", *map(str, bags), "--out", str(tmp_path / "out"), "--quiet")
    assert proc.returncode == 0, proc.stderr
    for i in range(3):
        run = tmp_path / "out" / f"run{i}"
        rep = json.loads((run / "report.json").read_text())
        assert rep["phases"]["circle"]["rmse_m"]["x"] == pytest.approx(abs((d, 0.0, -d)[i]), abs=1e-12)
        for name in (
            "report.md",
            "samples.csv",
            "phases.csv",
            "path_3d.png",
            "xyz_reference_vs_output.png",
            "error_over_time.png",
            "rmse_per_phase.png",
            "joint_angles.png",
        ):
            assert (run / name).stat().st_size > 0
        rows = (run / "samples.csv").read_text().splitlines()
        assert rows[0].startswith("stamp_ns,phase") and len(rows) == 1 + 6 * 1024 + 1
    comp = json.loads((tmp_path / "out" / "comparison.json").read_text())
    assert set(comp["runs"]) == {"run0", "run1", "run2"}
    r = comp["repeatability"]
    # runs at +d, 0, -d: the barycentre is the reference (AT = 0); distances d, 0, d
    # from it: mean 2d/3, sample std d/sqrt(3), so RT = d (2/3 + sqrt(3))
    assert r["tracking_accuracy_m"] == pytest.approx(0.0, abs=1e-12)
    assert r["tracking_repeatability_m"] == pytest.approx(d * (2 / 3 + math.sqrt(3)), rel=1e-9)
    assert "comparison (mm)" in proc.stdout and "tracking repeatability" in proc.stdout
    # mean ± 95 % CI over the runs: circle x RMSE d, 0, d
    from scipy.stats import t as student_t

    cell = comp["mean_ci95"]["circle"]["rmse_m"]["x"]
    assert cell["mean"] == pytest.approx(2 * d / 3, rel=1e-6)
    assert cell["ci95"] == pytest.approx(student_t.ppf(0.975, 2) * (d / math.sqrt(3)) / math.sqrt(3), rel=1e-6)
    assert "mean ± 95 % CI" in proc.stdout


def test_bad_bags_are_explained(tmp_path):
    proc = run_cli("analyze", str(tmp_path / "nope"))
    assert proc.returncode == 2 and "no such bag" in proc.stderr
    good = _bag(tmp_path / "g")
    proc = run_cli("analyze", str(good), "--output-topic", "missing_topic", "--no-plots")
    assert proc.returncode == 2 and "missing_topic" in proc.stderr and "/fk_pose" in proc.stderr
    proc = run_cli("analyze", str(good), "--output-topic", "joint_states", "--no-plots")
    assert proc.returncode == 2 and "expected geometry_msgs/msg/PoseStamped" in proc.stderr
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    proc = run_cli("analyze", str(tmp_path / "junk.mcap"))
    assert proc.returncode == 2 and "not an MCAP file" in proc.stderr
    # reference and output that never overlap in time
    t = 5 * NS + np.arange(1000, dtype=np.int64) * 1_000_000
    synth.write_bag(
        tmp_path / "apart",
        t,
        _circle(np.zeros(1000)),
        t + 10 * NS,
        _circle(np.zeros(1000)),
        {"circle": (int(t[0]), int(t[-1]))},
    )
    proc = run_cli("analyze", str(tmp_path / "apart"), "--no-plots")
    assert proc.returncode == 2 and "do not overlap" in proc.stderr


def test_truncated_bag_is_read_up_to_the_cut_and_recovered(tmp_path):
    bag = _bag(tmp_path / "full")
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut.mcap").write_bytes(data[: int(len(data) * 0.6)])  # no metadata, no summary, half a chunk
    partial = bags.load(cut)
    full = bags.load(bag)
    assert 0 < sum(partial.counts.values()) < sum(full.counts.values())
    proc = run_cli("recover", str(cut))
    assert proc.returncode == 0, proc.stderr
    rebuilt = tmp_path / "cut_recovered"
    with Reader(rebuilt) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        assert sum(1 for _ in r.messages()) == sum(counts.values())
    assert counts["/reference_pose"] == len(partial.reference)
    assert f"recovered {sum(counts.values())} messages" in proc.stdout
    # the recovered bag has its windows back in the metadata and analyses like any bag
    assert "vs6577_windows" in (rebuilt / "metadata.yaml").read_text()
    analyze.analyse(bags.load(rebuilt), lag=False)


def test_bulk_decoding_equals_rosbags_on_every_message(tmp_path):
    from vs6577_eval.bag.rosbag2_write import TYPESTORE

    bag = _bag(tmp_path / "b", noise=1e-4)
    data = bags.load(bag)
    with Reader(bag) as r:
        ref = [
            TYPESTORE.deserialize_cdr(raw, c.msgtype)
            for c, _, raw in r.messages(connections=[c for c in r.connections if c.topic == "/reference_pose"])
        ]
        js = [
            TYPESTORE.deserialize_cdr(raw, c.msgtype)
            for c, _, raw in r.messages(connections=[c for c in r.connections if c.topic == "/joint_states"])
        ]
    ref.sort(key=lambda m: (m.header.stamp.sec, m.header.stamp.nanosec))
    assert len(ref) == len(data.reference)
    for k, m in enumerate(ref):
        p, o = m.pose.position, m.pose.orientation
        assert data.reference.t[k] == m.header.stamp.sec * NS + m.header.stamp.nanosec
        assert tuple(data.reference.v[k]) == (p.x, p.y, p.z, o.x, o.y, o.z, o.w)
    js.sort(key=lambda m: (m.header.stamp.sec, m.header.stamp.nanosec))
    assert np.array_equal(np.array([m.position for m in js]), data.joints.v)
