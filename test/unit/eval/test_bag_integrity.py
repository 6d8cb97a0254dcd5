"""Bags that cannot lie: damaged chunks, indexes and metadata, truncated and recovered bags."""

from __future__ import annotations

import shutil
import struct
import zlib

import pytest
from conftest import BRIEF, run_cli

from vs6577_eval import analyze
from vs6577_eval import bag as bags
from vs6577_eval.bag import synth


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    return synth.paper_bag(tmp_path_factory.mktemp("integrity") / "bag", profile=BRIEF)


def records(data: bytes):
    """(opcode, start, body start, end) of each top-level MCAP record."""
    pos = 8
    while pos + 9 <= len(data):
        op = data[pos]
        (n,) = struct.unpack_from("<Q", data, pos + 1)
        yield op, pos, pos + 9, pos + 9 + n
        pos += 9 + n


def mcap_of(path):
    return next(path.glob("*.mcap"))


def copy(bag, tmp_path, name="copy"):
    dest = tmp_path / name
    shutil.copytree(bag, dest)
    return dest


def test_chunks_carry_a_crc_that_matches(bag):
    data = mcap_of(bag).read_bytes()
    chunks = [(b, e) for op, _, b, e in records(data) if op == 0x06]
    assert len(chunks) > 5
    for b, _ in chunks:
        (usize,) = struct.unpack_from("<Q", data, b + 16)
        (crc,) = struct.unpack_from("<I", data, b + 24)
        (clen,) = struct.unpack_from("<I", data, b + 28)
        off = b + 32 + clen
        (rlen,) = struct.unpack_from("<Q", data, off)
        assert rlen == usize and crc == zlib.crc32(data[off + 8 : off + 8 + rlen]) and crc != 0


