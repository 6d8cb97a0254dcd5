"""Publishing serialized messages from a thread of their own, without holding the GIL.

rclpy's ``Publisher.publish`` holds the GIL through ``rcl_publish`` (ros2/rclpy,
``rclpy/src/rclpy/publisher.cpp``): a publish that waits inside the middleware (Fast DDS's
shared-memory transport does, now and then, for milliseconds) holds off every other thread of
the process. ``rcl_publish_serialized_message`` called through ctypes releases the GIL for the
call, as ctypes does for every foreign call. A thread that hands its messages to a
``PublishThread`` then waits for nothing but a queue: the driver's streaming thread keeps its
controller's cycle while ``joint_states`` waits in Fast DDS.
"""

from __future__ import annotations

import ctypes
import queue
import threading
import time
from collections.abc import Callable
from typing import Any


class _Allocator(ctypes.Structure):
    # rcutils_allocator_t: unused by a publish, which only reads the buffer
    _fields_ = [
        ("allocate", ctypes.c_void_p),
        ("deallocate", ctypes.c_void_p),
        ("reallocate", ctypes.c_void_p),
        ("zero_allocate", ctypes.c_void_p),
        ("state", ctypes.c_void_p),
    ]


class _Serialized(ctypes.Structure):
    # rcl_serialized_message_t (rcutils_uint8_array_t)
    _fields_ = [
        ("buffer", ctypes.c_char_p),
        ("buffer_length", ctypes.c_size_t),
        ("buffer_capacity", ctypes.c_size_t),
        ("allocator", _Allocator),
    ]


class _ErrorString(ctypes.Structure):
    _fields_ = [("str", ctypes.c_char * 1024)]  # rcutils_error_string_t


class _Rcl:
    """The three C functions used, from the librcl and librcutils rclpy has already loaded."""

    def __init__(self) -> None:
        rcl, rcutils = ctypes.CDLL("librcl.so"), ctypes.CDLL("librcutils.so")
        self.publish = rcl.rcl_publish_serialized_message
        self.publish.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Serialized), ctypes.c_void_p]
        self.publish.restype = ctypes.c_int
        self.error_string = rcutils.rcutils_get_error_string
        self.error_string.restype = _ErrorString
        self.reset_error = rcutils.rcutils_reset_error


_RCL: _Rcl | None = None


def publish_unlocked(publisher: Any, data: bytes) -> None:
    """Publish ``data``, the CDR bytes of the publisher's message type, with the GIL released
    while the middleware has them. Raises RuntimeError with rcl's message if rcl refuses."""
    global _RCL
    if _RCL is None:
        _RCL = _Rcl()
    msg = _Serialized(data, len(data), len(data), _Allocator())
    with publisher.handle:  # the publisher is not destroyed while rcl has it
        ret = _RCL.publish(publisher.handle.pointer, ctypes.byref(msg), None)
    if ret != 0:
        why = _RCL.error_string().str.decode(errors="replace")
        _RCL.reset_error()
        raise RuntimeError(f"rcl_publish_serialized_message returned {ret}: {why}")


class PublishThread:
    """Publishes the messages handed to ``put`` in order, on a thread of its own, with
    ``publish_unlocked``. ``on_start`` runs first on that thread (its scheduling); ``on_error``
    is told of a publish rcl refused (the thread goes on with the next). ``close`` publishes what
    is queued, then ends the thread."""

    def __init__(
        self,
        publisher: Any,
        name: str,
        on_start: Callable[[], None] = lambda: None,
        on_error: Callable[[str], None] = lambda why: None,
    ) -> None:
        self.publisher = publisher
        self.on_start, self.on_error = on_start, on_error
        self.published = 0
        self.failed = 0
        self.worst_s = 0.0  # the longest publish
        self.most_waiting = 0  # the most messages queued at once
        self._queue: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def put(self, data: bytes) -> None:
        self._queue.put(data)

    def close(self, timeout_s: float = 2.0) -> None:
        self._queue.put(None)
        self._thread.join(timeout=timeout_s)

    def _run(self) -> None:
        self.on_start()
        while (data := self._queue.get()) is not None:
            self.most_waiting = max(self.most_waiting, self._queue.qsize() + 1)
            t = time.monotonic()
            try:
                publish_unlocked(self.publisher, data)
                self.published += 1
            except Exception as exc:  # the context shut down, a middleware error: report, go on
                self.failed += 1
                self.on_error(f"{type(exc).__name__}: {exc}")
            self.worst_s = max(self.worst_s, time.monotonic() - t)
