"""Reading the few fields we need straight from CDR bytes (little-endian XCDR1, as rmw writes them).

Deserialising a whole message in Python costs tens of microseconds; these
readers take the stamp and the numbers with struct at the layout's offsets.
Checked against rosbags' deserialiser in the tests.
"""

from __future__ import annotations

import struct

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_POSE = struct.Struct("<7d")
_VEC3 = struct.Struct("<3d")


class CdrError(ValueError):
    """Bytes that are not the CDR message they were said to be."""


def _check_header(buf: bytes | memoryview, min_len: int = 16) -> None:
    if len(buf) < min_len or buf[1] != 0x01:
        raise CdrError("not a little-endian CDR message (bad encapsulation header or too short)")


def _after_header(buf: bytes | memoryview) -> tuple[int, int]:
    """(stamp in ns, offset just past the frame_id string)."""
    sec, nsec = _STAMP.unpack_from(buf, 4)
    (n,) = _U32.unpack_from(buf, 12)
    end = 16 + n
    if n == 0 or end > len(buf):
        raise CdrError("frame_id string runs past the end of the message")
    return sec * 1_000_000_000 + nsec, end


def _align(off: int, n: int) -> int:
    # alignment counts from the end of the 4-byte encapsulation header
    return 4 + ((off - 4 + n - 1) & ~(n - 1))


def stamp_ns(buf: bytes | memoryview) -> int:
    _check_header(buf, 12)
    sec, nsec = _STAMP.unpack_from(buf, 4)
    return sec * 1_000_000_000 + nsec


def pose_stamped(buf: bytes | memoryview) -> tuple[int, tuple[float, ...]]:
    """geometry_msgs/PoseStamped -> (stamp ns, (px, py, pz, qx, qy, qz, qw))."""
    _check_header(buf)
    t, off = _after_header(buf)
    off = _align(off, 8)
    if off + 56 > len(buf):
        raise CdrError("PoseStamped too short")
    return t, _POSE.unpack_from(buf, off)


def vector3_stamped(buf: bytes | memoryview) -> tuple[int, tuple[float, float, float]]:
    _check_header(buf)
    t, off = _after_header(buf)
    off = _align(off, 8)
    if off + 24 > len(buf):
        raise CdrError("Vector3Stamped too short")
    return t, _VEC3.unpack_from(buf, off)


def joint_state(buf: bytes | memoryview) -> tuple[int, list[str], tuple[float, ...], tuple[float, ...]]:
    """sensor_msgs/JointState -> (stamp ns, names, positions, velocities)."""
    _check_header(buf)
    t, off = _after_header(buf)
    off = _align(off, 4)
    (count,) = _U32.unpack_from(buf, off)
    off += 4
    names = []
    for _ in range(count):
        off = _align(off, 4)
        (n,) = _U32.unpack_from(buf, off)
        names.append(bytes(buf[off + 4 : off + 3 + n]).decode("utf-8"))
        off += 4 + n
    arrays = []
    for _ in range(2):
        off = _align(off, 4)
        (m,) = _U32.unpack_from(buf, off)
        off += 4
        if m:
            off = _align(off, 8)
        if off + 8 * m > len(buf):
            raise CdrError("JointState array runs past the end of the message")
        arrays.append(struct.unpack_from(f"<{m}d", buf, off))
        off += 8 * m
    return t, names, arrays[0], arrays[1]


def string(buf: bytes | memoryview) -> str:
    _check_header(buf, 9)
    (n,) = _U32.unpack_from(buf, 4)
    if 8 + n > len(buf) + 1 or n == 0:
        raise CdrError("String runs past the end of the message")
    return bytes(buf[8 : 8 + n - 1]).decode("utf-8")