def test_a_flipped_bit_in_message_data_is_caught_never_silently_used(bag, tmp_path):
    good = analyze.analyse(bags.load(bag), lag=False)
    assert good["run"]["valid"], good["run"]["reasons"]
    bad = copy(bag, tmp_path)
    f = mcap_of(bad)
    data = bytearray(f.read_bytes())
    chunks = [(p, b, e) for op, p, b, e in records(bytes(data)) if op == 0x06]
    pos, b, e = chunks[3]
    data[(b + e) // 2] ^= 0x10  # one bit, in the middle of a chunk's messages
    f.write_bytes(bytes(data))
    rep = analyze.analyse(bags.load(bad), lag=False)
    run = rep["run"]
    assert not run["valid"]
    assert any(r.startswith(f"bag: chunk at byte {pos} skipped (CRC mismatch") for r in run["reasons"]), run["reasons"]
    assert sum(t["lost"] for t in run["topics"].values()) > 0
    # the figures come from the intact chunks only: none is off by the damage
    assert rep["phases"]["circle"]["max_abs_m"]["3d"] <= good["phases"]["circle"]["max_abs_m"]["3d"] + 1e-12
    proc = run_cli("analyze", str(bad), "--no-plots", "--no-lag", "--quiet", "--out", str(tmp_path / "out"))
    assert proc.returncode == 0, proc.stderr
    assert f"chunk at byte {pos} skipped" in proc.stderr and "messages lost" in proc.stderr
    assert "INVALID RUN" in proc.stdout


def test_a_damaged_message_index_is_read_around(bag, tmp_path):
    good = analyze.analyse(bags.load(bag), lag=False)
    bad = copy(bag, tmp_path)
    f = mcap_of(bad)
    data = bytearray(f.read_bytes())
    idx = [b for op, _, b, _ in records(bytes(data)) if op == 0x07]
    b = idx[5]
    data[b + 6 + 8 + 5] ^= 0x40  # the offset of the first message of that index
    data[b + 6 + 16 * 3 + 2] ^= 0x01  # and a log time
    f.write_bytes(bytes(data))
    rep = analyze.analyse(bags.load(bad), lag=False)
    assert rep["phases"] == good["phases"]  # every message found by walking the chunk
    assert rep["run"]["valid"]
    proc = run_cli("analyze", str(bad), "--no-plots", "--no-lag", "--quiet", "--out", str(tmp_path / "out"))
    assert proc.returncode == 0 and "message index does not match" in proc.stderr, proc.stderr
    # an index whose length field is off
    data[b + 2] ^= 0x08
    f.write_bytes(bytes(data))
    assert analyze.analyse(bags.load(bad), lag=False)["phases"] == good["phases"]


@pytest.mark.parametrize(
    ("meta", "fragment"),
    [
        ("rosbag2_bagfile_information: [unclosed", "not valid YAML"),
        ("just a string\n", "not a rosbag2 metadata file"),
        ("rosbag2_bagfile_information:\n  storage_identifier: rosbag_v1\n", "storage_identifier 'rosbag_v1'"),
        ("rosbag2_bagfile_information:\n  storage_identifier: mcap\n  relative_file_paths: [gone.mcap]\n", "gone.mcap"),
    ],
)
def test_bad_metadata_is_one_clear_line(bag, tmp_path, meta, fragment):
    bad = copy(bag, tmp_path)
    (bad / "metadata.yaml").write_text(meta)
    proc = run_cli("analyze", str(bad), "--no-plots", "--quiet")
    assert proc.returncode == 2
    assert fragment in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_truncated_and_recovered_bags_are_analysed_with_what_they_hold(bag, tmp_path):
    cut = copy(bag, tmp_path)
    (cut / "metadata.yaml").unlink()
    f = mcap_of(cut)
    data = f.read_bytes()
    f.write_bytes(data[: int(len(data) * 0.6)])  # power lost 60 % into the file
    rep = analyze.analyse(bags.load(cut), lag=False)
    n = {p: rep["phases"][p]["n"] for p in ("transition", "circle", "return")}
    assert n["transition"] > 0 and n["circle"] > 0 and n["return"] == 0
    assert rep["phases"]["return"]["rmse_m"]["3d"] is None
    assert not rep["run"]["valid"] and rep["run"]["topics"]["reference_pose"]["lost"] > 0
    dest, _, _ = bags.recover(cut)
    again = analyze.analyse(bags.load(dest), lag=False)
    assert {p: again["phases"][p]["n"] for p in n} == n
    proc = run_cli("recover", str(cut), "--out", str(tmp_path / "again"))
    assert proc.returncode == 0 and "file cut at byte" in proc.stdout and "None" not in proc.stdout, proc.stdout


def test_metadata_names_jazzy_and_each_topics_offered_qos(bag):
    from rosbags.interfaces import QosDurability, QosReliability
    from rosbags.rosbag2 import Reader

    from vs6577_eval.bag.read import read_metadata

    info = read_metadata(bag / "metadata.yaml")
    assert info["ros_distro"] == "jazzy"
    qos = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
        for t in info["topics_with_message_count"]
    }
    assert [(q["reliability"], q["durability"], q["depth"]) for q in qos["/trajectory_phase"]] == [
        ("reliable", "transient_local", 1)
    ]
    assert [(q["reliability"], q["durability"], q["depth"]) for q in qos["/reference_pose"]] == [
        ("reliable", "volatile", 2048)
    ]
    # and rosbags reads them back as the profiles ros2 bag play would offer
    with Reader(bag) as r:
        by_topic = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    assert by_topic["/driver_status"][0].durability == QosDurability.TRANSIENT_LOCAL
    assert by_topic["/driver_status"][0].depth == 100
    assert by_topic["/joint_states"][0].reliability == QosReliability.RELIABLE


def test_rosbags_the_mcap_library_and_the_package_read_the_same_messages(bag):
    """The MCAP the package writes (its own writer, mcap_write.py) as three readers see it: rosbags,
    the mcap library with every CRC checked (chunks, data section, summary), and mcap_index."""
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    from vs6577_eval.bag import mcap_index

    with Reader(bag) as r:
        by_rosbags = sorted((c.topic, t, bytes(raw)) for c, t, raw in r.messages())
        assert r.message_count == len(by_rosbags) and r.ros_distro == "jazzy"
    with mcap_of(bag).open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        header = reader.get_header()
        by_mcap = sorted((ch.topic, m.log_time, bytes(m.data)) for _, ch, m in reader.iter_messages())
        summary = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == "ros2"
    assert summary is not None and summary.statistics.message_count == len(by_mcap)
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert all("offered_qos_profiles" in ch.metadata for ch in summary.channels.values())
    assert "ros_distro: jazzy" in meta["rosbag2"]["serialized_metadata"]
    scan = mcap_index.scan(mcap_of(bag))
    assert not scan.problems, scan.problems
    ours = sorted((t, int(ts), raw) for t, top in scan.topics.items() for ts, raw in zip(top.log_time, top.raw()))
    assert len(by_rosbags) > 10_000 and by_rosbags == by_mcap == ours


