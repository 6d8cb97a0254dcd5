"""Reading the few fields we need straight from CDR bytes (little-endian XCDR1, as rmw writes them).

Deserialising a whole message in Python costs tens of microseconds; these
readers take the stamp and the numbers with struct at the layout's offsets.
Checked against rosbags' deserialiser in the tests.
"""

# long: the fixed layout of every message the nodes send and read, a reader or writer each
from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

import numpy as np

U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_POSE = struct.Struct("<7d")
_VEC3 = struct.Struct("<3d")


class CdrError(ValueError):
    """Bytes that are not the CDR message they were said to be."""


def _check_header(buf: bytes | memoryview, min_len: int = 16) -> None:
    if len(buf) < min_len or buf[1] != 0x01:
        raise CdrError("not a little-endian CDR message (bad encapsulation header or too short)")


def header_end(buf: bytes | memoryview) -> tuple[int, int]:
    """(stamp in ns, offset just past the frame_id string)."""
    sec, nsec = _STAMP.unpack_from(buf, 4)
    (n,) = U32.unpack_from(buf, 12)
    end = 16 + n
    if n == 0 or end > len(buf):
        raise CdrError("frame_id string runs past the end of the message")
    return sec * 1_000_000_000 + nsec, end


def align(off: int, n: int) -> int:
    # alignment counts from the end of the 4-byte encapsulation header
    return 4 + ((off - 4 + n - 1) & ~(n - 1))


def stamp_ns(buf: bytes | memoryview) -> int:
    _check_header(buf, 12)
    sec, nsec = _STAMP.unpack_from(buf, 4)
    return sec * 1_000_000_000 + nsec


def pose_stamped(buf: bytes | memoryview) -> tuple[int, tuple[float, ...]]:
    """geometry_msgs/PoseStamped -> (stamp ns, (px, py, pz, qx, qy, qz, qw))."""
    _check_header(buf)
    t, off = header_end(buf)
    off = align(off, 8)
    if off + 56 > len(buf):
        raise CdrError("PoseStamped too short")
    return t, _POSE.unpack_from(buf, off)


def pose_stamped_frame(buf: bytes) -> tuple[int, bytes, tuple[float, ...]]:
    """geometry_msgs/PoseStamped -> (stamp ns, frame_id as UTF-8 bytes, the 7 pose numbers)."""
    _check_header(buf)
    t, off = header_end(buf)
    frame = buf[16 : off - 1]
    off = align(off, 8)
    if off + 56 > len(buf):
        raise CdrError("PoseStamped too short")
    return t, frame, _POSE.unpack_from(buf, off)


def vector3_stamped(buf: bytes | memoryview) -> tuple[int, tuple[float, float, float]]:
    _check_header(buf)
    t, off = header_end(buf)
    off = align(off, 8)
    if off + 24 > len(buf):
        raise CdrError("Vector3Stamped too short")
    return t, _VEC3.unpack_from(buf, off)


def joint_state(buf: bytes | memoryview) -> tuple[int, list[str], tuple[float, ...], tuple[float, ...]]:
    """sensor_msgs/JointState -> (stamp ns, names, positions, velocities)."""
    _check_header(buf)
    t, off = header_end(buf)
    off = align(off, 4)
    (count,) = U32.unpack_from(buf, off)
    off += 4
    names = []
    for _ in range(count):
        off = align(off, 4)
        (n,) = U32.unpack_from(buf, off)
        names.append(bytes(buf[off + 4 : off + 3 + n]).decode("utf-8"))
        off += 4 + n
    pos, off = _doubles(buf, off)
    vel, _ = _doubles(buf, off)
    return t, names, pos, vel


def _doubles(buf: bytes | memoryview, off: int) -> tuple[tuple[float, ...], int]:
    """The float64 sequence whose length word is at (or, aligned, after) off, and the offset past it."""
    off = align(off, 4)
    (m,) = U32.unpack_from(buf, off)
    off += 4
    if m:
        off = align(off, 8)
    if off + 8 * m > len(buf):
        raise CdrError("JointState array runs past the end of the message")
    return struct.unpack_from(f"<{m}d", buf, off), off + 8 * m


