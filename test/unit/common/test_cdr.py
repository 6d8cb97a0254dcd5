"""The nodes' CDR fast paths against rosbags' (independent) serialiser: writers, the cached joint reader."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vs6577_common import cdr
from vs6577_eval.bag.rosbag2_write import TYPESTORE

NAMES = [f"joint_{i}" for i in range(1, 7)]


def _ros(raw: bytes, kind: str):
    return TYPESTORE.deserialize_cdr(raw, kind)


@pytest.mark.parametrize("frame", ["", "base_link", "a_frame_of_odd_length"])
def test_writers_write_what_rosbags_reads(rng, frame):
    js = cdr.JointStateWriter(NAMES, velocities=True, frame_id=frame)
    js_pos = cdr.JointStateWriter(NAMES, frame_id=frame)
    pose = cdr.PoseStampedWriter(frame)
    for _ in range(50):
        t = int(rng.integers(0, 2**31 - 1)) * 1_000_000_000 + int(rng.integers(0, 1_000_000_000))  # int32 sec
        q, v, p = rng.normal(size=6), rng.normal(size=6), rng.normal(size=7)
        m = _ros(js.pack(t, q.tolist(), v.tolist()), "sensor_msgs/msg/JointState")
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == divmod(t, 1_000_000_000)
        assert m.header.frame_id == frame and list(m.name) == NAMES
        assert np.array_equal(m.position, q) and np.array_equal(m.velocity, v) and len(m.effort) == 0
        m = _ros(js_pos.pack(t, q.tolist()), "sensor_msgs/msg/JointState")
        assert np.array_equal(m.position, q) and len(m.velocity) == 0
        m = _ros(pose.pack(t, p.tolist()), "geometry_msgs/msg/PoseStamped")
        assert m.header.frame_id == frame and m.header.stamp.nanosec == t % 1_000_000_000
        got = [m.pose.position.x, m.pose.position.y, m.pose.position.z]
        got += [m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w]
        assert got == p.tolist()
        # and the one-off packers agree byte for byte
        assert js.pack(t, q.tolist(), v.tolist()) == cdr.pack_joint_state(t, NAMES, q.tolist(), v.tolist(), frame)


@pytest.mark.parametrize("frame", ["", "base_link", "a_frame_of_odd_length"])
def test_packing_many_rows_equals_packing_each(rng, frame):
    n = 200
    t = rng.integers(0, 2**31 - 1, n) * 1_000_000_000 + rng.integers(0, 1_000_000_000, n)
    q, v, p, e = rng.normal(size=(n, 6)), rng.normal(size=(n, 6)), rng.normal(size=(n, 7)), rng.normal(size=(n, 3))
    js = cdr.JointStateWriter(NAMES, velocities=True, frame_id=frame)
    assert js.pack_many(t, q, v) == [js.pack(int(a), b.tolist(), c.tolist()) for a, b, c in zip(t, q, v)]
    js_pos = cdr.JointStateWriter(NAMES, frame_id=frame)
    assert js_pos.pack_many(t, q) == [cdr.pack_joint_state(int(a), NAMES, b.tolist(), (), frame) for a, b in zip(t, q)]
    pose = cdr.PoseStampedWriter(frame)
    assert pose.pack_many(t, p) == [cdr.pack_pose_stamped(int(a), tuple(b), frame) for a, b in zip(t, p)]
    vec = cdr.Vector3StampedWriter(frame)
    assert vec.pack_many(t, e) == [cdr.pack_vector3_stamped(int(a), tuple(b), frame) for a, b in zip(t, e)]
    m = _ros(vec.pack_many(t[:1], e[:1])[0], "geometry_msgs/msg/Vector3Stamped")
    assert [m.vector.x, m.vector.y, m.vector.z] == e[0].tolist() and m.header.frame_id == frame
    with pytest.raises(ValueError, match="2 runs of values expected"):
        js.pack_many(t, q)
    with pytest.raises(ValueError, match="rows of 6 values expected"):
        js_pos.pack_many(t, q[:, :5])


def test_the_cached_joint_reader_follows_name_changes_and_refuses_garbage():
    read = cdr.JointPositions()
    order = [NAMES, NAMES[::-1], NAMES, ["a", "b"]]
    for k, names in enumerate(order * 3):
        pos = [0.1 * k + j for j in range(len(names))]
        raw = cdr.pack_joint_state(1000 + k, names, pos, [0.0] * len(names), frame_id="f" * k)
        t, got_names, got = read(raw)
        assert (t, got_names, list(got)) == (1000 + k, names, pos)
        assert cdr.joint_state(raw)[1:3] == (names, tuple(pos))
    names_obj = read(cdr.pack_joint_state(1, NAMES, [0.0] * 6))[1]
    assert read(cdr.pack_joint_state(2, NAMES, [1.0] * 6))[1] is names_obj  # the cached list, not a new one
    whole = cdr.pack_joint_state(3, NAMES, [2.0] * 6)
    with pytest.raises(cdr.CdrError):
        read(whole[:-30])  # the positions cut off
    with pytest.raises(cdr.CdrError):
        read(b"\x01\x00" + whole[2:])  # big-endian header: not what rmw writes


def test_joint_stream_orders_by_name_and_says_what_is_wrong():
    from vs6577_kinematics.nodes.arm import JointStream

    read = JointStream()
    q = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    t, got, why = read(cdr.pack_joint_state(5, NAMES, q))
    assert (t, list(got), why) == (5, q, "")
    t, got, why = read(cdr.pack_joint_state(6, NAMES[::-1], q[::-1]))
    assert (t, list(got), why) == (6, q, "")
    t, got, why = read(cdr.pack_joint_state(7, NAMES[:5], q[:5]))
    assert got is None and "missing ['joint_6']" in why
    t, got, why = read(cdr.pack_joint_state(8, NAMES, q[:5]))
    assert got is None and "6 names but 5 positions" in why
    t, got, why = read(cdr.pack_joint_state(9, NAMES, [math.nan, *q[1:]]))
    assert got is None and "NaN" in why
    t, got, why = read(cdr.pack_joint_state(10, NAMES, [1e308, 1e308, 0, 0, 0, 0]))  # huge but finite
    assert list(got) == [1e308, 1e308, 0, 0, 0, 0] and why == ""


def test_joint_log_keeps_arrival_order_across_layouts_and_refuses_what_it_cannot_read(rng):
    from vs6577_eval.bag.joint_log import JointLog

    log = JointLog()
    want_t, want_q, want_rx = [], [], []
    layouts = [(NAMES, ""), (NAMES[::-1], ""), (NAMES, "base_link"), (NAMES, "")]  # the 1st comes back
    for k in range(200):
        names, frame = layouts[(k // 7) % len(layouts)]
        q = rng.uniform(-3, 3, 6)
        in_msg = q if names == NAMES else q[::-1]
        raw = cdr.pack_joint_state(10**9 + k, names, list(in_msg), [0.5] * 6, frame_id=frame)
        assert log.add(raw, 5 * 10**9 + k) == ""
        want_t.append(10**9 + k)
        want_q.append(q)
        want_rx.append(5 * 10**9 + k)
    # refused as they come, with the reason; not kept
    assert "missing ['joint_6']" in log.add(cdr.pack_joint_state(1, NAMES[:5], [0.0] * 5), 1)
    assert "6 names but 5 positions" in log.add(cdr.pack_joint_state(1, NAMES, [0.0] * 5), 1)
    whole = cdr.pack_joint_state(3, NAMES, [2.0] * 6)
    assert log.add(whole[:-30], 1) != ""
    # same size and names as the kept ones, a NaN inside: kept now, dropped (and counted) when decoded
    assert log.add(cdr.pack_joint_state(7, NAMES, [math.nan, 0, 0, 0, 0, 0], [0.5] * 6), 9) == ""
    assert len(log) == 201
    got = log.decode()
    assert got.stamps.tolist() == want_t and got.received.tolist() == want_rx
    np.testing.assert_array_equal(got.positions, np.array(want_q))
    assert got.non_finite == 1
    assert log.decode() is got  # cached until the next message
    log.add(whole, 10)
    assert log.decode().stamps.tolist() == [*want_t, 3]
