"""`vs6577 trajectory`: the experiment's reference and joint path generated, and a summary printed."""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import numpy as np

import vs6577_kinematics as kin

from .common import load_reference, profile_args


def register(sub: Any) -> argparse.ArgumentParser:
    sp = sub.add_parser("trajectory", help="generate the experiment's reference and joint path and print a summary")
    profile_args(sp)
    sp.add_argument("--rate", type=float, help="sampling rate in Hz (default: the path's, 1024 for the paper)")
    sp.add_argument("--json", action="store_true", help="also print a JSON line")
    return sp


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    traj = load_reference(args, rate_hz=args.rate)
    elapsed = time.perf_counter() - t0
    q = traj.q
    vel = np.abs(np.diff(q, axis=0)) * traj.rate_hz
    back = kin.forward_batch(q)
    fk_err = float(np.abs(back[:, :3, 3] - traj.positions).max())
    w = max(11, *(len(n) for n in traj.phases))
    print(
        f"{traj.name}: {len(traj)} samples at {traj.rate_hz:g} Hz, {traj.duration_s:.3f} s"
        f"{' (step reference)' if traj.step else ''}; generated, solved and checked in {elapsed:.3f} s"
    )
    print(f"{'phase':<{w}} {'kind':<10} {'start s':>9} {'end s':>9} {'samples':>8}")
    for i, (name, kind) in enumerate(zip(traj.phases, traj.kinds, strict=True)):
        start, end = traj.windows[name]
        print(f"{name:<{w}} {kind:<10} {start:9.3f} {end:9.3f} {int((traj.phase == i).sum()):8d}")
    print("joint  min deg   max deg   peak |dq/dt| deg/s")
    for j in range(6):
        print(
            f"J{j + 1}   {math.degrees(q[:, j].min()):8.2f}  {math.degrees(q[:, j].max()):8.2f}  "
            f"{math.degrees(vel[:, j].max()):10.3f}"
        )
    if not traj.step:
        print(f"max |FK(q) - reference| = {fk_err:.3e} m")
    if args.json:
        print(json.dumps({"path": traj.name, "samples": len(traj), "seconds": elapsed, "fk_error_m": fk_err}))
    return 0
