"""A node's clock read cheaply enough for callbacks at 1 kHz."""

from __future__ import annotations

import time
from typing import Any

from rclpy.node import Node


class NodeClock:
    """A node's clock now, in ns: time.time_ns() (what the node's ROS clock reads) unless
    use_sim_time made that clock follow /clock.

    rclpy's ROSClock.now() builds a Time object and ros_time_is_active takes a lock and calls C
    (several calls a cycle); whether ROS time is active is read here only when use_sim_time is
    set, so switching it at run time still takes effect at once."""

    __slots__ = ("_clock", "_sim")
    _clock: Any  # a ROSClock (its type says Clock)

    def __init__(self, node: Node) -> None:
        self._clock = node.get_clock()
        self._sim = bool(self._clock.ros_time_is_active)
        node.add_post_set_parameters_callback(self._on_set)

    def _on_set(self, params: list[Any]) -> None:
        if any(p.name == "use_sim_time" for p in params):
            self._sim = bool(self._clock.ros_time_is_active)

    def __call__(self) -> int:
        return self._clock.now().nanoseconds if self._sim else time.time_ns()
