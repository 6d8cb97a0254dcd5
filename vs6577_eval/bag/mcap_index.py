"""A fast, forgiving MCAP reader: whole topics as numpy blocks, and what a killed writer left.

Reading message by message costs ~5 us each in Python (8.6 s for a 1.8 M-message
bag through rosbags). MCAP chunks carry a message index per channel (log time and
offset of every message), so the messages of a topic can be cut out of a chunk
with one numpy gather. The scan walks the top-level records in order and stops
cleanly at the first incomplete one, which is what recovery after SIGKILL needs.
"""

from __future__ import annotations

import mmap
import os
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX, OP_DATA_END = (
    0x01,
    0x02,
    0x03,
    0x04,
    0x05,
    0x06,
    0x07,
    0x0F,
)
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")


class McapError(ValueError):
    """Not an MCAP file, or a record that contradicts itself."""


@dataclass
class Channel:
    id: int
    topic: str
    msgtype: str
    encoding: str


@dataclass
class Topic:
    """All messages of one channel: log times (N,), and the data either as an (N, size) block or a list."""

    channel: Channel
    log_time: np.ndarray
    block: np.ndarray | None = None
    items: list[bytes] | None = None

    def __len__(self) -> int:
        return int(self.log_time.shape[0])

    def raw(self) -> list[bytes]:
        if self.items is not None:
            return self.items
        assert self.block is not None
        return [r.tobytes() for r in self.block]


@dataclass
class Scan:
    channels: dict[int, Channel] = field(default_factory=dict)
    topics: dict[str, Topic] = field(default_factory=dict)
    complete: bool = False  # the footer was reached
    chunks: int = 0
    truncated_at: int | None = None  # byte offset of the first incomplete record
    messages: int = 0
    # what could not be trusted and was read another way or left out, one line each;
    # `skipped` holds the lines of the chunks left out (their messages are lost)
    problems: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)


@dataclass
class _Chunk:
    pos: int  # byte offset of the chunk record in the file
    records: np.ndarray | None  # None: the chunk failed its CRC or could not be decompressed
    index: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    index_damaged: bool = False  # a message index record that cannot be one: walk the records
    why: str = ""


def _string(buf: memoryview, off: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, off)
    return bytes(buf[off + 4 : off + 4 + n]).decode("utf-8"), off + 4 + n


def _schema_or_channel(op: int, body: memoryview, schemas: dict[int, str], channels: dict[int, Channel]) -> None:
    if op == OP_SCHEMA:
        (sid,) = _U16.unpack_from(body, 0)
        name, _ = _string(body, 2)
        schemas[sid] = name
    elif op == OP_CHANNEL:
        (cid,) = _U16.unpack_from(body, 0)
        (sid,) = _U16.unpack_from(body, 2)
        topic, off = _string(body, 4)
        enc, _ = _string(body, off)
        channels[cid] = Channel(cid, topic, schemas.get(sid, ""), enc)


def _decompress(kind: str, data: bytes) -> bytes:
    if kind == "":
        return data
    if kind == "zstd":
        try:
            from compression import zstd
        except ImportError:
            from backports import zstd
        return zstd.decompress(data)
    if kind == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise McapError(f"chunk compression {kind!r} is not supported (none, zstd, lz4 are)")


def scan(path: Path, progress: Callable[[int, int], None] | None = None) -> Scan:
    """Read every complete chunk of an MCAP file (one written by any MCAP writer with message indexes).

    The file is mapped, not read: only one chunk's records at a time are copied out (and the
    gathered messages kept), so a bag larger than the memory left still reads.
    """
    with open(path, "rb") as f:
        if os.fstat(f.fileno()).st_size < len(MAGIC):
            raise McapError(f"{path}: not an MCAP file (shorter than its magic)")
        data = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    view = memoryview(data)
    try:
        return _scan(path, data, view, progress)
    finally:
        try:
            view.release()
            data.close()
        except BufferError:  # a traceback still holds a slice of the map: it closes when that goes
            pass


