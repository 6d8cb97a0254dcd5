"""Which MCAP reader `vs6577 analyze` should use: ours (bag/mcap_index.py) or the `mcap` library.

    .venv/bin/python benchmarks/mcap_reader.py [--repeat 3]

On the paper-length bag (~2.2 M messages, written once into $VS6577_BENCH_DIR or the temp dir)
each reader produces the same thing analysis needs: every topic's messages with their log
times, the four streams decoded in bulk to stamps and values. Variants:
  ours          mcap_index.scan (mapped file, chunk CRCs checked, message index + numpy gather)
  mcap_records  mcap.StreamReader(validate_crcs=True), one Message record at a time
  mcap_chunks   mcap.StreamReader(emit_chunks=True, validate_crcs=True): chunk and message
                index records from the library, the same numpy gather as ours
Each runs in its own process (peak RSS is that process's). Prints one JSON line per figure.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
from common import paper_bag

from vs6577_common.topics import JOINT_STATE, POSE_STAMPED
from vs6577_eval.bag import bulk, mcap_index

VARIANTS = ("ours", "mcap_records", "mcap_chunks")


def decode(topics: dict[str, tuple[str, np.ndarray, list[bytes] | np.ndarray]]) -> int:
    """Bulk-decode the stream topics as analysis does; returns the number of messages decoded."""
    n = 0
    for msgtype, _, msgs in topics.values():
        if msgtype == POSE_STAMPED:
            ts, _v = bulk.pose_block(msgs) if isinstance(msgs, np.ndarray) else bulk.pose_stamped(msgs)
        elif msgtype == JOINT_STATE:
            ts, _v, _names = bulk.joint_block(msgs) if isinstance(msgs, np.ndarray) else bulk.joint_state(msgs)
        else:
            continue
        n += len(ts)
    return n


def read_ours(path: Path) -> dict[str, tuple[str, np.ndarray, list[bytes] | np.ndarray]]:
    sc = mcap_index.scan(path)
    return {
        t: (top.channel.msgtype, top.log_time, top.block if top.block is not None else top.raw())
        for t, top in sc.topics.items()
    }


def read_mcap_records(path: Path) -> dict[str, tuple[str, np.ndarray, list[bytes] | np.ndarray]]:
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    data: dict[int, list[bytes]] = {}
    times: dict[int, list[int]] = {}
    with open(path, "rb") as f:
        for rec in StreamReader(f, validate_crcs=True).records:
            if isinstance(rec, Message):
                data[rec.channel_id].append(rec.data)
                times[rec.channel_id].append(rec.log_time)
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel):
                channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
                data.setdefault(rec.id, [])
                times.setdefault(rec.id, [])
    return {topic: (kind, np.array(times[c], np.int64), data[c]) for c, (topic, kind) in channels.items()}


def read_mcap_chunks(path: Path) -> dict[str, tuple[str, np.ndarray, list[bytes] | np.ndarray]]:
    from mcap.records import Channel, Chunk, MessageIndex, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    parts: dict[int, list[tuple[np.ndarray, np.ndarray | list[bytes]]]] = {}
    records: np.ndarray | None = None
    with open(path, "rb") as f:
        for rec in StreamReader(f, emit_chunks=True, validate_crcs=True).records:
            if isinstance(rec, Chunk):
                if rec.compression:
                    raise SystemExit(f"compressed chunks ({rec.compression}) are not part of this benchmark")
                if rec.uncompressed_crc and zlib.crc32(rec.data) != rec.uncompressed_crc:
                    raise SystemExit("CRC mismatch")
                records = np.frombuffer(rec.data, dtype=np.uint8)
            elif isinstance(rec, MessageIndex) and records is not None:
                idx = np.array(rec.records, dtype=np.int64).reshape(-1, 2)
                parts.setdefault(rec.channel_id, []).append((idx[:, 0], mcap_index.gather(records, idx[:, 1])))
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel):
                channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
    out: dict[str, tuple[str, np.ndarray, list[bytes] | np.ndarray]] = {}
    for c, (topic, kind) in channels.items():
        got = parts.get(c, [])
        blocks = [b for _, b in got]
        arrays = [b for b in blocks if isinstance(b, np.ndarray)]
        msgs: list[bytes] | np.ndarray
        if got and len(arrays) == len(blocks) and len({b.shape[1] for b in arrays}) == 1:
            msgs = np.concatenate(arrays)
        else:
            msgs = [r.tobytes() if isinstance(r, np.ndarray) else r for b in blocks for r in b]
        out[topic] = (kind, np.concatenate([t for t, _ in got]) if got else np.zeros(0, np.int64), msgs)
    return out


READERS = {"ours": read_ours, "mcap_records": read_mcap_records, "mcap_chunks": read_mcap_chunks}


def child(variant: str, path: Path, repeat: int) -> None:
    best = float("inf")
    n = 0
    counts: dict[str, int] = {}
    for _ in range(repeat):
        t0 = time.perf_counter()
        topics = READERS[variant](path)
        n = decode(topics)
        best = min(best, time.perf_counter() - t0)
        counts = {t: len(v[1]) for t, v in topics.items()}
    # VmHWM: this process image's peak (ru_maxrss would carry the parent's over fork + exec)
    hwm = next(line for line in Path("/proc/self/status").read_text().splitlines() if line.startswith("VmHWM:"))
    rss_mb = int(hwm.split()[1]) / 1024
    print(json.dumps({"variant": variant, "seconds": best, "decoded": n, "counts": counts, "peak_rss_mb": rss_mb}))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--child", choices=VARIANTS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    path = next(paper_bag().glob("*.mcap"))
    if args.child:
        child(args.child, path, args.repeat)
        return 0
    size_mb = path.stat().st_size / 1e6
    results = {}
    for v in VARIANTS:
        cmd = [sys.executable, __file__, "--child", v, "--repeat", str(args.repeat)]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
        results[v] = json.loads(proc.stdout.strip().splitlines()[-1])
    first = results["ours"]["counts"]
    for v, r in results.items():
        same = r["counts"] == first
        row = {"name": f"mcap_read_{v}", "value": round(r["seconds"], 3), "unit": "s", "file_mb": round(size_mb, 1)}
        row |= {"messages": sum(r["counts"].values()), "decoded": r["decoded"], "same_counts_as_ours": same}
        print(json.dumps(row | {"peak_rss_mb": round(r["peak_rss_mb"])}))
    for v in VARIANTS[1:]:
        ratio = results[v]["seconds"] / results["ours"]["seconds"]
        print(json.dumps({"name": f"mcap_read_{v}_over_ours", "value": round(ratio, 2), "unit": "x"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
