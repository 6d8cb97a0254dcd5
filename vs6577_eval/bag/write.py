"""Writing rosbag2 bags via rosbags: already-serialized messages, MCAP chunks with their CRC."""

from __future__ import annotations

import collections
import json
import struct
import threading
import types
import zlib
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import StoragePlugin
from rosbags.typesys import Stores, get_typestore

from vs6577_common.topics import QOS_CLASSES, TOPIC_QOS

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

# A chunk record: opcode u8, length u64, start/end time u64, uncompressed size u64, then the CRC.
_CHUNK_CRC_AT = 1 + 8 + 8 + 8 + 8


def _close_chunk_with_crc(storage: Any) -> None:
    """rosbags' MCAP chunk writer, then the CRC-32 of the chunk's records patched in where it writes 0.

    Without it a flipped bit in message data goes unnoticed and changes the figures silently;
    readers (ours, the mcap library, ros2 bag) check it when it is not 0.
    """
    crc = zlib.crc32(storage.chunk.bio.getbuffer())
    start = storage.bio.tell()
    type(storage).close_chunk(storage)
    end = storage.bio.tell()
    storage.bio.seek(start + _CHUNK_CRC_AT)
    storage.bio.write(struct.pack("<I", crc))
    storage.bio.seek(end)


# a Message record's head: opcode 0x05, record length, channel id, sequence, log time, publish time
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = 2 + 4 + 8 + 8


def _write_message(storage: Any, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
    """rosbags' McapWriter.write with the record's head packed in one call instead of five
    BytesIO writes (the evaluator writes ~5000 messages a second)."""
    if timestamp < storage.message_start_time:
        storage.message_start_time = timestamp
    if timestamp > storage.message_end_time:
        storage.message_end_time = timestamp
    storage.channel_stats[connection.id] += 1
    chunk = storage.chunk
    if timestamp < chunk.message_start_time:
        chunk.message_start_time = timestamp
    if timestamp > chunk.message_end_time:
        chunk.message_end_time = timestamp
    bio = chunk.bio
    chunk.msgs[connection.id].append((timestamp, bio.tell()))
    bio.write(_MESSAGE.pack(0x05, _MESSAGE_FIELDS + len(data), connection.id, 0, timestamp, timestamp))
    bio.write(data)
    if bio.tell() > 2**20:
        storage.close_chunk()


ROS_DISTRO = "jazzy"
# rosbag2's spelling of an infinite duration in offered_qos_profiles
_INFINITE = QosTime(sec=9223372036, nsec=854775807)


def offered_qos(topic: str) -> list[Qos]:
    """The QoS the package's publishers offer on ``topic`` (relative or absolute name), for metadata.yaml."""
    kind = TOPIC_QOS.get(topic.lstrip("/"), TOPIC_QOS.get(topic))
    if kind is None:
        return []
    reliability, durability, depth = QOS_CLASSES[kind]
    return [
        Qos(
            history=QosHistory.KEEP_LAST,
            depth=depth,
            reliability=QosReliability.RELIABLE if reliability == "reliable" else QosReliability.BEST_EFFORT,
            durability=QosDurability.TRANSIENT_LOCAL if durability == "transient_local" else QosDurability.VOLATILE,
            deadline=_INFINITE,
            lifespan=_INFINITE,
            liveliness=QosLiveliness.AUTOMATIC,
            liveliness_lease_duration=_INFINITE,
            avoid_ros_namespace_conventions=False,
        )
    ]


def close_writer(writer: Writer) -> None:
    """Close a writer from open_writer; metadata.yaml then names the ROS distribution the bag is for.

    (rosbags writes ``ros_distro: rosbags``; ros2 bag and its tools expect a distribution.)
    """
    writer.close()
    meta = Path(writer.path) / "metadata.yaml"
    text = meta.read_text()
    meta.write_text(text.replace("ros_distro: rosbags\n", f"ros_distro: {ROS_DISTRO}\n"))


def open_writer(path: Path, plugin: StoragePlugin) -> Writer:
    """A rosbags Writer (metadata v9) whose MCAP chunks carry their CRC (and whose messages are
    written faster; test_bag_integrity reads the result with rosbags and the mcap library)."""
    writer = Writer(path, version=9, storage_plugin=plugin)
    writer.open()
    storage = writer.storage
    if plugin == StoragePlugin.MCAP and storage is not None and hasattr(storage, "close_chunk"):
        storage.close_chunk = types.MethodType(_close_chunk_with_crc, storage)
        # setattr: mypy refuses assigning to a method
        setattr(storage, "write", types.MethodType(_write_message, storage))  # noqa: B010
    return writer


class BagRecorder:
    """Write already-serialized CDR messages to a rosbag2 bag (MCAP by default, metadata v9).

    With ``threaded`` (the default) a writer thread does the file I/O, so a caller
    at 1 kHz never waits for the disk (page-cache writeback stalled the evaluator's
    callbacks for up to hundreds of ms on long runs). The thread takes what has queued
    every DRAIN_S instead of being woken per message: a wake-up per message cost the
    evaluator more CPU than the writing. The thread keeps the GIL through a burst for up to the
    process's switch interval, so a process that records at 1 kHz shortens it (the evaluator's
    ``SWITCH_INTERVAL_S``).
    """

    DRAIN_S = 0.02

    def __init__(self, path: Path, storage: str = "mcap", threaded: bool = True) -> None:
        plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}.get(storage)
        if plugin is None:
            raise ValueError(f"storage must be 'mcap' or 'sqlite3', got {storage!r}")
        if path.exists():
            raise FileExistsError(f"bag {path} already exists; choose a new bag_path")
        self.path = path
        self.writer = open_writer(path, plugin)
        self.connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.closed = False
        self.error: BaseException | None = None
        self._queue: collections.deque | None = None  # append and popleft are atomic across threads
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if threaded:
            self._queue = collections.deque()
            self._thread = threading.Thread(target=self._drain, name="bag-writer", daemon=True)
            self._thread.start()

    def add_topic(self, topic: str, msgtype: str) -> None:
        # Connections are added before any write (the writer thread only writes).
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(
                topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=offered_qos(topic)
            )
            self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        conn = self.connections[topic]
        self.counts[topic] += 1
        if self._queue is not None:
            self._queue.append((conn, timestamp_ns, data))
        else:
            self.writer.write(conn, timestamp_ns, data)

    def _drain(self) -> None:
        q = self._queue
        assert q is not None
        while True:
            last = self._stop.wait(self.DRAIN_S)  # set by close(): one more pass empties the queue
            while q:
                item = q.popleft()
                try:
                    self.writer.write(*item)
                except BaseException as exc:  # keep draining; report at close
                    self.error = exc
            if last:
                return

    def set_custom(self, key: str, value: Any) -> None:
        self.writer.set_custom_data(key, value if isinstance(value, str) else json.dumps(value))

    def close(self) -> None:
        """Write what is queued, then the metadata and index: the bag is complete after this."""
        if not self.closed:
            self.closed = True
            if self._thread is not None:
                self._stop.set()
                self._thread.join()
            close_writer(self.writer)
            if self.error is not None:
                raise OSError(f"bag {self.path}: a write failed: {self.error}")
