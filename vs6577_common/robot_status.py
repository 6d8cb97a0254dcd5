"""The driver's robot status on ``robot_status`` (std_msgs/String, JSON, latched): what a client
waits on before it sends a goal, in one schema.

No message of the standard ROS 2 distribution carries this. The fields follow ROS-Industrial's
industrial_msgs/RobotStatus (mode, e_stopped, drives_powered, motion_possible, in_motion,
in_error, error_code), with TriState values as true/false, and add what that message lacks: the
error text, the speed scaling factor and the driver's mode.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from typing import Any

from vs6577_common.driver_status import StatusError


@dataclass(frozen=True)
class RobotStatus:
    stamp_ns: int  # when the driver published it (its clock)
    driver_mode: str = "unknown"  # "sim" or "serial"
    # industrial_msgs/RobotMode: "auto" (the driver commands the arm), "manual" (the pendant has it,
    # or the driver is disabled), "unknown"
    mode: str = "unknown"
    e_stopped: bool = False
    drives_powered: bool = False  # sim: the servo runs; serial: the link is in its motion mode
    motion_possible: bool = False  # a goal or command sent now is followed
    in_motion: bool = False  # the measured joints move (any joint faster than 1 mrad/s)
    in_error: bool = False
    error_code: int = 0  # the controller's error code (0: none, or not known)
    error_text: str = ""
    speed_scaling: float = 1.0  # the factor trajectories run at now

    def to_json(self) -> str:
        return json.dumps(asdict(self), separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> RobotStatus:
        try:
            data: Any = json.loads(text)
        except ValueError as exc:
            raise StatusError(f"robot_status is not JSON: {exc}") from None
        if not isinstance(data, dict) or "stamp_ns" not in data:
            raise StatusError("robot_status has no stamp_ns")
        known = {f.name: f for f in fields(cls)}
        kwargs = {}
        for k, v in data.items():
            if k in known:
                want = type(getattr(cls(stamp_ns=0), k))
                if want is float and isinstance(v, int) and not isinstance(v, bool):
                    v = float(v)
                if not isinstance(v, want) or (want is int and isinstance(v, bool)):
                    raise StatusError(f"robot_status field {k} is {v!r}, not {want.__name__}")
                kwargs[k] = v
        return cls(**kwargs)
