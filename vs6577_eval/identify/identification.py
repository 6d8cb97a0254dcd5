"""An identification: the fits of the six joints from one or more runs, and the servo they make."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vs6577_driver.servo_params import ServoParams
from vs6577_kinematics.model import VS6577, RobotModel

from ..bag.read import BagData
from .fit import JointFit
from .segment import IdentifyError, segment
from .workers import fit_all


@dataclass
class Identification:
    joints: list[JointFit]
    sources: list[str]
    modes: list[str]
    command_delay_s: list[float]
    seconds: float = 0.0

    def servo(self, model: RobotModel = VS6577) -> ServoParams:
        """The fitted servo; a joint that could not be identified takes the median of the others."""
        fitted = [j for j in self.joints if j.identified]
        if not fitted:
            raise IdentifyError("no joint moved enough to identify its servo")

        def col(name: str) -> tuple[float, ...]:
            med = float(np.median([getattr(j, name) for j in fitted]))
            return tuple(float(getattr(j, name)) if j.identified else med for j in self.joints)

        counts = [j.encoder_counts for j in fitted]
        common = max(set(counts), key=counts.count)
        # never above the model's: a fitted limit beyond the arm's own is the model's bound that engaged
        vel = tuple(min(j.velocity_limit or math.inf, model.velocity[i]) for i, j in enumerate(self.joints))
        acc = tuple(min(j.acceleration_limit or math.inf, model.acceleration[i]) for i, j in enumerate(self.joints))
        return ServoParams(
            natural_hz=col("natural_hz"),
            damping=col("damping"),
            dead_time_s=tuple(max(0.0, d) for d in col("dead_time_s")),
            encoder_counts=tuple(j.encoder_counts if j.identified else common for j in self.joints),
            noise_rad=col("noise_rad"),
            velocity_limit=vel,
            acceleration_limit=acc,
        )


def identify(
    datas: Sequence[BagData], names: Sequence[str], model: RobotModel = VS6577, workers: int = 2
) -> Identification:
    """Each joint's servo fitted from the runs (one BagData each, ``names`` for the messages), on
    ``workers`` processes. A process that fits sets BLAS to one thread first (vs6577_eval.blas)."""
    t0 = time.perf_counter()
    segs = [segment(d, n) for d, n in zip(datas, names)]
    fits = fit_all(segs, workers)
    return Identification(
        joints=fits,
        sources=list(names),
        modes=[s.mode for s in segs],
        command_delay_s=[s.command_delay_s for s in segs],
        seconds=time.perf_counter() - t0,
    )