# long: one walk over the file's records, which a killed writer can end anywhere
def _scan(path: Path, data: mmap.mmap, view: memoryview, progress: Callable[[int, int], None] | None) -> Scan:
    if not data[: len(MAGIC)] == MAGIC:
        raise McapError(f"{path}: not an MCAP file (bad magic)")
    res = Scan()
    schemas: dict[int, str] = {}
    per_channel: dict[int, list[tuple[np.ndarray, np.ndarray | list[bytes]]]] = {}
    pos = len(MAGIC)
    chunk: _Chunk | None = None

    def skip(ch: _Chunk, why: str) -> None:
        lost = {
            res.channels[c].topic if c in res.channels else f"channel {c}": len(t) for c, (t, _) in ch.index.items()
        }
        detail = ", ".join(f"{t} {k}" for t, k in sorted(lost.items())) or "count unknown"
        line = f"chunk at byte {ch.pos} skipped ({why}): {sum(lost.values())} messages lost ({detail})"
        res.problems.append(line)
        res.skipped.append(line)

    def finish_chunk() -> None:
        nonlocal chunk
        if chunk is None:
            return
        ch, chunk = chunk, None
        if ch.records is None:
            skip(ch, ch.why)
            return
        records, index = ch.records, ch.index
        try:
            if ch.index_damaged or (index and not _index_fits(records, index)):
                res.problems.append(
                    f"chunk at byte {ch.pos}: its message index does not match its records; read by walking the chunk"
                )
                index = {}
            if index and not _read_gaps(records, index, schemas, res.channels):
                # A message between the indexed ones: the index is partial (the file was cut among
                # the index records that follow the chunk), and trusting it would drop the rest.
                res.problems.append(
                    f"chunk at byte {ch.pos}: its message index is incomplete; read by walking the chunk"
                )
                index = {}
            if not index:  # no (usable) message indexes: walk the records
                index = _index_by_walking(records, schemas, res.channels)
            gathered = [(cid, times, gather(records, offsets)) for cid, (times, offsets) in index.items()]
        except (struct.error, IndexError, ValueError) as exc:
            skip(ch, f"unreadable records: {exc}")
            return
        for cid, times, block in gathered:
            per_channel.setdefault(cid, []).append((times, block))

    n_total = len(data)
    while pos + 9 <= n_total:
        op = data[pos]
        (length,) = _U64.unpack_from(view, pos + 1)
        body_start = pos + 9
        end = body_start + length
        if end > n_total:
            res.truncated_at = pos
            break
        body = view[body_start:end]
        if op == OP_CHUNK:
            finish_chunk()
            chunk = _open_chunk(pos, body)
            res.chunks += 1
        elif op == OP_MESSAGE_INDEX and chunk is not None:
            (cid,) = _U16.unpack_from(body, 0)
            (n,) = _U32.unpack_from(body, 2)
            if n % 16 or 6 + n > len(body):
                chunk.index_damaged = True
            else:
                pairs = np.frombuffer(body[6 : 6 + n], dtype="<u8").reshape(-1, 2)
                chunk.index[cid] = (pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64))
        elif op in (OP_SCHEMA, OP_CHANNEL):
            _schema_or_channel(op, body, schemas, res.channels)
        elif op == OP_DATA_END:
            finish_chunk()
        elif op == OP_FOOTER:
            finish_chunk()
            res.complete = True
            break
        if progress is not None:
            progress(end, n_total)
        pos = end
    finish_chunk()
    for cid, parts in per_channel.items():
        ch = res.channels.get(cid)
        if ch is None:
            continue
        times = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, np.int64)
        blocks = [p[1] for p in parts]
        arrays = [b for b in blocks if isinstance(b, np.ndarray)]
        if len(arrays) == len(blocks) and len({b.shape[1] for b in arrays}) == 1:
            top = Topic(ch, times, block=np.concatenate(arrays))
        else:
            items: list[bytes] = []
            for b in blocks:
                items.extend(b if isinstance(b, list) else [r.tobytes() for r in b])
            top = Topic(ch, times, items=items)
        res.topics[ch.topic] = top
        res.messages += len(top)
    return res


def _open_chunk(pos: int, body: memoryview) -> _Chunk:
    """The chunk's records, decompressed and checked against its CRC (0 = the writer wrote none)."""
    (usize,) = _U64.unpack_from(body, 16)
    (crc,) = _U32.unpack_from(body, 24)
    kind, off = _string(body, 28)
    (rlen,) = _U64.unpack_from(body, off)
    if off + 8 + rlen > len(body):
        return _Chunk(pos, None, why=f"it claims {rlen} bytes of records but holds fewer")
    try:
        raw = _decompress(kind, bytes(body[off + 8 : off + 8 + rlen]))
    except McapError:
        raise
    except Exception as exc:  # zstd/lz4 raise their own types for damaged data
        return _Chunk(pos, None, why=f"{kind} decompression failed: {exc}")
    if len(raw) != usize:
        return _Chunk(pos, None, why=f"{len(raw)} bytes of records, the header says {usize}")
    if crc and zlib.crc32(raw) != crc:
        return _Chunk(pos, None, why="CRC mismatch: its data was damaged")
    return _Chunk(pos, np.frombuffer(raw, dtype=np.uint8))


