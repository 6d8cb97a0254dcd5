"""The rclpy QoS profiles of the QoS classes in ``vs6577_common.topics`` (the one place the
QoS is written)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from vs6577_common.topics import QOS_CLASSES


def qos_profile(kind: str) -> QoSProfile:
    """The rclpy profile of a QoS class of vs6577_common.topics."""
    reliability, durability, depth = QOS_CLASSES[kind]
    return QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE if reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if durability == "transient_local" else DurabilityPolicy.VOLATILE,
    )


STREAM_QOS = qos_profile("stream")
STREAM_DEPTH = STREAM_QOS.depth
LATCHED_QOS = qos_profile("latched")
STATUS_QOS = qos_profile("status")
DIAGNOSTICS_QOS = qos_profile("diagnostics")