class JointPositions:
    """Stamp and positions of a stream of sensor_msgs/JointState, for a reader at 1 kHz.

    A stream's name list is the same message after message: its bytes are compared with
    the last block seen (one C call) and decoded only when they differ, so the names come
    back as the same list object until they change.
    """

    def __init__(self) -> None:
        self._block = b""
        self._names: list[str] = []

    def __call__(self, buf: bytes) -> tuple[int, list[str], tuple[float, ...]]:
        _check_header(buf)
        t, off = header_end(buf)
        off = align(off, 4)
        if self._block and buf.startswith(self._block, off):
            off += len(self._block)
        else:
            t, names, pos, _ = joint_state(buf)
            self._names = names
            self._block = bytes(buf[off : _names_end(buf, off, len(names))])
            return t, names, pos
        return t, self._names, _doubles(buf, off)[0]


def _names_end(buf: bytes, off: int, count: int) -> int:
    """The offset just past the name sequence that starts (its length word) at off."""
    off += 4
    for _ in range(count):
        off = align(off, 4)
        (n,) = U32.unpack_from(buf, off)
        off += 4 + n
    return off


def _string_list(buf: bytes | memoryview, off: int) -> tuple[list[str], int]:
    off = align(off, 4)
    (count,) = U32.unpack_from(buf, off)
    off += 4
    if count > len(buf):
        raise CdrError("string sequence longer than the message")
    out = []
    for _ in range(count):
        off = align(off, 4)
        (n,) = U32.unpack_from(buf, off)
        if n == 0 or off + 4 + n > len(buf):
            raise CdrError("string runs past the end of the message")
        out.append(bytes(buf[off + 4 : off + 3 + n]).decode("utf-8", "replace"))
        off += 4 + n
    return out, off


def joint_trajectory_head(buf: bytes | memoryview) -> tuple[int, list[str], int, int]:
    """trajectory_msgs/JointTrajectory -> (stamp ns, joint names, point count, offset of the first
    point): what a receiver checks before it reads the points."""
    _check_header(buf)
    try:
        t, off = header_end(buf)
        names, off = _string_list(buf, off)
        off = align(off, 4)
        (count,) = U32.unpack_from(buf, off)
    except struct.error:
        raise CdrError("JointTrajectory too short") from None
    return t, names, count, off + 4


def joint_trajectory_points(
    buf: bytes | memoryview, count: int, off: int
) -> tuple[list[float], list[tuple[float, ...]], list[tuple[float, ...]], list[tuple[float, ...]]]:
    """The points after joint_trajectory_head: (time_from_start s, positions, velocities,
    accelerations) per point, in the message's joint order (effort is read past)."""
    times: list[float] = []
    pos: list[tuple[float, ...]] = []
    vel: list[tuple[float, ...]] = []
    acc: list[tuple[float, ...]] = []
    try:
        for _ in range(count):
            p, off = _doubles(buf, off)
            v, off = _doubles(buf, off)
            a, off = _doubles(buf, off)
            _, off = _doubles(buf, off)
            off = align(off, 4)
            sec, nsec = _STAMP.unpack_from(buf, off)
            off += 8
            times.append(sec + nsec * 1e-9)
            pos.append(p)
            vel.append(v)
            acc.append(a)
    except struct.error:
        raise CdrError("JointTrajectory points run past the end of the message") from None
    return times, pos, vel, acc


def string(buf: bytes | memoryview) -> str:
    _check_header(buf, 9)
    (n,) = U32.unpack_from(buf, 4)
    if 8 + n > len(buf) + 1 or n == 0:
        raise CdrError("String runs past the end of the message")
    return bytes(buf[8 : 8 + n - 1]).decode("utf-8")


# -- writing (test bags, synthetic benchmarks, recovery) --------------------------------


def _header_bytes(stamp_ns: int, frame_id: str) -> bytearray:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    f = frame_id.encode("utf-8") + b"\x00"
    return bytearray(b"\x00\x01\x00\x00" + _STAMP.pack(sec, nsec) + U32.pack(len(f)) + f)


