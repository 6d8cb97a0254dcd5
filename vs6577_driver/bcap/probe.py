"""`vs6577 probe`: a first contact with a controller that moves nothing.

It opens the b-CAP link, reads what the controller says of itself (its version and type, where it
answers), the robot's joints and its error state, says which slave modes the generation accepts
and whether the link can keep the 8 ms cycle, and closes the link. It never takes the arm, turns
the motors on or enters slave mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from . import rc
from .client import BcapClient, is_ethernet
from .codec import BcapError
from .session import slave_mode_refusal

# controller variables asked for; a controller that has no such variable says so, and the probe
# reports it as unknown (assumed names: ORiN's @-variables)
VARIABLES = ("@VERSION", "@TYPE_NAME")


@dataclass
class ProbeResult:
    port: str
    generation: str
    variables: dict[str, str] = field(default_factory=dict)
    joints_deg: list[float] = field(default_factory=list)
    error_code: int | None = None
    slave_modes: list[int] = field(default_factory=list)
    slave_mode_refusal: str | None = None

    def text(self) -> str:
        lines = [f"controller on {self.port} ({self.generation})"]
        lines += [f"  {k}: {v}" for k, v in self.variables.items()]
        lines.append("  joints (deg): " + ", ".join(f"{v:.3f}" for v in self.joints_deg))
        if self.error_code is None:
            lines.append("  error: unknown (@ERROR_CODE not readable)")
        else:
            lines.append(f"  error: {'none' if not self.error_code else rc.describe(self.error_code)}")
        lines.append("  slave modes this generation accepts: " + ", ".join(f"0x{m:03X}" for m in self.slave_modes))
        lines.append(f"  slave mode on this link: {self.slave_mode_refusal or 'possible (8 ms cycle)'}")
        lines.append("  nothing was moved; the link is closed")
        return "\n".join(lines)


def probe(port: str, baud: int = 38400, generation: str = "rc8", timeout_s: float = 3.0) -> ProbeResult:
    """Read the controller; BcapError or OSError if the link or the controller fails."""
    gen = rc.GENERATIONS[generation]
    res = ProbeResult(port, gen.name, slave_modes=sorted(gen.modes))
    res.slave_mode_refusal = None if is_ethernet(port) else slave_mode_refusal(baud)
    client = BcapClient.connect(port, baud, timeout=timeout_s)
    handles: list[tuple[str, int]] = []
    try:
        client.service_start()
        hc = client.controller_connect("vs6577-probe", "CaoProv.DENSO.VRC", "localhost", "")
        handles.append(("controller", hc))
        for name in VARIABLES:
            try:
                hv = client.controller_get_variable(hc, name, "")
                handles.append(("variable", hv))
                res.variables[name] = str(client.variable_get_value(hv))
            except BcapError as exc:
                res.variables[name] = f"unknown ({rc.describe(exc.hresult)})"
        try:
            he = client.controller_get_variable(hc, "@ERROR_CODE", "")
            handles.append(("variable", he))
            res.error_code = int(client.variable_get_value(he))
        except (BcapError, TypeError, ValueError):
            res.error_code = None
        hr = client.controller_get_robot(hc, "Robot", "")
        handles.append(("robot", hr))
        vals = client.robot_execute(hr, "HighCurJntEx")
        res.joints_deg = [float(v) for v in list(vals)[1:7]]
        if not all(math.isfinite(v) for v in res.joints_deg):
            raise ValueError(f"the controller reported joints that are not finite: {res.joints_deg}")
    finally:
        for kind, h in reversed(handles):
            try:
                if kind == "variable":
                    client.variable_release(h)
                elif kind == "robot":
                    client.robot_release(h)
                else:
                    client.controller_disconnect(h)
            except Exception:
                pass
        try:
            client.service_stop()
        except Exception:
            pass
        client.close()
    return res
