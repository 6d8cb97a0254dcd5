"""The busiest half-second of each thread of a running process, as a share of one core.

    .venv/bin/python benchmarks/thread_cpu.py nodes.driver --seconds 120 &
    .venv/bin/vs6577 experiment --emulator tcp --no-plots --out out/run

Waits for a process whose command line contains PATTERN, samples its threads every 0.5 s from
/proc until it ends or SECONDS pass, and prints one JSON record per thread (its name, its
SCHED_FIFO priority, 0 for normal, and its peak share), busiest first. A SCHED_FIFO thread near a
whole core is held off by the kernel (benchmarks/fifo_share.py).
"""

from __future__ import annotations

import argparse
import json
import os
import time

TICK = os.sysconf("SC_CLK_TCK")


def find(pattern: str) -> int | None:
    for p in os.listdir("/proc"):
        if p.isdigit() and int(p) != os.getpid():
            try:
                cmd = open(f"/proc/{p}/cmdline").read().replace("\0", " ")
            except OSError:
                continue
            if pattern in cmd:
                return int(p)
    return None


def sample(pid: int) -> dict[int, tuple[str, int, int]]:
    """tid -> (name, real-time priority, CPU ticks so far)."""
    out = {}
    for t in os.listdir(f"/proc/{pid}/task"):
        stat = open(f"/proc/{pid}/task/{t}/stat").read()
        name = stat[stat.index("(") + 1 : stat.rindex(")")]
        f = stat[stat.rindex(")") + 2 :].split()
        out[int(t)] = (name, int(f[37]), int(f[11]) + int(f[12]))  # rt_priority, utime + stime
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pattern", help="a part of the process's command line")
    ap.add_argument("--seconds", type=float, default=120.0)
    a = ap.parse_args()
    end = time.monotonic() + a.seconds
    pid = None
    while pid is None and time.monotonic() < end:
        pid = find(a.pattern)
        time.sleep(0.1)
    if pid is None:
        print(json.dumps({"error": f"no process matching {a.pattern!r}"}))
        return 1
    peak: dict[tuple[int, str, int], float] = {}
    prev = sample(pid)
    while time.monotonic() < end:
        time.sleep(0.5)
        try:
            cur = sample(pid)
        except OSError:
            break  # the process ended
        for tid, (name, prio, ticks) in cur.items():
            if tid in prev:
                key = (tid, name, prio)
                peak[key] = max(peak.get(key, 0.0), (ticks - prev[tid][2]) / TICK / 0.5)
        prev = cur
    for (tid, name, prio), share in sorted(peak.items(), key=lambda kv: -kv[1]):
        print(json.dumps({"name": "thread_cpu_peak", "thread": name, "tid": tid, "fifo_priority": prio,
                          "value": round(100 * share), "unit": "% of a core over 0.5 s"}))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