def _pad(buf: bytearray, n: int) -> None:
    buf.extend(b"\x00" * (align(len(buf), n) - len(buf)))


def pack_pose_stamped(stamp_ns: int, pose: tuple[float, ...], frame_id: str = "base_link") -> bytes:
    """geometry_msgs/PoseStamped CDR: pose = (px, py, pz, qx, qy, qz, qw)."""
    b = _header_bytes(stamp_ns, frame_id)
    _pad(b, 8)
    b.extend(_POSE.pack(*pose))
    return bytes(b)


def pack_vector3_stamped(stamp_ns: int, v: tuple[float, float, float], frame_id: str = "base_link") -> bytes:
    b = _header_bytes(stamp_ns, frame_id)
    _pad(b, 8)
    b.extend(_VEC3.pack(*v))
    return bytes(b)


def pack_joint_state(
    stamp_ns: int, names: Sequence[str], position: Sequence[float], velocity: Sequence[float] = (), frame_id: str = ""
) -> bytes:
    b, _, _ = _joint_state_layout(stamp_ns, names, position, velocity, frame_id)
    return bytes(b)


def _joint_state_layout(
    stamp_ns: int, names: Sequence[str], position: Sequence[float], velocity: Sequence[float], frame_id: str
) -> tuple[bytearray, int, int]:
    """The message, and the offsets of its position and velocity arrays."""
    b = _header_bytes(stamp_ns, frame_id)
    _pad(b, 4)
    b.extend(U32.pack(len(names)))
    for n in names:
        _pad(b, 4)
        e = n.encode("utf-8") + b"\x00"
        b.extend(U32.pack(len(e)) + e)
    at = []
    for arr in (position, velocity, ()):
        _pad(b, 4)
        b.extend(U32.pack(len(arr)))
        if arr:
            _pad(b, 8)
        at.append(len(b))
        if arr:
            b.extend(struct.pack(f"<{len(arr)}d", *arr))
    return b, at[0], at[1]


