"""Bulk decoding of many CDR messages at once with numpy.

Messages of one topic from one publisher have one size and one layout (same
frame_id, same joint names): then the numbers sit at the same byte offsets in
every message, and one strided view of the concatenated bytes reads them all.
Messages that differ in size fall back to the per-message readers in cdr.py.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vs6577_common import cdr
from vs6577_kinematics.model import joint_columns, order_joints


def _stamps(block: np.ndarray) -> np.ndarray:
    sec = block[:, 4:8].copy().view("<i4").astype(np.int64)[:, 0]
    nsec = block[:, 8:12].copy().view("<u4").astype(np.int64)[:, 0]
    return sec * 1_000_000_000 + nsec


def _uniform(raws: Sequence[bytes]) -> np.ndarray | None:
    """(N, size) uint8 array when every message has the same size and header layout, else None."""
    if not raws:
        return None
    size = len(raws[0])
    if any(len(r) != size for r in raws):
        return None
    block = np.frombuffer(b"".join(raws), dtype=np.uint8).reshape(len(raws), size)
    # the frame_id length (and so every offset after it) must be the same too
    if size >= 16 and not np.all(block[:, 12:16] == block[0, 12:16]):
        return None
    return block


def pose_stamped(raws: Sequence[bytes]) -> tuple[np.ndarray, np.ndarray]:
    """(stamps ns (N,), values (N, 7): px, py, pz, qx, qy, qz, qw)."""
    block = _uniform(raws)
    if block is None:
        rows = [cdr.pose_stamped(r) for r in raws]
        return np.array([r[0] for r in rows], dtype=np.int64), np.array([r[1] for r in rows], dtype=float).reshape(
            -1, 7
        )
    return pose_block(block)


def pose_block(block: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """PoseStamped messages given as an (N, size) uint8 block (one message a row)."""
    if block.shape[0] and not np.all(block[:, 12:16] == block[0, 12:16]):  # frame_id lengths differ
        return pose_stamped([r.tobytes() for r in block])
    _, off = cdr.header_end(block[0].tobytes())
    off = cdr.align(off, 8)
    return _stamps(block), np.ascontiguousarray(block[:, off : off + 56]).view("<f8")


def joint_state(raws: Sequence[bytes], width: int = 6) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(stamps, positions (N, width), names) for messages with one layout; names in message order."""
    block = _uniform(raws)
    if block is not None:
        fast = _joint_fast(block, width)
        if fast is not None:
            return fast
    return _joint_slow(raws, width)


def joint_block(block: np.ndarray, width: int = 6) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """JointState messages given as an (N, size) uint8 block (one message a row)."""
    fast = _joint_fast(block, width) if block.shape[0] and np.all(block[:, 12:16] == block[0, 12:16]) else None
    return fast if fast is not None else _joint_slow([r.tobytes() for r in block], width)


def _joint_fast(block: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray, list[str]] | None:
    first = block[0].tobytes()
    _t0, names, pos, _ = cdr.joint_state(first)
    off = position_offset(first)  # where the position array starts in this layout
    same_names = np.all(block[:, 12:off] == block[0, 12:off]) if off > 16 else True
    if not (same_names and len(pos) >= width):
        return None
    return _stamps(block), np.ascontiguousarray(block[:, off : off + 8 * width]).view("<f8"), names


def _joint_slow(raws: Sequence[bytes], width: int) -> tuple[np.ndarray, np.ndarray, list[str]]:
    rows = [cdr.joint_state(r) for r in raws]
    names = rows[0][1] if rows else []
    return (
        np.array([r[0] for r in rows], dtype=np.int64),
        np.array([r[2][:width] for r in rows], dtype=float).reshape(-1, width),
        names,
    )


def arm_joints(msgs: Sequence[bytes] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(stamps (N,), positions (N, 6) of joint_1..joint_6) of JointState messages, each mapped by its
    names: other joints (a gripper's) are left out. ValueError naming a message that lacks one."""
    block = msgs if isinstance(msgs, np.ndarray) else _uniform(msgs)
    if block is not None and block.shape[0] and np.all(block[:, 12:16] == block[0, 12:16]):
        first = block[0].tobytes()
        _t, names, pos, _v = cdr.joint_state(first)
        off = position_offset(first)
        if len(pos) == len(names) and (off <= 16 or np.all(block[:, 12:off] == block[0, 12:off])):
            order, why = joint_columns(names)
            if order is None:
                raise ValueError(f"message 0: {why}")
            q = np.ascontiguousarray(block[:, off : off + 8 * len(names)]).view("<f8")
            return _stamps(block), (q if order == list(range(6)) and len(names) == 6 else q[:, order])
    raws = [r.tobytes() for r in msgs] if isinstance(msgs, np.ndarray) else list(msgs)
    stamps = np.empty(len(raws), dtype=np.int64)
    out = np.empty((len(raws), 6))
    for k, raw in enumerate(raws):
        t, names, pos, _v = cdr.joint_state(raw)
        six, why = order_joints(names, pos)
        if six is None:
            raise ValueError(f"message {k}: {why}")
        stamps[k], out[k] = t, six
    return stamps, out


def position_offset(buf: bytes) -> int:
    _, off = cdr.header_end(buf)
    off = cdr.align(off, 4)
    (count,) = cdr.U32.unpack_from(buf, off)
    off += 4
    for _ in range(count):
        off = cdr.align(off, 4)
        (n,) = cdr.U32.unpack_from(buf, off)
        off += 4 + n
    off = cdr.align(off, 4)
    (m,) = cdr.U32.unpack_from(buf, off)
    off += 4
    return cdr.align(off, 8) if m else off