def _index_fits(records: np.ndarray, index: dict[int, tuple[np.ndarray, np.ndarray]]) -> bool:
    """Every indexed offset starts a message record of that channel, with that log time, inside the chunk."""
    for cid, (times, offsets) in index.items():
        if offsets.size == 0:
            continue
        if offsets.min() < 0 or offsets.max() + 31 > records.size:
            return False
        if not np.all(records[offsets] == OP_MESSAGE):
            return False
        chan = records[offsets[:, None] + np.array([9, 10])].astype(np.int64)
        if not np.all(chan[:, 0] + 256 * chan[:, 1] == cid):
            return False
        if not np.array_equal(_u64_at(records, offsets + 15), times):
            return False
        ends = offsets + 9 + _u64_at(records, offsets + 1)
        if ends.max() > records.size:
            return False
    return True


def gather(records: np.ndarray, offsets: np.ndarray) -> np.ndarray | list[bytes]:
    """The data of the message records at ``offsets``: an (N, size) block when all sizes are equal."""
    if offsets.size == 0:
        return np.zeros((0, 0), np.uint8)
    lens = _u64_at(records, offsets + 1)  # record length after opcode
    sizes = lens - 22  # channel u16, sequence u32, log and publish time u64
    start = offsets + 31
    if np.all(sizes == sizes[0]):
        idx = start[:, None] + np.arange(int(sizes[0]))
        return records[idx]
    return [records[s : s + n].tobytes() for s, n in zip(start.tolist(), sizes.tolist())]


def _u64_at(records: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    idx = offsets[:, None] + np.arange(8)
    return records[idx].copy().view("<u8")[:, 0].astype(np.int64)


def _read_gaps(
    records: np.ndarray,
    index: dict[int, tuple[np.ndarray, np.ndarray]],
    schemas: dict[int, str],
    channels: dict[int, Channel],
) -> bool:
    """Read the records between the indexed messages (schemas and channels live there); False as
    soon as one of them is a message, which the index then does not cover."""
    offs = np.sort(np.concatenate([o for _, o in index.values()]))
    if offs.size == 0:
        return records.size == 0
    ends = offs + 9 + _u64_at(records, offs + 1)
    gaps = []
    if offs[0] > 0:
        gaps.append((0, int(offs[0])))
    k = np.nonzero(ends[:-1] != offs[1:])[0]
    gaps += [(int(ends[i]), int(offs[i + 1])) for i in k]
    if int(ends[-1]) < records.size:
        gaps.append((int(ends[-1]), records.size))
    if not gaps:
        return True
    buf = memoryview(records.data)
    for a, b in gaps:
        pos = a
        while pos + 9 <= b:
            op = int(records[pos])
            if op == OP_MESSAGE:
                return False
            (length,) = _U64.unpack_from(buf, pos + 1)
            _schema_or_channel(op, buf[pos + 9 : pos + 9 + length], schemas, channels)
            pos += 9 + length
    return True


def _index_by_walking(
    records: np.ndarray, schemas: dict[int, str], channels: dict[int, Channel]
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    buf = memoryview(records.tobytes())
    found: dict[int, tuple[list[int], list[int]]] = {}
    pos = 0
    while pos + 9 <= len(buf):
        op = buf[pos]
        (length,) = _U64.unpack_from(buf, pos + 1)
        if op == OP_MESSAGE:
            (cid,) = _U16.unpack_from(buf, pos + 9)
            (t,) = _U64.unpack_from(buf, pos + 15)
            ts, os_ = found.setdefault(cid, ([], []))
            ts.append(t)
            os_.append(pos)
        else:
            _schema_or_channel(op, buf[pos + 9 : pos + 9 + length], schemas, channels)
        pos += 9 + length
    return {c: (np.array(t, dtype=np.int64), np.array(o, dtype=np.int64)) for c, (t, o) in found.items()}
