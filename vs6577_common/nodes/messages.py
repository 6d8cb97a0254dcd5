"""Message classes by their ROS type names, as the interface table writes them."""

from __future__ import annotations

import importlib
from typing import Any


def message_class(type_name: str) -> Any:
    """The rclpy message class of a ROS type name such as "geometry_msgs/msg/PoseStamped"."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)
