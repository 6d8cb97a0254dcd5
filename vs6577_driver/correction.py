"""A learned joint correction (``vs6577 learn``'s correction.npz) as the driver applies it: each
reference sample's command plus that sample's correction.

The reference's samples are stamped t0 + k / rate (trajectory_windows says t0, the rate and how
many there are); a command stamped there is sample k's. A correction learned on another reference
(another path, profile or rate: another sample count or name) is refused, never stretched.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vs6577_driver.servo_params import ServoParams

NS = 1_000_000_000


def model_json(servo: ServoParams | None) -> str:
    """The servo model a correction was learned on top of, as its file keeps it ('' unshaped)."""
    return json.dumps(dataclasses.asdict(servo)) if servo is not None else ""


class CorrectionError(ValueError):
    """A correction file that cannot be read, or that was learned on another reference."""


@dataclass(frozen=True)
class Correction:
    rad: np.ndarray  # (N, 6) per reference sample
    path: str  # the reference it was learned on (its name)
    feedforward_model: str  # JSON of the servo model whose shaping it was learned on top of ('' none)
    label: str  # "FILE sha256:HEX", for driver_status and the report
    feedforward_filter_hz: float = 0.0  # the cutoff of the reference's filter in that shaping (0: none)

    @classmethod
    def load(cls, file: str | Path) -> Correction:
        p = Path(file)
        what = "the .npz `vs6577 learn` writes"
        missing: list[str] = []
        try:
            digest = hashlib.sha256(p.read_bytes()).hexdigest()
            if not zipfile.is_zipfile(p):
                raise CorrectionError(f"{file} is not a correction ({what}: correction_rad, path, samples, ...)")
            with np.load(p) as z:
                missing = [k for k in ("correction_rad", "path", "samples", "feedforward_model") if k not in z.files]
                if not missing:
                    rad = np.asarray(z["correction_rad"], dtype=float)
                    path, samples = str(z["path"]), int(z["samples"])
                    model = str(z["feedforward_model"])
                    # a file of a learning before the filter existed: shaped without it
                    cutoff = float(z["feedforward_filter_hz"]) if "feedforward_filter_hz" in z.files else 0.0
        except CorrectionError:
            raise
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            raise CorrectionError(f"cannot read the correction {file}: {exc}") from None
        if missing:
            raise CorrectionError(f"the correction {file} has no {', '.join(missing)}: it is not {what}")
        if rad.ndim != 2 or rad.shape != (samples, 6) or not np.isfinite(rad).all():
            raise CorrectionError(f"the correction {file} is not {samples} finite rows of 6 joints")
        return cls(rad, path, model, f"{file} sha256:{digest}", cutoff)

    def feedforward_servo(self) -> ServoParams | None:
        """The servo model whose shaping the correction was learned on top of (None: unshaped)."""
        if not self.feedforward_model:
            return None
        kw: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(self.feedforward_model).items()
        }
        return ServoParams(**kw)

    def shaping(self) -> str:
        """What it was learned on top of, in words: "unshaped commands", "shaped commands" or
        "shaped commands, the reference filtered at 20 Hz"."""
        if not self.feedforward_model:
            return "unshaped commands"
        cut = self.feedforward_filter_hz
        return "shaped commands" + (f", the reference filtered at {cut:g} Hz" if cut else "")

    def fits(self, name: str, samples: int) -> str:
        """Why it does not fit a reference of that name and sample count ('' when it does)."""
        if samples != len(self.rad) or (name and self.path and name != self.path):
            return (
                f"the correction was learned on {self.path!r} ({len(self.rad)} samples); this reference is "
                f"{name!r} ({samples} samples): learn it again for this path"
            )
        return ""


class Applied:
    """A correction bound to one run's reference (its trajectory_windows)."""

    def __init__(self, c: Correction, windows: dict[str, Any]) -> None:
        why = c.fits(str(windows.get("profile", {}).get("name", "")), int(windows["samples"]))
        if why:
            raise CorrectionError(why)
        self.rad = c.rad
        self.t0_ns = int(windows["t0_ns"])
        self.rate_hz = float(windows["rate_hz"])

    def at(self, stamp_ns: int) -> np.ndarray | None:
        """The correction of the sample stamped stamp_ns (None: not a sample of the reference)."""
        k = round((stamp_ns - self.t0_ns) * self.rate_hz / NS)
        if 0 <= k < len(self.rad):
            row: np.ndarray = self.rad[k]
            return row
        return None
