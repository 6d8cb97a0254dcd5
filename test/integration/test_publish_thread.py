"""publish_thread: a publish that waits inside Fast DDS holds off no other thread of the process.

A reliable KEEP_ALL writer whose reader has stopped (a node process under SIGSTOP) keeps every
sample until it is acknowledged; once Fast DDS's 5000 are kept, each publish waits its 100 ms
max_blocking_time inside rcl and fails. That is a publish waiting in the middleware on demand.
"""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from vs6577_common import cdr
from vs6577_common.nodes.publish_thread import PublishThread, publish_unlocked
from vs6577_common.topics import JOINT_STATES, NODES
from vs6577_kinematics.model import JOINT_NAMES

KEEP_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
WRITER = cdr.JointStateWriter(JOINT_NAMES, velocities=True)


def _blocked_publisher(procs, probe):
    """A publisher on joint_states whose one reader (fk_publisher's process) is stopped, with as
    many samples kept as Fast DDS keeps: its next publish waits inside rcl. And the reader."""
    reader = procs.start("fk_publisher", NODES["fk_publisher"])
    pub = probe.node.create_publisher(JointState, JOINT_STATES, KEEP_ALL)
    probe.spin_until(lambda: pub.get_subscription_count() >= 1, 30.0, "fk_publisher matched")
    probe.spin_for(0.5)
    os.kill(reader.pid, signal.SIGSTOP)
    data = WRITER.pack(1, [0.0] * 6, [0.0] * 6)
    for _ in range(20_000):
        t = time.monotonic()
        try:
            publish_unlocked(pub, data)
        except RuntimeError:
            break
        if time.monotonic() - t > 0.05:
            break
    else:
        pytest.fail("20000 publishes to a stopped reader never waited: the history is not bounded as assumed")
    return pub, reader, data


def _others_ran_during(publish) -> tuple[float, int]:
    """How long ``publish()`` took on a thread of its own, and how many times this thread ran
    Python meanwhile (ticks at least 10 ms inside the publish's start and end)."""
    span: list[float] = []

    def run() -> None:
        span.append(time.monotonic())
        try:
            publish()
        except Exception:  # the wait's end: rcl fails the publish
            pass
        span.append(time.monotonic())

    ticks: list[float] = []
    th = threading.Thread(target=run)
    th.start()
    while th.is_alive():
        ticks.append(time.monotonic())
        time.sleep(0.001)
    th.join()
    start, end = span
    return end - start, sum(start + 0.01 < t < end - 0.01 for t in ticks)


def test_a_publish_waiting_in_fast_dds_holds_off_no_other_thread(ros):
    _, procs, probe = ros
    pub, reader, data = _blocked_publisher(procs, probe)
    try:
        # the control: rclpy's own publish holds the GIL while it waits, so nothing else runs
        took, ran = _others_ran_during(lambda: pub.publish(data))
        assert took > 0.05, f"rclpy's publish did not wait ({1e3 * took:.1f} ms): the setup is wrong"
        assert ran == 0, f"this thread ran {ran} times during rclpy's publish: rclpy released the GIL"
        took, ran = _others_ran_during(lambda: publish_unlocked(pub, data))
        assert took > 0.05, f"publish_unlocked did not wait ({1e3 * took:.1f} ms)"
        assert ran >= 1, "this thread never ran while publish_unlocked waited: it held the GIL"
    finally:
        os.kill(reader.pid, signal.SIGCONT)


def test_the_publish_thread_publishes_in_order_reports_a_refusal_and_goes_on(ros):
    probe = ros[2]
    got: list[JointState] = []
    probe.node.create_subscription(JointState, "publish_thread_check", got.append, KEEP_ALL)
    pub = probe.node.create_publisher(JointState, "publish_thread_check", KEEP_ALL)
    probe.spin_until(lambda: pub.get_subscription_count() >= 1, 30.0, "the probe's own subscription matched")
    errors: list[str] = []
    started = threading.Event()
    thread = PublishThread(pub, "check", on_start=started.set, on_error=errors.append)
    for k in range(200):
        thread.put(WRITER.pack(k, [k * 0.001] * 6, [0.0] * 6))
    thread.close()
    assert started.is_set() and thread.published == 200 and thread.failed == 0
    probe.spin_until(lambda: len(got) >= 200, 30.0, "200 joint states")
    assert [m.header.stamp.nanosec for m in got[:200]] == list(range(200))
    assert got[57].position.tolist() == [0.057] * 6 and got[57].name == list(JOINT_NAMES)

    pub.destroy()  # rclpy refuses a destroyed publisher: reported, and the thread goes on
    thread = PublishThread(pub, "check", on_error=errors.append)
    thread.put(WRITER.pack(1, [0.0] * 6, [0.0] * 6))
    thread.put(WRITER.pack(2, [0.0] * 6, [0.0] * 6))
    thread.close()
    assert thread.failed == 2 and thread.published == 0 and len(errors) == 2, errors
    assert "InvalidHandle" in errors[0] or "destroyed" in errors[0], errors[0]
