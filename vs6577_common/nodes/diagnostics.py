"""Refusals and errors of a node on ``/diagnostics``, once a second."""

from __future__ import annotations

import math
import time

from rclpy.node import Node

from vs6577_common.nodes.qos import DIAGNOSTICS_QOS
from vs6577_common.topics import DIAGNOSTICS


class Diagnostics:
    """Counts refusals by reason and publishes a DiagnosticArray on ``/diagnostics`` once a second.

    Level is WARN while refusals happened in the last period, OK otherwise;
    ``error(...)`` latches ERROR until ``clear_error()``.
    """

    def __init__(self, node: Node, name: str, period_s: float = 1.0) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.node = node
        self.name = name
        self.counts: dict[str, int] = {}
        self.values: dict[str, str] = {}
        self.last_reason = ""
        self._recent = 0
        self._error: str | None = None
        # an error that was raised and cleared between two reports must still be reported
        self._error_since_report: str | None = None
        self.errors = 0
        self._logged: dict[str, float] = {}
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAGNOSTICS_QOS)
        node.create_timer(period_s, self.publish)

    def refuse(self, reason_key: str, detail: str) -> None:
        """Count one refused input; log it, rate-limited so a flood cannot swamp the log."""
        self.counts[reason_key] = self.counts.get(reason_key, 0) + 1
        self.last_reason = detail
        self._recent += 1
        # at most one line per reason and second, so one flood cannot hide another reason
        now = time.monotonic()
        if now - self._logged.get(reason_key, -math.inf) >= 1.0:
            self._logged[reason_key] = now
            self.node.get_logger().warning(f"refused ({reason_key}): {detail} [{self.counts[reason_key]} so far]")

    def error(self, message: str) -> None:
        self._error = message
        self._error_since_report = message
        self.errors += 1
        self.values["errors"] = str(self.errors)
        self.values["last_error"] = message
        self.node.get_logger().error(message)

    def clear_error(self) -> None:
        self._error = None

    @property
    def active_error(self) -> str:
        """The latched error ('' when none)."""
        return self._error or ""

    def publish(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        st = DiagnosticStatus()
        st.name = f"{self.node.get_fully_qualified_name().lstrip('/')}: {self.name}"
        st.hardware_id = "vs6577"
        if self._error:
            st.level, st.message = DiagnosticStatus.ERROR, self._error
        elif self._error_since_report:
            st.level, st.message = DiagnosticStatus.ERROR, f"recovered from: {self._error_since_report}"
        elif self._recent:
            st.level, st.message = (
                DiagnosticStatus.WARN,
                f"{self._recent} refused in the last period; last: {self.last_reason}",
            )
        else:
            st.level, st.message = DiagnosticStatus.OK, "ok"
        self._recent = 0
        self._error_since_report = None
        st.values = [KeyValue(key=f"refused_{k}", value=str(v)) for k, v in sorted(self.counts.items())]
        st.values += [KeyValue(key=k, value=v) for k, v in sorted(self.values.items())]
        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        arr.status = [st]
        self.pub.publish(arr)
