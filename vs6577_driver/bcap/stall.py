"""A test fault of the emulator: a joint that blocks (as against an obstacle) some time after the
motors went on. Nothing reports it, as nothing would on the arm until its deviation check: the
driver's path tolerance is what sees it (test/integration/test_follow_joint_trajectory.py)."""

from __future__ import annotations

from vs6577_driver.servo import ServoModel


class Stall:
    def __init__(self, joint: int, after_s: float) -> None:
        self.joint = joint  # 0-based
        self.after_s = after_s
        self._on_step: int | None = None
        self._held: float | None = None

    def step(self, servo: ServoModel, motor_on: bool, steps: int) -> None:
        """After each 1 ms servo step: hold the joint where it was when the stall began."""
        if not motor_on:
            self._on_step = None
            return
        if self._on_step is None:
            self._on_step = steps
        j = self.joint
        if self._held is None:
            if (steps - self._on_step) * 0.001 < self.after_s:
                return
            self._held = servo.link[j]
        servo.motor[j] = servo.link[j] = self._held
        servo.vel[j] = servo.acc[j] = 0.0
