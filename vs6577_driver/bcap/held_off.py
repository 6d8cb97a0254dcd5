"""When the emulator itself was held off. A controller runs its cycle on time; the emulator runs
the cycles it owes when its thread next runs. While it holds a slvMove reply it looks for a free
slot every HELD_POLL_S, the first look when the request arrived (the kernel's stamp, over TCP
and UDP): a look more than a cycle after the one before means its process, or the whole
machine, did not run meanwhile. The cycles it then runs at once judge the driver's stream for a
time in which the driver could not send, its request in the emulator's hands. A fault raised in
them is said to be so on the emulator's log: it is not the driver's alone."""

from __future__ import annotations

from . import rc


class HeldOff:
    """The looks of held replies that came late: how many in slave mode, the longest, and the
    one being made (``now_s``, 0 when on time)."""

    def __init__(self) -> None:
        self.times = 0
        self.longest_s = 0.0
        self.now_s = 0.0

    def look(self, since_last_s: float, in_slave: bool) -> None:
        self.now_s = since_last_s if since_last_s > rc.CYCLE_S else 0.0
        if self.now_s and in_slave:
            self.times += 1
            self.longest_s = max(self.longest_s, self.now_s)

    def fault(self, code: int, t_s: float) -> str:
        """A fault raised at the controller's time t_s, as the emulator's log gives it."""
        text = f"{rc.describe(code)} at t = {t_s:.3f} s"
        if self.now_s:
            text += (
                f", in cycles run when the emulator looked again after {1e3 * self.now_s:.1f} ms: it was held "
                "off (its process or the machine stalled) with the driver's set-point in hand. A controller "
                "would have raised it only if the driver's host stalled as long"
            )
        return text

    def summary(self) -> str:
        return f"held off for more than a cycle with a set-point in hand in slave mode: {self.times}" + (
            f" (longest {1e3 * self.longest_s:.1f} ms)" if self.times else ""
        )