def test_a_damaged_chunk_fails_the_mcap_library_s_crc_check(bag, tmp_path):
    from mcap.reader import make_reader
    from mcap.stream_reader import CRCValidationError

    bad = copy(bag, tmp_path)
    data = bytearray(mcap_of(bad).read_bytes())
    chunk = next(b for op, _, b, _ in records(data) if op == 0x06)
    data[chunk + 200] ^= 0x01  # inside the first chunk's records
    mcap_of(bad).write_bytes(bytes(data))
    with mcap_of(bad).open("rb") as f, pytest.raises(CRCValidationError, match="Chunk"):
        list(make_reader(f, validate_crcs=True).iter_messages())


def test_a_sqlite3_bag_reads_back_through_rosbags_with_its_metadata(tmp_path):
    from rosbags.rosbag2 import Reader

    from vs6577_eval.bag.write import BagRecorder

    rec = BagRecorder(tmp_path / "db", "sqlite3", threaded=False)
    rec.add_topic("/trajectory_phase", "std_msgs/msg/String")
    rec.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    from vs6577_common import cdr

    for k, phase in enumerate(("transition", "circle", "done")):
        rec.write("/trajectory_phase", 10 + k, cdr.pack_string(phase))
    rec.set_custom("vs6577_windows", "{}")
    rec.close()
    with Reader(tmp_path / "db") as r:
        assert r.ros_distro == "jazzy" and r.message_count == 3
        conn = next(c for c in r.connections if c.topic == "/trajectory_phase")
        assert conn.ext.offered_qos_profiles[0].depth == 1 and conn.digest.startswith("RIHS01_")
        assert [cdr.string(raw) for _, _, raw in r.messages()] == ["transition", "circle", "done"]
    from vs6577_eval.bag.read import read_metadata

    info = read_metadata(tmp_path / "db" / "metadata.yaml")
    assert info["storage_identifier"] == "sqlite3" and info["custom_data"] == {"vs6577_windows": "{}"}


def test_a_cut_at_any_record_boundary_of_the_last_chunks_loses_nothing_on_disk(bag, tmp_path):
    # A kill can land among the message index records that follow a chunk: the chunk is whole on
    # disk, its index partial. Every message of every whole chunk must still be read.
    from vs6577_eval.bag import mcap_index

    data = mcap_of(bag).read_bytes()
    recs = list(records(data))
    # messages per chunk, from the complete file's own message indexes (16 bytes an entry)
    per_chunk: list[tuple[int, int]] = []  # (end of the chunk record, its messages)
    for op, _, b, e in recs:
        if op == 0x06:
            per_chunk.append((e, 0))
        elif op == 0x07 and per_chunk:
            (n,) = struct.unpack_from("<I", data, b + 2)
            end, count = per_chunk[-1]
            per_chunk[-1] = (end, count + n // 16)
    assert len(per_chunk) >= 3
    chunk_starts = [p for op, p, _, _ in recs if op == 0x06]
    first = chunk_starts[-2]
    boundaries = [p for _, p, _, _ in recs if p >= first]
    boundaries.append(recs[-1][3])  # and the end of the file
    cut = tmp_path / "cut.mcap"
    checked = 0
    for pos in boundaries:
        cut.write_bytes(data[:pos])
        on_disk = sum(n for end, n in per_chunk if end <= pos)
        got = mcap_index.scan(cut)
        assert got.messages == on_disk, (pos, got.messages, on_disk, got.problems)
        checked += 1
    # cuts inside a chunk's index records, after a whole chunk, were among them
    assert checked > 6
