"""A SIGKILLed evaluator: its bag is analysable as it is and `recover` rebuilds it whole."""

from __future__ import annotations

import json
import signal
import time

import pytest

from vs6577_eval import analyze
from vs6577_eval import bag as bags

NS = 1_000_000_000


def test_recovery_after_sigkill_of_the_evaluator(ros, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import String

    from vs6577_common.nodes.qos import LATCHED_QOS, STREAM_QOS

    _, procs, probe = ros
    bag = tmp_path / "bag"
    procs.start("rmse_evaluator", "vs6577_eval.nodes.evaluator", bag_path=str(bag), report_dir=str(tmp_path))
    ref = probe.node.create_publisher(PoseStamped, "reference_pose", STREAM_QOS)
    fk = probe.node.create_publisher(PoseStamped, "fk_pose", STREAM_QOS)
    win = probe.node.create_publisher(String, "trajectory_windows", LATCHED_QOS)
    probe.spin_until(lambda: ref.get_subscription_count() and fk.get_subscription_count(), 20, "the evaluator")
    probe.spin_for(0.5)
    t0 = time.time_ns()
    win.publish(String(data=json.dumps({"windows_ns": {"circle": [t0, t0 + 60 * NS]}})))
    sent = 0
    m = PoseStamped()
    m.header.frame_id = "base_link"
    for i in range(12000):  # 12 s of two 1 kHz streams: several 1 MB chunks
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t0 + i * 1_000_000, NS)
        m.pose.position.x = 0.3 + 1e-6 * i
        ref.publish(m)
        m.pose.position.x += 0.001
        fk.publish(m)
        sent += 1
        if i % 200 == 0:
            probe.spin_for(0.001)
    probe.spin_for(1.0)
    assert procs.stop("rmse_evaluator", signal.SIGKILL) == -signal.SIGKILL
    assert not (bag / "metadata.yaml").exists()  # killed: no metadata, no index
    killed = analyze.analyse(bags.load(bag), lag=False)  # analysable as it is, too
    assert killed["run"]["interrupted"] and not killed["run"]["valid"]
    assert 0 < killed["phases"]["circle"]["n"] <= sent
    dest, counts, sc = bags.recover(bag)
    assert not sc.complete
    assert 0 < counts["/reference_pose"] <= sent and counts["/reference_pose"] > sent / 3
    data = bags.load(dest)
    rep = analyze.analyse(data, lag=False)
    assert rep["phases"]["circle"]["rmse_m"]["x"] == pytest.approx(0.001, abs=1e-9)
    assert rep["phases"]["circle"]["n"] == killed["phases"]["circle"]["n"]
    # the phase windows the evaluator recorded before it was killed come back with the data
    assert data.windows_ns["circle"] == (t0, t0 + 60 * NS)
