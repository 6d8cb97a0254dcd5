"""The simulated servo's parameters: ServoParams, checked when made, and the servo YAML file
(the driver's servo_config, `vs6577 offline --servo`, `vs6577 identify`'s output)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from vs6577_kinematics.model import VS6577, RobotModel


class ServoConfigError(ValueError):
    """A servo parameter outside what is allowed."""


PER_JOINT = ("natural_hz", "damping", "dead_time_s", "backlash_rad", "encoder_counts", "noise_rad")
# what each parameter takes, here and as the driver's parameter of that name
RANGES: dict[str, tuple[float, float]] = {
    "natural_hz": (0.1, 200.0),
    "damping": (0.1, 10.0),
    "dead_time_s": (0.0, 1.0),
    "backlash_rad": (0.0, 0.1),
    "noise_rad": (0.0, 0.1),
    "encoder_counts": (0, 1 << 31),  # 0: no quantisation
    "seed": (0, (1 << 31) - 1),
}


# relative: a limit this close above the model's is the model's, printed with fewer digits
ROUNDING = 1e-5


@dataclass(frozen=True)
class ServoParams:
    """Servo model parameters. Angles rad, times s.

    Each of PER_JOINT is one value for all six joints or a list of six (J1..J6): a servo
    identified from a real arm (`vs6577 identify`) differs from joint to joint.
    """

    natural_hz: float | tuple[float, ...] = 4.0  # position-loop bandwidth; circle lag 2*zeta/(2 pi natural_hz)
    damping: float | tuple[float, ...] = 1.0
    dead_time_s: float | tuple[float, ...] = 0.0  # whole periods on the command, any fraction on the reading
    backlash_rad: float | tuple[float, ...] = 0.0
    encoder_counts: int | tuple[int, ...] = 0  # counts per revolution at the joint; 0 = no quantisation
    noise_rad: float | tuple[float, ...] = 0.0  # std of Gaussian measurement noise
    seed: int = 0
    velocity_limit: tuple[float, ...] = field(default_factory=lambda: VS6577.velocity)
    acceleration_limit: tuple[float, ...] = field(default_factory=lambda: VS6577.acceleration)

    def __post_init__(self) -> None:
        for name in PER_JOINT:
            v = getattr(self, name)
            if isinstance(v, (list, tuple)):
                if len(v) != 6:
                    raise ServoConfigError(f"{name} takes one value or a list of 6 (J1..J6), got {len(v)} values")
                object.__setattr__(self, name, tuple(v))
            for x in self.joint(name):
                if name == "encoder_counts":
                    _check_integer(name, x, " (0 = off)")
                else:
                    _check_range(name, x, *RANGES[name])
        _check_integer("seed", self.seed)
        for name in ("velocity_limit", "acceleration_limit"):
            v = getattr(self, name)
            if len(v) != 6 or not all(math.isfinite(x) and x > 0 for x in v):
                raise ServoConfigError(f"{name} needs 6 positive finite values (rad/s or rad/s^2), got {v!r}")

    def joint(self, name: str) -> tuple[Any, ...]:
        """A PER_JOINT parameter as six values, J1..J6."""
        v = getattr(self, name)
        return tuple(v) if isinstance(v, tuple) else (v,) * 6

    @classmethod
    def from_dict(cls, data: dict[str, Any], model: RobotModel = VS6577) -> ServoParams:
        """From a YAML mapping; unknown keys are refused so a typo cannot pass silently."""
        allowed = {f.name for f in fields(cls)}
        unknown = set(data) - allowed
        if unknown:
            raise ServoConfigError(f"unknown servo parameter(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
        kw = dict(data)
        kw.setdefault("velocity_limit", model.velocity)
        kw.setdefault("acceleration_limit", model.acceleration)
        for name, bound, unit in (
            ("velocity_limit", model.velocity, "rad/s"),
            ("acceleration_limit", model.acceleration, "rad/s^2"),
        ):
            given = kw[name]
            if not isinstance(given, (list, tuple)) or len(given) != 6:
                raise ServoConfigError(f"{name} needs 6 values (J1..J6, {unit}), got {given!r}")
            # the model's own value written with fewer digits (as identify writes it) is the model's
            values = [float(x) for x in given]
            kw[name] = tuple(b if b < x <= b * (1 + ROUNDING) else x for x, b in zip(values, bound))
            over = [j for j in range(6) if not kw[name][j] <= bound[j]]
            if over:
                j = over[0]
                raise ServoConfigError(
                    f"{name} of J{j + 1} is {kw[name][j]:g} {unit}, above the robot model's {bound[j]:.6g}: a "
                    "servo never moves faster than the arm's limits (raise them in the robot model if the arm is)"
                )
        for name in PER_JOINT:
            if isinstance(kw.get(name), list):
                kw[name] = tuple(kw[name])
        return cls(**kw)


SERVO_KEYS = ("natural_hz", "damping", "dead_time_s", "backlash_rad", "encoder_counts", "noise_rad", "seed")


def load_servo_file(path: str | Path, model: RobotModel = VS6577) -> ServoParams:
    """ServoParams from a YAML file (a mapping, optionally under a `servo:` key); ServoConfigError saying
    what is wrong with it. The driver's servo_config and `vs6577 offline --servo` read this."""
    from vs6577_common import config_yaml

    path = Path(path)
    try:
        data = config_yaml.read(path, "servo file")
    except config_yaml.ConfigError as exc:
        raise ServoConfigError(str(exc)) from None
    if isinstance(data, dict) and isinstance(data.get("servo"), dict):
        data = data["servo"]
    if not isinstance(data, dict):
        raise ServoConfigError(f"{path} must hold a mapping of servo parameters ({', '.join(SERVO_KEYS)}, ...)")
    try:
        return ServoParams.from_dict(data, model)
    except ServoConfigError as exc:
        raise ServoConfigError(f"{path}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ServoConfigError(f"{path}: a value has the wrong type ({exc})") from None


def _check_integer(name: str, value: Any, what: str = "") -> None:
    lo, hi = RANGES[name]
    if not (isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi):
        raise ServoConfigError(f"{name} must be an integer in [{int(lo)}, {int(hi)}]{what}, got {value!r}")


def _check_range(name: str, value: float, lo: float, hi: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        raise ServoConfigError(f"{name} must be in [{lo:g}, {hi:g}], got {value!r}")
