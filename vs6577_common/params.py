"""A node parameter as data: its default, what it means and what values it allows.

Pure (no rclpy): the nodes declare these (``nodes/params.py``), the experiment runner checks
``--set`` overrides and parameter files against the same specs before any process starts, and
``docs/nodes.md`` is generated from them.
"""

from __future__ import annotations

from array import array
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any


class ParameterError(ValueError):
    """A parameter value outside what is allowed (the message says what is)."""


@dataclass(frozen=True)
class Param:
    """A declared parameter: default, description, and what values are allowed."""

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    choices: Sequence[str] | None = None
    # True: the node reads it at each use, so set_parameters takes effect at once. False: read
    # at start-up only, declared read-only so that set_parameters is refused with the reason.
    dynamic: bool = False

    def allowed(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(self.choices)
        if self.lo is not None and self.hi is not None:
            return f"[{self.lo:.10g}, {self.hi:.10g}]"
        if isinstance(self.default, bool):
            return "true or false"
        if isinstance(self.default, list):
            return f"{len(self.default)} numbers"
        return "a string"

    def coerce(self, value: Any) -> Any:
        """value as the parameter's type where YAML or a command line wrote it loosely: 6 where
        6.0 is meant, [0, 0, 1.57] where a list of floats is (ROS refuses a list of mixed types)."""
        if _is_int(value) and isinstance(self.default, float):
            return float(value)
        if isinstance(self.default, list) and isinstance(value, (list, tuple, array)):
            # a set_parameters call gives a double array as array('d')
            return [float(v) if _is_int(v) else v for v in value]
        return value

    def check(self, value: Any) -> str | None:
        """None when value is allowed, else the reason."""
        if isinstance(self.default, bool):
            return None if isinstance(value, bool) else f"{self.name} must be true or false, got {value!r}"
        if isinstance(self.default, (int, float)):
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                return f"{self.name} must be a number {self.allowed()}, got {value!r}"
            if _is_int(self.default) and not _is_int(value):
                return f"{self.name} takes a whole number {self.allowed()}, got {value!r}"
            if value != value:  # NaN
                return f"{self.name} must not be NaN"
            if self.lo is not None and not (self.lo <= value <= (self.hi if self.hi is not None else value)):
                return f"{self.name}={value!r} is out of range: allowed {self.allowed()}"
        if isinstance(self.default, list):
            if not isinstance(value, list):
                return f"{self.name} takes a list of {len(self.default)} numbers, e.g. [0,0,1.5708,0,0,0]"
            if len(value) != len(self.default):
                return f"{self.name} takes {len(self.default)} numbers, got {len(value)}"
            if self.lo is not None and self.hi is not None:
                bad = [x for x in value if not (isinstance(x, (int, float)) and self.lo <= x <= self.hi)]
                if bad:
                    return f"{self.name} takes numbers in {self.allowed()}, got {bad[0]!r}"
        if self.choices is not None and value not in self.choices:
            return f"{self.name}={value!r} is not allowed: choose {self.allowed()}"
        return None


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)
