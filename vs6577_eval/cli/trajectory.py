"""`vs6577 trajectory`: the experiment's reference and joint path generated, and a summary printed."""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import numpy as np

import vs6577_kinematics as kin

from .. import reference
from .common import profile_args


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser("trajectory", help="generate the experiment's reference and joint path and print a summary")
    profile_args(sp)
    sp.add_argument("--rate", type=float, default=1024.0, help="sampling rate in Hz (default 1024)")
    sp.add_argument("--json", action="store_true", help="also print a JSON line")
    return sp


def run(args: argparse.Namespace) -> int:
    prof = reference.profile(args.profile, step=args.step, rate_hz=args.rate)
    t0 = time.perf_counter()
    traj = reference.generate(prof)
    elapsed = time.perf_counter() - t0
    q = traj.q
    dt = 1.0 / prof.rate_hz
    vel = np.abs(np.diff(q, axis=0)) / dt
    back = kin.forward_batch(q)
    fk_err = float(np.abs(back[:, :3, 3] - traj.positions).max())
    rows = []
    for i, name in enumerate(reference.PHASES):
        m = traj.phase == i
        start, end = traj.windows[name]
        rows.append((name, start, end, int(m.sum())))
    print(
        f"profile {prof.name}: {len(traj)} samples at {prof.rate_hz:g} Hz, {prof.duration_s:.3f} s"
        f"{' (step reference)' if prof.step else ''}; generated and solved in {elapsed:.3f} s"
    )
    print(f"{'phase':<11} {'start s':>9} {'end s':>9} {'samples':>8}")
    for name, start, end, n in rows:
        print(f"{name:<11} {start:9.3f} {end:9.3f} {n:8d}")
    print("joint  min deg   max deg   peak |dq/dt| deg/s")
    for j in range(6):
        print(
            f"J{j + 1}   {math.degrees(q[:, j].min()):8.2f}  {math.degrees(q[:, j].max()):8.2f}  "
            f"{math.degrees(vel[:, j].max()):10.3f}"
        )
    print(f"within joint limits: {kin.VS6577.within_limits(q.min(axis=0)) and kin.VS6577.within_limits(q.max(axis=0))}")
    if not prof.step:
        print(f"max |FK(q) - reference| = {fk_err:.3e} m")
    if args.json:
        print(json.dumps({"profile": prof.name, "samples": len(traj), "seconds": elapsed, "fk_error_m": fk_err}))
    return 0
