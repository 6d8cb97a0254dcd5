"""`vs6577 virtual-to-real`: the paper's validation loop in one command.

1. run the experiment against a "robot": the controller emulator in Ethernet slave mode, with a
   servo that is not the simulation's (config/robot_servo_example.yaml, or --robot-servo);
2. identify the servo from that run's bag (`vs6577 identify`);
3. run the simulation (driver mode sim) with the identified servo, and once with the
   default servo for the "before";
4. compare the three (`vs6577 compare`, robot first), with the paper's Table 2 beside.

Every run is a real five-node ROS experiment with its bag. With a real arm, replace step 1
by your own run and go on with `vs6577 identify` / `vs6577 experiment --set
driver.servo_config:=FILE` / `vs6577 compare` (the README has the commands).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vs6577_common.topics import JOINT_STATES
from vs6577_kinematics.share import share_file

from .outfile import write_text

LABELS = ("robot", "sim-identified", "sim-default")
# an invalid robot run is still identified from when it lost at most this share of its joint
# states and every phase kept this share of its samples: a few missing samples do not bias a fit
MAX_LOST = 0.01
MIN_COVERAGE = 0.95


class DisturbedRobotRunError(RuntimeError):
    """The robot run was invalid: the loop stops before identifying from it."""


class LoopInterruptedError(RuntimeError):
    """A signal stopped one of the loop's runs: the loop ends there, keeping what it wrote."""


@dataclass
class LoopSettings:
    out_dir: Path
    profile: str = "short"
    # Smooth by default: through the serial link the driver's StepLimiter shapes a step before
    # the servo sees it, which one servo model cannot reproduce; the circle's lag is what matters.
    step: bool = False
    robot_servo: str = ""  # '' = config/robot_servo_example.yaml
    link: str = "tcp"  # the robot side: Ethernet slave mode, or a baud rate (serial)
    settle_s: float = 1.0
    plots: bool = True


def run(s: LoopSettings) -> tuple[dict[str, Any], bool]:
    """The loop; returns (comparison result, every run valid). Raises the runner's errors."""
    from . import compare, identify
    from . import experiment as runner
    from .bag.read import load

    out = s.out_dir
    robot_servo = s.robot_servo or str(share_file("config", "robot_servo_example.yaml"))
    reports: dict[str, dict[str, Any]] = {}

    def experiment(label: str, **kw: Any) -> Path:
        print(f"\n=== {label}: {kw or 'default servo'}", flush=True)
        settings = runner.Settings(out_dir=out / label, profile=s.profile, step=s.step, settle_s=s.settle_s, **kw)
        reports[label] = runner.run(settings, plots_too=s.plots)
        if runner.interrupted(reports[label]):
            raise LoopInterruptedError(
                f"interrupted during the {label} run: the loop stops here; what it did is kept in {out}"
            )
        return out / label / "bag"

    robot_bag = experiment(LABELS[0], emulator=s.link, emulator_servo=robot_servo)
    run = reports[LABELS[0]]["run"]
    if not run["valid"]:
        js = run["topics"].get(JOINT_STATES, {})
        lost = js.get("lost", 0) / max(1, js.get("expected", 1))
        coverage = min(run.get("phase_coverage", {}).values(), default=0.0)
        if lost > MAX_LOST or coverage < MIN_COVERAGE:
            # a servo fitted to a run the computer disturbed would describe the disturbance, not the arm
            raise DisturbedRobotRunError(
                f"the robot run was disturbed by the computer ({'; '.join(run['reasons'][:3])}): its bag is kept "
                f"in {out / LABELS[0]}, but nothing is identified from it; run the loop again on a quieter machine"
            )
        print(
            f"note: the robot run is invalid ({'; '.join(run['reasons'][:3])}), but it lost only "
            f"{100 * lost:.2f} % of its joint states: identified anyway (the comparison marks the run)"
        )
    print(f"\n=== identify the servo from {robot_bag}", flush=True)
    ident = identify.identify([load(robot_bag, poses=False)], [str(robot_bag)])
    print(identify.table(ident))
    servo_file = out / "identified_servo.yaml"
    write_text(servo_file, identify.to_yaml(ident))
    print(f"wrote {servo_file}")
    sim_bag = experiment(LABELS[1], overrides={"driver": {"servo_config": str(servo_file.resolve())}})
    default_bag = experiment(LABELS[2])
    bags = [str(robot_bag), str(sim_bag), str(default_bag)]
    result, runs = compare.compare(bags, list(LABELS), [load(Path(b)) for b in bags], paper=True)
    written = compare.write(result, runs, out / "comparison", plots_too=s.plots)
    print("\n" + verdict(result))
    print("comparison: " + ", ".join(str(p) for p in written))
    return result, all(r["run"]["valid"] for r in reports.values())


def verdict(result: dict[str, Any]) -> str:
    """The loop's answer: each simulation's circle RMSE per axis against the robot's."""
    fig = result["figures"]
    lines = ["circle RMSE (mm)      x          y          z         3d"]
    for label in LABELS:
        cells = [fig[label]["circle"]["rmse_m"][a]["mean"] for a in ("x", "y", "z", "3d")]
        lines.append(f"{label:<15} " + " ".join(f"{1e3 * c:10.4f}" for c in cells))
    for label in LABELS[1:]:
        ratios = [fig[label]["circle"]["rmse_m"][a]["ratio"] for a in ("x", "y", "z", "3d")]
        worst = max(abs(r - 1.0) for r in ratios if r is not None)
        lines.append(
            f"{label} / robot: "
            + ", ".join("-" if r is None else f"{r:.3f}" for r in ratios)
            + f"  (worst axis {100 * worst:.1f} % off)"
        )
    return "\n".join(lines)
