"""How long a thread waits for the GIL while a SCHED_FIFO thread of its process keeps a core busy.

    .venv/bin/python benchmarks/fifo_share.py [--seconds 10]

Linux holds off a real-time thread that keeps a core busy for the share it keeps for normal
tasks (the fair server since 6.12, RT throttling before: 50 ms a second by default). A thread
held off while it holds the GIL holds off every thread of its process with it. Each record is the
longest wait of a thread that sleeps 0.5 ms in a loop, beside a SCHED_FIFO thread busy in Python
for the given share of each 10 ms (0: none). Prints one JSON record per line; needs the privilege
to use SCHED_FIFO.
"""

from __future__ import annotations

import argparse
import json
import os
import threading
import time


def longest_wait(seconds: float, busy: float) -> tuple[float, int]:
    """The sleeper's longest oversleep (s) and how many exceeded 10 ms."""
    out: list[tuple[float, int]] = []

    def sleeper() -> None:
        worst, over = 0.0, 0
        last = time.monotonic()
        end = last + seconds
        while last < end:
            time.sleep(0.0005)
            now = time.monotonic()
            late = now - last - 0.0005
            worst, over, last = max(worst, late), over + (late > 0.010), now
        out.append((worst, over))

    t = threading.Thread(target=sleeper)
    t.start()
    while t.is_alive():
        start = time.monotonic()
        while time.monotonic() - start < 0.010 * busy:
            sum(range(100))
        if busy < 1.0:
            time.sleep(0.010 * (1.0 - busy))
    t.join()
    return out[0]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="per share (default 10)")
    a = ap.parse_args()
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))  # the sleeper takes it over
    except OSError as exc:
        print(json.dumps({"error": f"SCHED_FIFO not allowed: {exc}"}))
        return 1
    for busy in (0.0, 0.9, 1.0):
        worst, over = longest_wait(a.seconds, busy)
        print(json.dumps({"name": "gil_wait_beside_fifo_thread", "busy_share": busy, "value": round(worst * 1e3, 2),
                          "unit": "ms", "waits_over_10_ms": over, "seconds": a.seconds}), flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
