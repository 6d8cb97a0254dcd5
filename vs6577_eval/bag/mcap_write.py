"""A small MCAP writer, beside the reader (``mcap_index.py``): the records a rosbag2 MCAP bag holds.

What it writes is what rosbag2's MCAP storage writes for a bag of already-serialized CDR
messages (https://mcap.dev/spec): the ``ros2`` profile; one schema per message type
(``ros2msg``: the type's definition with its dependencies) and one channel per topic, with the
QoS the publishers offered (``offered_qos_profiles``); messages in uncompressed chunks of about
1 MiB, each with the CRC-32 of its records, a message index per channel and a chunk index; the
bag's metadata as the ``rosbag2`` metadata record; a summary (schemas, channels, statistics,
chunk and metadata indexes, summary offsets) with its CRC, and the data section's CRC.

Schemas and channels go into the first chunk, as rosbag2 writes them, so a file cut short by a
killed process still names its topics (``vs6577 recover``).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import BinaryIO

from .mcap_index import (
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE_INDEX,
    OP_SCHEMA,
)

OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET = 0x08, 0x0B, 0x0C, 0x0D, 0x0E
CHUNK_BYTES = 1 << 20  # a chunk is closed once its records pass this

# a Message record's head: opcode 0x05, record length, channel id, sequence, log time, publish time
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = 2 + 4 + 8 + 8
_RECORD = struct.Struct("<BQ")


def _str(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _map(m: Mapping[str, str]) -> bytes:
    body = b"".join(_str(k) + _str(v) for k, v in m.items())
    return struct.pack("<I", len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return _RECORD.pack(op, len(body)) + body


@dataclass
class Channel:
    id: int
    topic: str
    schema_id: int
    count: int = 0


class McapWriter:
    """Writes one MCAP file; ``close`` completes it. Not thread-safe: one writer thread."""

    def __init__(self, f: BinaryIO, library: str) -> None:
        self.f = f
        self._crc = 0  # of the data section, as it is written
        self._schemas: dict[str, tuple[int, bytes]] = {}  # message type -> (id, its Schema record)
        self._channels: list[tuple[Channel, bytes]] = []
        self._chunk = bytearray()
        self._index: dict[int, list[tuple[int, int]]] = {}  # channel -> (log time, offset in the chunk)
        self._chunk_t = [2**64 - 1, 0]
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self.message_count = 0
        self._t = [2**64 - 1, 0]
        self._write(MAGIC + _record(OP_HEADER, _str("ros2") + _str(library)))

    def _write(self, data: bytes) -> None:
        self.f.write(data)
        self._crc = zlib.crc32(data, self._crc)

    def add_channel(self, topic: str, msgtype: str, msgdef: str, metadata: Mapping[str, str]) -> Channel:
        if msgtype not in self._schemas:
            sid = len(self._schemas) + 1
            body = struct.pack("<H", sid) + _str(msgtype) + _str("ros2msg") + _str(msgdef)
            self._schemas[msgtype] = (sid, _record(OP_SCHEMA, body))
            self._chunk += self._schemas[msgtype][1]
        sid = self._schemas[msgtype][0]
        ch = Channel(len(self._channels) + 1, topic, sid)
        rec = _record(OP_CHANNEL, struct.pack("<HH", ch.id, sid) + _str(topic) + _str("cdr") + _map(metadata))
        self._channels.append((ch, rec))
        self._chunk += rec
        return ch

    def write(self, ch: Channel, t: int, data: bytes | memoryview) -> None:
        chunk = self._chunk
        self._index.setdefault(ch.id, []).append((t, len(chunk)))
        chunk += _MESSAGE.pack(0x05, _MESSAGE_FIELDS + len(data), ch.id, 0, t, t)
        chunk += data
        ch.count += 1
        self.message_count += 1
        ct = self._chunk_t
        if t < ct[0]:
            ct[0] = t
        if t > ct[1]:
            ct[1] = t
        if len(chunk) > CHUNK_BYTES:
            self._close_chunk()

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        self._close_chunk()
        start = self.f.tell()
        rec = _record(OP_METADATA, _str(name) + _map(values))
        self._write(rec)
        self._metadata_indexes.append(_record(OP_METADATA_INDEX, struct.pack("<QQ", start, len(rec)) + _str(name)))

    def _close_chunk(self) -> None:
        if not self._chunk:
            return
        records = bytes(self._chunk)
        t0, t1 = self._chunk_t if self._index else (0, 0)
        start = self.f.tell()
        body = struct.pack("<QQQI", t0, t1, len(records), zlib.crc32(records)) + _str("")
        self._write(_record(OP_CHUNK, body + struct.pack("<Q", len(records)) + records))
        end = self.f.tell()
        offsets = {}
        for cid, entries in sorted(self._index.items()):
            offsets[cid] = self.f.tell()
            arr = b"".join(struct.pack("<QQ", t, o) for t, o in entries)
            self._write(_record(OP_MESSAGE_INDEX, struct.pack("<HI", cid, len(arr)) + arr))
        index_len = self.f.tell() - end
        offs = b"".join(struct.pack("<HQ", cid, o) for cid, o in offsets.items())
        self._chunk_indexes.append(
            _record(
                OP_CHUNK_INDEX,
                struct.pack("<QQQQ", t0, t1, start, end - start)
                + struct.pack("<I", len(offs))
                + offs
                + struct.pack("<Q", index_len)
                + _str("")
                + struct.pack("<QQ", len(records), len(records)),
            )
        )
        if self._index:
            self._t = [min(self._t[0], t0), max(self._t[1], t1)]
        self._chunk = bytearray()
        self._index = {}
        self._chunk_t = [2**64 - 1, 0]

    def close(self) -> None:
        """The last chunk, the data section's end and the summary: the file is complete after this."""
        self._close_chunk()
        self._write(_record(OP_DATA_END, struct.pack("<I", self._crc)))
        summary_start = self.f.tell()
        groups: list[tuple[int, bytes]] = [
            (OP_SCHEMA, b"".join(rec for _, rec in self._schemas.values())),
            (OP_CHANNEL, b"".join(rec for _, rec in self._channels)),
            (OP_STATISTICS, self._statistics()),
            (OP_CHUNK_INDEX, b"".join(self._chunk_indexes)),
            (OP_METADATA_INDEX, b"".join(self._metadata_indexes)),
        ]
        summary = bytearray()
        offsets = bytearray()
        for op, data in groups:
            if data:
                offsets += _record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, summary_start + len(summary), len(data)))
                summary += data
        summary += offsets
        offset_start = summary_start + len(summary) - len(offsets)
        footer_head = _RECORD.pack(OP_FOOTER, 8 + 8 + 4) + struct.pack("<QQ", summary_start, offset_start)
        crc = zlib.crc32(bytes(summary) + footer_head)
        self.f.write(bytes(summary) + footer_head + struct.pack("<I", crc) + MAGIC)

    def _statistics(self) -> bytes:
        counts = b"".join(struct.pack("<HQ", ch.id, ch.count) for ch, _ in self._channels)
        t0, t1 = self._t if self.message_count else (0, 0)
        body = struct.pack(
            "<QHIIIIQQ",
            self.message_count,
            len(self._schemas),
            len(self._channels),
            0,
            len(self._metadata_indexes),
            len(self._chunk_indexes),
            t0,
            t1,
        )
        return _record(OP_STATISTICS, body + struct.pack("<I", len(counts)) + counts)