class _Template:
    """A message whose bytes are fixed but for its stamp and one or two runs of doubles: one
    struct.pack per message (a publisher at 1 kHz skips rclpy's conversion of a Python message)."""

    def __init__(self, blob: bytes, runs: Sequence[tuple[int, int]]) -> None:
        fmt, at = "<4siI", 12
        pieces: list[bytes | None] = [blob[:4]]
        for off, n in runs:
            if off > at:
                fmt += f"{off - at}s"
                pieces.append(blob[at:off])
            fmt += f"{n}d"
            pieces.append(None)  # the values go here
            at = off + 8 * n
        if len(blob) > at:
            fmt += f"{len(blob) - at}s"
            pieces.append(blob[at:])
        self._struct = struct.Struct(fmt)
        self._pieces = pieces
        self._blob = blob
        self._runs = tuple(runs)

    def pack(self, stamp_ns: int, *runs: Sequence[float]) -> bytes:
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        args: list[Any] = [self._pieces[0], sec, nsec]
        k = 0
        for piece in self._pieces[1:]:
            if piece is None:
                args.extend(runs[k])
                k += 1
            else:
                args.append(piece)
        return self._struct.pack(*args)

    def pack_many(self, stamps_ns: np.ndarray, *runs: np.ndarray) -> list[bytes]:
        """pack() of every row at once: the template tiled, stamps and values set by column
        (a synthetic bag of 10^5 messages in milliseconds instead of seconds)."""
        n, size = len(stamps_ns), len(self._blob)
        if len(runs) != len(self._runs):
            raise ValueError(f"{len(self._runs)} runs of values expected, got {len(runs)}")
        names, formats, offsets = ["sec", "nsec"], ["<i4", "<u4"], [4, 8]
        for k, ((off, m), values) in enumerate(zip(self._runs, runs)):
            if np.shape(values) != (n, m):
                raise ValueError(f"run {k}: {n} rows of {m} values expected, got shape {np.shape(values)}")
            names.append(f"run{k}")
            formats.append(f"({m},)<f8")
            offsets.append(off)
        rows = np.tile(np.frombuffer(self._blob, np.uint8), (n, 1))
        view = rows.view(np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": size}))[:, 0]
        sec, nsec = np.divmod(np.asarray(stamps_ns, np.int64), 1_000_000_000)
        view["sec"], view["nsec"] = sec, nsec
        for k, values in enumerate(runs):
            view[f"run{k}"] = values
        whole = rows.tobytes()
        return [whole[i : i + size] for i in range(0, n * size, size)]


class JointStateWriter(_Template):
    """sensor_msgs/JointState CDR of fixed names: pack(stamp_ns, positions[, velocities])."""

    def __init__(self, names: Sequence[str], velocities: bool = False, frame_id: str = "") -> None:
        n = len(names)
        blob, p_off, v_off = _joint_state_layout(0, names, [0.0] * n, [0.0] * n if velocities else [], frame_id)
        super().__init__(bytes(blob), [(p_off, n), (v_off, n)] if velocities else [(p_off, n)])


class PoseStampedWriter(_Template):
    """geometry_msgs/PoseStamped CDR in one frame: pack(stamp_ns, (px, py, pz, qx, qy, qz, qw))."""

    def __init__(self, frame_id: str) -> None:
        self.frame_id = frame_id
        blob = pack_pose_stamped(0, (0.0,) * 7, frame_id)
        super().__init__(blob, [(len(blob) - 56, 7)])


def pack_string(text: str) -> bytes:
    e = text.encode("utf-8") + b"\x00"
    return b"\x00\x01\x00\x00" + U32.pack(len(e)) + e


def _string_bytes(buf: bytearray, text: str) -> None:
    _pad(buf, 4)
    e = text.encode("utf-8") + b"\x00"
    buf.extend(U32.pack(len(e)) + e)


def pack_tf_messages(stamps_ns: Any, frames: Sequence[tuple[str, str]], translations: Any, quaternions: Any) -> Any:
    """tf2_msgs/TFMessage CDR for N messages of K transforms each, in bulk: an (N, size) uint8 array.

    frames: the K (parent, child) pairs, the same in every message; translations (N, K, 3) and
    quaternions (N, K, 4, x y z w). One message is laid out once; the stamps and the 7 numbers
    of each transform are then written into every row at their offsets (all rows share the layout).
    """
    import numpy as np

    p = np.asarray(translations, dtype=float)
    q = np.asarray(quaternions, dtype=float)
    n, k = p.shape[0], len(frames)
    if p.shape[1:] != (k, 3) or q.shape != (n, k, 4):
        raise ValueError(f"translations must be (N, {k}, 3) and quaternions (N, {k}, 4), got {p.shape}, {q.shape}")
    b = bytearray(b"\x00\x01\x00\x00" + U32.pack(k))
    stamp_at, value_at = [], []
    for parent, child in frames:
        _pad(b, 4)
        stamp_at.append(len(b))
        b.extend(_STAMP.pack(0, 0))
        _string_bytes(b, parent)
        _string_bytes(b, child)
        _pad(b, 8)
        value_at.append(len(b))
        b.extend(b"\x00" * 56)
    block = np.tile(np.frombuffer(bytes(b), dtype=np.uint8), (n, 1))
    ns = np.asarray(stamps_ns, dtype=np.int64)
    stamp = np.empty((n, 2), dtype="<u4")
    stamp[:, 0] = (ns // 1_000_000_000).astype(np.int64).astype("<i4").view("<u4")
    stamp[:, 1] = ns % 1_000_000_000
    values = np.empty((n, k, 7), dtype="<f8")
    values[..., :3] = p
    values[..., 3:] = q
    for j in range(k):
        block[:, stamp_at[j] : stamp_at[j] + 8] = stamp.view(np.uint8).reshape(n, 8)
        block[:, value_at[j] : value_at[j] + 56] = np.ascontiguousarray(values[:, j]).view(np.uint8).reshape(n, 56)
    return block


class Vector3StampedWriter(_Template):
    """geometry_msgs/Vector3Stamped CDR in one frame: pack(stamp_ns, (x, y, z))."""

    def __init__(self, frame_id: str) -> None:
        blob = pack_vector3_stamped(0, (0.0,) * 3, frame_id)
        super().__init__(blob, [(len(blob) - 24, 3)])
