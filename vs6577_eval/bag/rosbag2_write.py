"""A rosbag2 bag written: the storage file (MCAP by our own writer, or SQLite3) and metadata.yaml.

What `ros2 bag` (Jazzy) writes and reads: metadata version 9, storage ``mcap`` or ``sqlite3``,
``ros_distro: jazzy``, each topic with its type, ``cdr``, the QoS its publishers offered and
its type description hash (RIHS01), the message definitions, the bag's custom data. Message
definitions and hashes come from rosbags' Jazzy type store; nothing of rosbags' writer is used.
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from rosbags.typesys import Stores, get_typestore

from vs6577_common.topics import QOS_CLASSES, TOPIC_QOS

from .mcap_write import McapWriter

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
ROS_DISTRO = "jazzy"
METADATA_VERSION = 9
STORAGES = ("mcap", "sqlite3")
# rosbag2's spelling of an infinite duration in offered_qos_profiles
_INFINITE = {"sec": 9223372036, "nsec": 854775807}


def offered_qos(topic: str) -> list[dict[str, Any]]:
    """The QoS the package's publishers offer on ``topic`` (relative or absolute name), as
    metadata v9 writes it; [] for a topic not of the package."""
    kind = TOPIC_QOS.get(topic.lstrip("/"), TOPIC_QOS.get(topic))
    if kind is None:
        return []
    reliability, durability, depth = QOS_CLASSES[kind]
    return [
        {
            "history": "keep_last",
            "depth": depth,
            "reliability": reliability,
            "durability": durability,
            "deadline": dict(_INFINITE),
            "lifespan": dict(_INFINITE),
            "liveliness": "automatic",
            "liveliness_lease_duration": dict(_INFINITE),
            "avoid_ros_namespace_conventions": False,
        }
    ]


@dataclass
class Connection:
    id: int
    topic: str
    msgtype: str
    qos: list[dict[str, Any]]
    rihs01: str
    count: int = 0
    handle: Any = None  # the storage's own


class Rosbag2Writer:
    """A new bag directory; ``close`` completes it (storage file, then metadata.yaml)."""

    def __init__(self, path: Path, storage: str = "mcap") -> None:
        if storage not in STORAGES:
            raise ValueError(f"storage must be 'mcap' or 'sqlite3', got {storage!r}")
        if path.exists():
            raise FileExistsError(f"bag {path} already exists; choose a new bag_path")
        path.mkdir(parents=True)
        self.path = path
        self.storage = storage
        self.file = path / f"{path.name}.{'mcap' if storage == 'mcap' else 'db3'}"
        self._store: _McapStore | _SqliteStore = _McapStore(self.file) if storage == "mcap" else _SqliteStore(self.file)
        self.connections: list[Connection] = []
        self.custom: dict[str, str] = {}
        self._t = [2**63 - 1, 0]

    def add_connection(self, topic: str, msgtype: str, qos: list[dict[str, Any]] | None = None) -> Connection:
        if msgtype not in TYPESTORE.types:
            raise ValueError(f"{topic}: message type {msgtype!r} is not one of ROS 2 Jazzy's")
        conn = Connection(
            len(self.connections) + 1, topic, msgtype, offered_qos(topic) if qos is None else qos, _rihs01(msgtype)
        )
        conn.handle = self._store.add(conn, _msgdef(msgtype), yaml.safe_dump(conn.qos, sort_keys=False).strip())
        self.connections.append(conn)
        return conn

    def write(self, conn: Connection, t: int, data: bytes | memoryview) -> None:
        self._store.write(conn.handle, t, data)
        conn.count += 1
        if t < self._t[0]:
            self._t[0] = t
        if t > self._t[1]:
            self._t[1] = t

    def set_custom(self, key: str, value: str) -> None:
        self.custom[key] = value

    def close(self) -> None:
        info = self.metadata()
        self._store.close(yaml.safe_dump(info, sort_keys=False).strip())
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
        tmp.replace(self.path / "metadata.yaml")

    def metadata(self) -> dict[str, Any]:
        count = sum(c.count for c in self.connections)
        start, end = (self._t[0], self._t[1]) if count else (0, 0)
        span = {"starting_time": {"nanoseconds_since_epoch": start}, "duration": {"nanoseconds": end - start}}
        return {
            "version": METADATA_VERSION,
            "storage_identifier": self.storage,
            "relative_file_paths": [self.file.name],
            "duration": span["duration"],
            "starting_time": span["starting_time"],
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": c.topic,
                        "type": c.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": c.qos,
                        "type_description_hash": c.rihs01,
                    },
                    "message_count": c.count,
                }
                for c in self.connections
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [{"path": self.file.name, **span, "message_count": count}],
            "custom_data": dict(self.custom) or None,
            "ros_distro": ROS_DISTRO,
        }


def _msgdef(msgtype: str) -> str:
    return str(TYPESTORE.generate_msgdef(msgtype, ros_version=2)[0])


def _rihs01(msgtype: str) -> str:
    return str(TYPESTORE.hash_rihs01(msgtype))


class _McapStore:
    def __init__(self, file: Path) -> None:
        self._f = file.open("xb")
        self._w = McapWriter(self._f, "vs6577")

    def add(self, conn: Connection, msgdef: str, qos_text: str) -> Any:
        return self._w.add_channel(conn.topic, conn.msgtype, msgdef, {"offered_qos_profiles": qos_text})

    def write(self, handle: Any, t: int, data: bytes | memoryview) -> None:
        self._w.write(handle, t, data)

    def close(self, serialized_metadata: str) -> None:
        try:
            self._w.add_metadata("rosbag2", {"serialized_metadata": serialized_metadata})
            self._w.close()
        finally:
            self._f.close()


class _SqliteStore:
    """rosbag2's SQLite3 storage, schema version 4 (what Jazzy writes)."""

    SCHEMA = """
    CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
    CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, metadata TEXT NOT NULL);
    CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
      serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL, type_description_hash TEXT NOT NULL);
    CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL, encoding TEXT NOT NULL,
      encoded_message_definition TEXT NOT NULL, type_description_hash TEXT NOT NULL);
    CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, timestamp INTEGER NOT NULL,
      data BLOB NOT NULL);
    CREATE INDEX timestamp_idx ON messages (timestamp ASC);
    """

    def __init__(self, file: Path) -> None:
        self._db = sqlite3.connect(f"file:{file}?mode=rwc", uri=True)
        self._db.executescript(self.SCHEMA)
        self._db.execute("INSERT INTO schema(schema_version, ros_distro) VALUES (4, ?)", (ROS_DISTRO,))
        self._types: set[str] = set()

    def add(self, conn: Connection, msgdef: str, qos_text: str) -> Any:
        if conn.msgtype not in self._types:
            self._types.add(conn.msgtype)
            self._db.execute(
                "INSERT INTO message_definitions (topic_type, encoding, encoded_message_definition, "
                "type_description_hash) VALUES (?, 'ros2msg', ?, ?)",
                (conn.msgtype, msgdef, conn.rihs01),
            )
        self._db.execute(
            "INSERT INTO topics VALUES (?, ?, ?, 'cdr', ?, ?)",
            (conn.id, conn.topic, conn.msgtype, qos_text, conn.rihs01),
        )
        return conn.id

    def write(self, handle: Any, t: int, data: bytes | memoryview) -> None:
        self._db.execute("INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)", (handle, t, data))

    def close(self, serialized_metadata: str) -> None:
        try:
            self._db.execute(
                "INSERT INTO metadata (metadata_version, metadata) VALUES (?, ?)",
                (METADATA_VERSION, serialized_metadata),
            )
            self._db.commit()
        finally:
            self._db.close()
