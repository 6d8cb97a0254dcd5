"""The b-CAP session the driver runs on a real controller.

Session: Service_Start, Controller_Connect, Controller_GetRobot, ClearError, TakeArm,
Motor on, HighCurJntEx (the measured joints seed the command: no jump at start),
slvChangeMode, then slvMove per cycle; on the way out slvChangeMode 0, Motor off,
GiveArm, releases, Service_Stop. Angles on the wire are degrees.

Link budget: a slvMove request is 134 bytes with the CRC, its reply 92; at 10 bits
a byte a round trip is 226 * 10 / baud s: 58.9 ms at 38400 baud (~17 Hz), 19.6 ms
at 115200 (~51 Hz). The controller's own slave cycle is 8 ms, so over serial the
driver streams at what the link sustains and interpolates between IK commands.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

from .client import BcapClient

SLVMOVE_REQUEST_BYTES = 134
SLVMOVE_REPLY_BYTES = 92


def link_rate_hz(baud: int) -> float:
    """slvMove round trips per second a serial line of ``baud`` can carry (8N1: 10 bits a byte)."""
    return baud / (10.0 * (SLVMOVE_REQUEST_BYTES + SLVMOVE_REPLY_BYTES))


@dataclass
class Handles:
    controller: int
    robot: int
    error_var: int


class BcapArm:
    """A VS-6577 on a b-CAP link (serial device or socket:// URL)."""

    def __init__(self, client: BcapClient, slave_mode: int = 0x202) -> None:
        self.c = client
        self.slave_mode = slave_mode
        self.h: Handles | None = None

    def start(self) -> list[float]:
        """Open the session and enter slave mode; returns the measured joints (rad)."""
        c = self.c
        c.service_start()
        hc = c.controller_connect("vs6577", "CaoProv.DENSO.VRC", "localhost", "")
        hr = c.controller_get_robot(hc, "Robot", "")
        hv = c.controller_get_variable(hc, "@ERROR_CODE", "")
        self.h = Handles(hc, hr, hv)
        c.controller_execute(hc, "ClearError")
        c.robot_execute(hr, "TakeArm", [0, 0])
        c.robot_execute(hr, "Motor", [1, 0])
        q = self.measured()
        c.robot_execute(hr, "slvChangeMode", self.slave_mode)
        return q

    def measured(self) -> list[float]:
        assert self.h is not None
        vals = self.c.robot_execute(self.h.robot, "HighCurJntEx")
        return [math.radians(v) for v in list(vals)[1:7]]

    def move(self, q: Sequence[float]) -> list[float]:
        """One slave-mode set-point (rad); returns the joints the controller reports (rad)."""
        assert self.h is not None
        back = self.c.slv_move(self.h.robot, [math.degrees(v) for v in q])
        return [math.radians(v) for v in back[:6]]

    def error_code(self) -> int:
        assert self.h is not None
        return int(self.c.variable_get_value(self.h.error_var))

    def stop(self) -> None:
        """E-stop over the link: Robot_Halt."""
        if self.h is not None:
            self.c.robot_halt(self.h.robot)

    def close(self) -> None:
        """Leave slave mode and release everything; best effort (the link may be gone)."""
        h, c = self.h, self.c
        steps = []
        if h is not None:
            steps = [
                lambda: c.robot_execute(h.robot, "slvChangeMode", 0),
                lambda: c.robot_execute(h.robot, "Motor", [0, 0]),
                lambda: c.robot_execute(h.robot, "GiveArm"),
                lambda: c.variable_release(h.error_var),
                lambda: c.robot_release(h.robot),
                lambda: c.controller_disconnect(h.controller),
            ]
        steps.append(c.service_stop)
        for s in steps:
            try:
                s()
            except Exception:
                pass
        self.h = None
        time.sleep(0)
