"""Odd bags get messages that blame the right thing: a topic not recorded, two runs in one bag,
empty windows, a binary metadata file, a recovery that cannot be done."""

from __future__ import annotations

import json
import shutil

import pytest
from conftest import BRIEF, run_cli

from vs6577_common import cdr
from vs6577_eval import analyze
from vs6577_eval import bag as bags
from vs6577_eval.bag import mcap_index, synth
from vs6577_eval.bag.write import BagRecorder

WINDOWS = "/trajectory_windows"


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    return synth.paper_bag(tmp_path_factory.mktemp("messages") / "bag", profile=BRIEF)


def rewrite(src, dest, keep=lambda topic: True, extra=()):
    """A copy of an MCAP bag with only the topics ``keep`` accepts, plus (topic, type, time, raw) messages."""
    scan = mcap_index.scan(next(src.glob("*.mcap")))
    rec = BagRecorder(dest, "mcap", threaded=False)
    items = []
    for topic, top in scan.topics.items():
        if keep(topic):
            rec.add_topic(topic, top.channel.msgtype)
            items += [(int(t), topic, raw) for t, raw in zip(top.log_time.tolist(), top.raw())]
    for topic, msgtype, t, raw in extra:
        if topic not in scan.topics or not keep(topic):
            rec.add_topic(topic, msgtype)
        items.append((t, topic, raw))
    for t, topic, raw in sorted(items, key=lambda x: x[0]):
        rec.write(topic, t, raw)
    rec.close()
    return dest


def test_a_topic_not_recorded_is_said_to_be_not_recorded_not_lost(bag, tmp_path):
    cut = rewrite(bag, tmp_path / "nocmd", keep=lambda t: t != "/joint_command")
    run = analyze.analyse(bags.load(cut), lag=False)["run"]
    assert not run["valid"]
    assert "joint_command: not recorded (no message on it in this bag)" in run["reasons"], run["reasons"]
    assert not any("joint_command:" in r and "lost" in r for r in run["reasons"]), run["reasons"]
    proc = run_cli("analyze", cut, "--no-plots", "--no-lag", "--quiet", "--out", tmp_path / "out")
    assert "INVALID RUN: these figures may not be the arm's" in proc.stdout
    assert "computer" not in proc.stdout


def test_a_bag_holding_two_runs_is_not_a_valid_run_and_compare_says_why(bag, tmp_path):
    data = mcap_index.scan(next(bag.glob("*.mcap")))
    info = json.loads(cdr.string(data.topics[WINDOWS].raw()[-1]))
    earlier = dict(info, t0_ns=info["t0_ns"] - 60 * 10**9)
    t_first = int(data.topics[WINDOWS].log_time[0])
    two = rewrite(
        bag,
        tmp_path / "two",
        extra=[(WINDOWS, "std_msgs/msg/String", t_first - 1, cdr.pack_string(json.dumps(earlier)))],
    )
    data2 = bags.load(two)
    assert data2.runs == 2
    run = analyze.analyse(data2, lag=False)["run"]
    assert not run["valid"]
    assert any("it holds 2 runs" in r and "record one run per bag" in r for r in run["reasons"]), run["reasons"]
    proc = run_cli("compare", bag, two, "--no-plots", "--quiet", "--out", tmp_path / "cmp")
    assert proc.returncode == 2 and "holds 2 runs: compare, AT and RT need one run per bag" in proc.stderr, proc.stderr


def test_empty_windows_and_a_binary_metadata_file_are_one_clear_line(bag, tmp_path):
    data = mcap_index.scan(next(bag.glob("*.mcap")))
    info = json.loads(cdr.string(data.topics[WINDOWS].raw()[-1]))
    empty = rewrite(
        bag,
        tmp_path / "empty",
        keep=lambda t: t != WINDOWS,
        extra=[(WINDOWS, "std_msgs/msg/String", int(data.topics[WINDOWS].log_time[0]),
                cdr.pack_string(json.dumps(dict(info, windows_ns={}))))],
    )  # fmt: skip
    (empty / "metadata.yaml").unlink()  # its custom data would hold the windows too
    proc = run_cli("analyze", empty, "--no-plots", "--quiet")
    assert proc.returncode == 2 and "holds no windows" in proc.stderr and "min()" not in proc.stderr, proc.stderr
    binary = tmp_path / "binary"
    shutil.copytree(bag, binary)
    (binary / "metadata.yaml").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    proc = run_cli("analyze", binary, "--no-plots", "--quiet")
    assert proc.returncode == 2 and f"{binary / 'metadata.yaml'}: not a text file" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_a_recovery_that_cannot_be_done_leaves_nothing_behind(tmp_path):
    # every topic of a type the standard set does not know: refused, and no half-made bag blocks a rerun
    from mcap.writer import Writer

    src = tmp_path / "src"
    src.mkdir()
    with open(src / "src.mcap", "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(name="my_msgs/msg/Thing", encoding="ros2msg", data=b"int32 x")
        cid = w.register_channel(topic="/thing", message_encoding="cdr", schema_id=sid)
        for k in range(100):
            w.add_message(cid, log_time=10**9 + k, publish_time=10**9 + k, data=b"\x00\x01\x00\x00" + bytes(4))
        w.finish()
    for _ in range(2):
        proc = run_cli("recover", src, "--out", tmp_path / "rec")
        assert proc.returncode == 2, proc.stdout + proc.stderr
        assert "unknown to ROS 2 Jazzy's standard set (/thing (my_msgs/msg/Thing))" in proc.stderr, proc.stderr
        assert "exists already" not in proc.stderr
        assert not (tmp_path / "rec").exists()
