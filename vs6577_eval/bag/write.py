"""The evaluator's bag recorder: already-serialized CDR messages into a rosbag2 bag, the file
I/O on a thread of its own."""

from __future__ import annotations

import collections
import json
import threading
from pathlib import Path
from typing import Any

from .rosbag2_write import Connection, Rosbag2Writer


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
        self.path = path
        self.writer = Rosbag2Writer(path, storage)
        self.connections: dict[str, Connection] = {}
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
            self.connections[topic] = self.writer.add_connection(topic, msgtype)

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        conn = self.connections[topic]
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
        self.writer.set_custom(key, value if isinstance(value, str) else json.dumps(value))

    def close(self) -> None:
        """Write what is queued, then the metadata and index: the bag is complete after this."""
        if not self.closed:
            self.closed = True
            if self._thread is not None:
                self._stop.set()
                self._thread.join()
            self.writer.close()
            if self.error is not None:
                raise OSError(f"bag {self.path}: a write failed: {self.error}")
