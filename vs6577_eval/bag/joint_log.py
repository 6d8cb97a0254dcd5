"""A 1 kHz sensor_msgs/JointState stream kept as its CDR bytes and decoded in bulk when asked.

A recorder needs the joints of every message only when the run is over. Decoding each one as it
arrives (names, six doubles, a reorder) cost the evaluator more than recording it; here a message
whose layout is that of the last one (the same size and the same bytes from the frame_id up to the
positions: same names, same order) costs a length test, one bytes comparison and an append. A
message of a new layout is decoded in full once, so one that cannot be read is refused as it
comes, with the reason. decode() reads all of a layout's messages with one strided numpy view.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass, field

import numpy as np

from vs6577_common import cdr
from vs6577_kinematics.model import order_joints

from . import bulk
from .read import joint_order

_HEADER = 12  # CDR encapsulation (4) + stamp (8): what differs from message to message before the names


@dataclass
class _Layout:
    size: int
    prefix: bytes  # bytes [12, positions): frame_id, names, position count
    order: list[int] | None  # columns in joint_1..joint_6 order; None when already so
    width: int  # positions in each message (the arm's six and any other joints)
    blob: bytearray = field(default_factory=bytearray)
    index: array = field(default_factory=lambda: array("q"))  # arrival number of each message


@dataclass(frozen=True)
class Joints:
    """The decoded stream, in arrival order: header stamps (N,), positions (N, 6) in
    joint_1..joint_6 order, receipt times (N,), and how many messages were dropped for NaN/Inf."""

    stamps: np.ndarray
    positions: np.ndarray
    received: np.ndarray
    non_finite: int


class JointLog:
    def __init__(self) -> None:
        self._layouts: list[_Layout] = []
        self._last: _Layout | None = None
        self._received = array("q")
        self._decoded: Joints | None = None

    def __len__(self) -> int:
        return len(self._received)

    def add(self, raw: bytes, received_ns: int) -> str:
        """Keep raw (received at received_ns): "" if kept, else why it cannot be read (not kept)."""
        g = self._last
        if g is None or len(raw) != g.size or not raw.startswith(g.prefix, _HEADER):
            found = self._layout_of(raw)
            if isinstance(found, str):
                return found
            g = self._last = found
        g.blob += raw
        g.index.append(len(self._received))
        self._received.append(received_ns)
        self._decoded = None
        return ""

    def _layout_of(self, raw: bytes) -> _Layout | str:
        try:
            _t, names, pos, _vel = cdr.joint_state(raw)
        except cdr.CdrError as exc:
            return str(exc)
        in_order, why = order_joints(names, pos)
        if in_order is None:
            return why
        prefix = bytes(raw[_HEADER : bulk.position_offset(raw)])
        for g in self._layouts:
            if g.size == len(raw) and g.prefix == prefix:
                return g
        g = _Layout(len(raw), prefix, joint_order(names), len(names))
        self._layouts.append(g)
        return g

    def decode(self) -> Joints:
        """Every kept message decoded (cached until the next add)."""
        if self._decoded is None:
            stamps, rows, index = [np.empty(0, np.int64)], [np.empty((0, 6))], [np.empty(0, np.int64)]
            for g in self._layouts:
                if not g.index:
                    continue
                block = np.frombuffer(bytes(g.blob), dtype=np.uint8).reshape(-1, g.size)
                t, q, _names = bulk.joint_block(block, g.width)
                stamps.append(t)
                rows.append(q if g.order is None else q[:, g.order])
                index.append(np.frombuffer(g.index, dtype=np.int64))
            order = np.argsort(np.concatenate(index), kind="stable")
            t_all, q_all = np.concatenate(stamps)[order], np.concatenate(rows)[order]
            received = np.frombuffer(self._received, dtype=np.int64)
            ok = np.isfinite(q_all).all(axis=1)
            self._decoded = Joints(
                np.ascontiguousarray(t_all[ok]),
                np.ascontiguousarray(q_all[ok]),
                received[ok].copy(),
                int((~ok).sum()),
            )
        return self._decoded
