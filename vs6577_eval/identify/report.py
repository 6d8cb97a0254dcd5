"""An identification written out: the table `vs6577 identify` prints, its JSON, and the servo
file the driver and `vs6577 offline --servo` read."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from vs6577_kinematics.model import VS6577, RobotModel

from .identification import Identification


def table(ident: Identification) -> str:
    """Per joint: the parameters with one standard error, and the fit quality."""
    lines = [
        f"{'joint':<8} {'natural Hz':>16} {'damping':>15} {'dead time ms':>16} {'lag ms':>15} {'resid rad':>9} "
        f"{'VAF %':>8} {'v lim':>13} {'a lim':>13} {'counts':>8} {'noise rad':>9}"
    ]
    for jf in ident.joints:
        if not jf.identified:
            lines.append(f"{jf.joint:<8} {jf.note}")
            continue
        se = jf.stderr
        lines.append(
            f"{jf.joint:<8} {jf.natural_hz:8.4f} ±{se.get('natural_hz', math.inf):6.4f} {jf.damping:7.4f} "
            f"±{se.get('damping', math.inf):6.4f} {1e3 * jf.dead_time_s:8.3f} "
            f"±{1e3 * se.get('dead_time_s', math.inf):6.3f} "
            f"{1e3 * jf.lag_s:7.3f} ±{1e3 * se.get('lag_s', math.inf):6.3f} {jf.residual_rms_rad:9.2e} "
            f"{jf.vaf_percent:8.4f} {_limit(jf.velocity_limit, se.get('velocity_limit')):>13} "
            f"{_limit(jf.acceleration_limit, se.get('acceleration_limit')):>13} {jf.encoder_counts or '-':>8} "
            f"{jf.noise_rad:9.2e}"
        )
        if jf.note:
            lines.append(f"{'':<8} note: {jf.note}")
    lines.append(
        "± one standard error (residual autocorrelation accounted for). lag = 2 zeta/omega_n + dead time, what "
        "a ramp lags by. v/a lim (rad/s, rad/s^2): fitted where the data shows the limit acting, '-' where it "
        "never did. Dead time is what follows the driver's command_delay_s "
        f"({', '.join(f'{b:g}' for b in ident.command_delay_s)} s). Backlash is not fitted."
    )
    return "\n".join(lines)


def _limit(v: float | None, se: float | None) -> str:
    return "-" if v is None else f"{v:.3f}±{se if se is not None else math.inf:.3f}"


def as_dict(ident: Identification) -> dict[str, Any]:
    """JSON-able: every joint's fit, the sources and the time taken."""
    from dataclasses import asdict

    return {
        "sources": ident.sources,
        "modes": ident.modes,
        "command_delay_s": ident.command_delay_s,
        "seconds": ident.seconds,
        "joints": [_finite(asdict(j)) for j in ident.joints],
    }


def _finite(d: dict[str, Any]) -> dict[str, Any]:
    """NaN / inf (a joint that was not identified) as null, so the JSON is standard."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out[k] = _finite(v)
        elif isinstance(v, float) and not math.isfinite(v):
            out[k] = None
        else:
            out[k] = v
    return out


def _digits(values: Sequence[float], digits: int = 8) -> list[float]:
    return [float(f"{float(v):.{digits}g}") for v in values]


def to_yaml(ident: Identification, model: RobotModel = VS6577) -> str:
    """A servo file for driver.servo_config and `vs6577 offline --servo`, with the fit beside it."""
    import yaml

    sp = ident.servo(model)
    servo: dict[str, Any] = {
        "natural_hz": _digits(sp.joint("natural_hz")),
        "damping": _digits(sp.joint("damping")),
        "dead_time_s": _digits(sp.joint("dead_time_s")),
        "encoder_counts": [int(v) for v in sp.joint("encoder_counts")],
        "noise_rad": _digits(sp.joint("noise_rad")),
        "velocity_limit": _digits(sp.velocity_limit),
        "acceleration_limit": _digits(sp.acceleration_limit),
    }
    fit = {
        jf.joint: (
            {
                "stderr": {k: float(f"{v:.3g}") for k, v in jf.stderr.items()},
                "residual_rms_rad": float(f"{jf.residual_rms_rad:.4g}"),
                "vaf_percent": round(jf.vaf_percent, 5),
                "velocity_limit_engaged": jf.velocity_limit is not None,
                "acceleration_limit_engaged": jf.acceleration_limit is not None,
                "samples": jf.samples,
            }
            if jf.identified
            else {"identified": False, "note": jf.note + "; takes the median of the other joints"}
        )
        for jf in ident.joints
    }
    head = (
        "# Servo identified by `vs6577 identify` from " + ", ".join(ident.sources) + ".\n"
        "# Load it with the driver's servo_config parameter or `vs6577 offline --servo FILE`;\n"
        "# only the `servo:` mapping is read, `fit:` records how well each joint was fitted.\n"
    )
    return head + yaml.safe_dump({"servo": servo, "fit": fit}, sort_keys=False, width=120, default_flow_style=None)
