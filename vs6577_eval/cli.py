"""The `vs6577` command line."""

from __future__ import annotations

import argparse
import json
import math
import re
import signal
import sys
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

import vs6577_kinematics as kin
from vs6577_common.topics import ROLES

from . import report
from .outfile import check_writable, write_text

if TYPE_CHECKING:
    from .bag.read import BagData


def _trajectory_summary(args: argparse.Namespace) -> int:
    prof = kin.profile(args.profile, step=args.step, rate_hz=args.rate)
    t0 = time.perf_counter()
    traj = kin.generate(prof)
    elapsed = time.perf_counter() - t0
    q = traj.q
    dt = 1.0 / prof.rate_hz
    vel = np.abs(np.diff(q, axis=0)) / dt
    back = kin.forward_batch(q)
    fk_err = float(np.abs(back[:, :3, 3] - traj.positions).max())
    rows = []
    for i, name in enumerate(kin.PHASES):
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


def _parse_set(items: Sequence[str]) -> dict[str, dict[str, object]]:
    out: dict[str, dict[str, object]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        node, dot, param = key.partition(".")
        if not sep or not dot or not node or not param:
            raise ValueError(f"--set takes NODE.PARAM=VALUE (e.g. driver.natural_hz=6.0), got {item!r}")
        try:
            parsed: object = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        out.setdefault(node, {})[param] = parsed
    return out


def _runner_call(who: str, fn: Any) -> tuple[Any, int]:
    """fn()'s result, or None and the exit status for the runner's errors: 130 killed, 1 not made."""
    from .nodes import runner

    try:
        return fn(), 0
    except runner.KilledError as exc:
        print(f"vs6577 {who}: {exc}", file=sys.stderr)
        return None, 130
    except runner.ExperimentError as exc:
        print(f"vs6577 {who}: {exc}", file=sys.stderr)
        return None, 1


def _experiment(args: argparse.Namespace) -> int:
    from datetime import datetime
    from pathlib import Path

    from .nodes import runner as experiment

    kin.profile(args.profile)  # refuse an unknown profile before starting anything
    out = Path(args.out) if args.out else Path("out") / f"experiment_{args.profile}_{datetime.now():%Y%m%d_%H%M%S}"
    _utf8_path(out)
    try:
        overrides = experiment.check_overrides(_parse_set(args.set))
    except experiment.SettingsError as exc:
        print(f"vs6577 experiment: {exc}", file=sys.stderr)
        return 2
    if args.repeat < 1:
        raise ValueError(f"--repeat takes a number of runs >= 1, got {args.repeat}")
    reps: list[dict[str, Any]] = []
    for i in range(args.repeat):
        settings = experiment.Settings(
            out_dir=out / f"run_{i + 1}" if args.repeat > 1 else out,
            profile=args.profile,
            step=args.step,
            overrides=overrides,
            settle_s=args.settle,
            emulator=args.emulator,
            one_process=one_process(args),
        )
        rep, code = _runner_call("experiment", lambda s=settings: experiment.run(s, plots_too=not args.no_plots))
        if rep is None:
            return code
        if experiment.interrupted(rep):
            done = f"; the {i} runs before it are summarised" if i > 1 else ""
            print(f"vs6577 experiment: interrupted during run {i + 1} of {args.repeat}: no more runs{done}")
            if i > 1:
                _repeat_summary(out, i, reps)
            return 3
        reps.append(rep)
    if args.repeat > 1:
        _repeat_summary(out, args.repeat, reps)
    # 3: a run finished but its figures cannot be trusted (the banner above says why)
    return 0 if all(rep["run"]["valid"] for rep in reps) else 3


def _emulator_link(text: str) -> str:
    """`--emulator` / `--link`: tcp, udp, or a baud rate ('' is no emulator: argparse passes the default through)."""
    if text in ("", "tcp", "udp") or (text.isdigit() and 1200 <= int(text) <= 4_000_000):
        return text
    raise argparse.ArgumentTypeError(f"takes tcp, udp or a baud rate (1200 to 4000000), got {text!r}")


def _distinct_bags(bags: Sequence[str]) -> None:
    """ValueError for a bag given twice: it would count as two repeated trials of one run."""
    from pathlib import Path

    seen: dict[Path, str] = {}
    for b in bags:
        key = Path(b).resolve()
        if key in seen:
            raise ValueError(f"{b} is given twice (as {seen[key]!r} too): each repeated trial needs a run of its own")
        seen[key] = b


def _utf8_path(path: Any) -> None:
    """ValueError for a path ROS cannot carry: parameters (bag_path, report_dir) are UTF-8."""
    try:
        str(path).encode("utf-8")
    except UnicodeEncodeError:
        raise ValueError(
            f"--out {str(path).encode('utf-8', 'surrogateescape')!r} is not valid UTF-8, which ROS parameters "
            "need: choose another name"
        ) from None


def _repeat_summary(out: Any, n: int, reps: list[dict[str, Any]]) -> None:
    """Mean ± 95 % CI of every figure over the repeated runs, and AT/RT on the circle."""
    from . import analyze, compare
    from .bag.read import load

    datas = [load(out / f"run_{i + 1}" / "bag") for i in range(n)]
    runs = [compare.Run("runs", str(out / f"run_{i + 1}"), d, rep) for i, (d, rep) in enumerate(zip(datas, reps))]
    stats = compare.figures(runs)["runs"]
    summary = {"runs": n, "valid": [rep["run"]["valid"] for rep in reps], "figures": stats}
    summary.update(analyze.repeatability(datas))
    write_text(out / "repeat.json", json.dumps(summary, indent=2))
    text = compare.stats_table(stats)
    write_text(out / "repeat.md", f"# {n} runs: mean ± 95 % confidence interval (mm)\n\n```\n{text}\n```\n")
    print(f"\nover the {n} runs, mean ± 95 % CI (mm):\n{text}")
    print(
        f"repeatability on the circle: path accuracy AT {1e3 * summary['path_accuracy_AT_m']:.4f} mm, "
        f"path repeatability RT {1e3 * summary['path_repeatability_RT_m']:.4f} mm"
    )
    invalid = [i + 1 for i, rep in enumerate(reps) if not rep["run"]["valid"]]
    if invalid:
        print(f"runs {invalid} are INVALID (see their reports): their figures are in these statistics")
    print(f"summary: {out / 'repeat.json'}, {out / 'repeat.md'}")


def _offline(args: argparse.Namespace) -> int:
    from . import offline, report

    prof = kin.profile(args.profile, step=args.step)
    t0 = time.perf_counter()
    servo = None
    if args.servo:
        from vs6577_driver.servo_params import load_servo_file

        servo = load_servo_file(args.servo)  # ServoConfigError is a ValueError: one line, exit 2
    res = offline.run(prof, servo=servo, latency_s=args.latency, estimate_lags=not args.no_lag)
    print(report.table(res.report))
    print(
        f"offline pipeline: {len(res.trajectory)} reference samples, {len(res.out_t)} servo cycles in "
        f"{time.perf_counter() - t0:.2f} s"
    )
    if args.json:
        print(json.dumps(res.report["phases"]))
    return 0


def _identify(args: argparse.Namespace) -> int:
    from pathlib import Path

    from . import identify
    from .blas import one_blas_thread

    one_blas_thread()  # process-wide: this process fits
    from .bag.read import load

    topics = {role: getattr(args, f"{role}_topic") for role in ("command", "joints") if getattr(args, f"{role}_topic")}
    if args.out:
        check_writable(Path(args.out))  # before the fit, not after it
    datas = [load(Path(b), topics, progress=not args.quiet, poses=False) for b in args.bags]
    ident = identify.identify(datas, [str(b) for b in args.bags])
    print(identify.table(ident))
    print(f"identified from {len(datas)} run(s) in {ident.seconds:.2f} s")
    if args.out:
        out = Path(args.out)
        write_text(out, identify.to_yaml(ident))
        print(
            f"wrote {out}: vs6577 experiment --set driver.servo_config={out.resolve()}, "
            f"ros2 run vs6577 driver --ros-args -p servo_config:={out.resolve()}, vs6577 offline --servo {out}"
        )
    if args.json:
        print(json.dumps(identify.as_dict(ident)))
    return 0


def _analyze(args: argparse.Namespace) -> int:
    from pathlib import Path

    from . import analyze
    from .bag.read import AnalysisError, load

    topics = {role: getattr(args, f"{role}_topic") for role in ROLES if getattr(args, f"{role}_topic")}
    _distinct_bags(args.bags)
    out_root = Path(args.out) if args.out else None
    named: list[tuple[str, dict[str, Any]]] = []
    datas: list[BagData] = []
    for i, bag in enumerate(args.bags):
        t0 = time.perf_counter()
        data = load(Path(bag), topics, progress=not args.quiet)
        rep = analyze.analyse(data, lag=not args.no_lag)
        rep["bag"] = str(bag)
        name = Path(bag).name or f"run{i + 1}"
        if len(args.bags) > 1 and name in {n for n, _ in named}:
            name = f"{name}_{i + 1}"
        named.append((name, rep))
        datas.append(data)
        out = (
            (out_root / name if len(args.bags) > 1 else out_root)
            if out_root
            else Path(bag).with_name(Path(bag).name + "_analysis")
        )
        written = analyze.write_outputs(data, rep, out, plots_too=not args.no_plots)
        n_msgs = sum(data.counts.values())
        print(f"== {bag}: {n_msgs} messages analysed in {time.perf_counter() - t0:.2f} s -> {out}")
        print(report.table(rep))
        if args.quiet:
            continue
        print("wrote " + ", ".join(p.name for p in written))
    if len(named) > 1:
        from . import compare

        text, table_ = analyze.compare(named)
        print("\ncomparison (mm):\n" + text)
        extra: dict[str, Any] = {}
        across: dict[str, Any] = {}
        try:
            compare.check_same_reference([(f"{n} ({r['bag']})", d) for (n, r), d in zip(named, datas)])
            stats = compare.figures([compare.Run("all", r["bag"], d, r) for (_, r), d in zip(named, datas)])["all"]
            print(f"over the {len(datas)} runs, mean ± 95 % CI (mm):\n" + compare.stats_table(stats))
            across["mean_ci95"] = stats
            extra = analyze.repeatability(datas)
            print(
                f"repeatability on the circle over {extra['runs']} runs (ISO 9283 style): "
                f"path accuracy AT {1e3 * extra['path_accuracy_AT_m']:.4f} mm, path repeatability RT "
                f"{1e3 * extra['path_repeatability_RT_m']:.4f} mm"
            )
        except AnalysisError as exc:
            print(f"no figures across the runs (mean ± CI, AT/RT): {exc}")
        if out_root:
            out_root.mkdir(parents=True, exist_ok=True)
            write_text(out_root / "comparison.md", text)
            write_text(
                out_root / "comparison.json", json.dumps({"runs": table_, "repeatability": extra, **across}, indent=2)
            )
    return 0


def _compare(args: argparse.Namespace) -> int:
    from pathlib import Path

    from . import compare
    from .bag.read import load

    if len(args.bags) < 2:
        raise ValueError("compare needs at least two bags (e.g. a simulation and a robot run)")
    labels = [x.strip() for x in args.labels.split(",")] if args.labels else None
    if labels is not None and (len(labels) != len(args.bags) or not all(labels)):
        raise ValueError(
            f"--labels takes one non-empty label per bag: {len(args.bags)} bags, {len(labels)} labels"
            + ("" if all(labels) else " (one of them empty)")
        )
    if labels is not None and any(set(x) & set("|\n`") for x in labels):
        bad = next(x for x in labels if set(x) & set("|\n`"))
        raise ValueError(f"--labels: {bad!r} holds a character of the Markdown tables (| or `); choose another label")
    _distinct_bags(args.bags)
    out = Path(args.out) if args.out else Path(args.bags[0]).with_name(Path(args.bags[0]).name + "_comparison")
    check_writable(out / "comparison.md")  # before the bags are read, not after
    datas = [load(Path(b), progress=not args.quiet) for b in args.bags]
    result, runs = compare.compare(args.bags, labels, datas, paper=args.paper, lag=args.lag)
    written = compare.write(result, runs, out, plots_too=not args.no_plots)
    print(compare.markdown(result))
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _virtual_to_real(args: argparse.Namespace) -> int:
    from pathlib import Path

    from . import virtual_to_real
    from .blas import one_blas_thread

    one_blas_thread()  # process-wide: this process fits
    kin.profile(args.profile)
    _utf8_path(args.out)
    if args.robot_servo:
        from vs6577_driver.servo_params import load_servo_file

        load_servo_file(args.robot_servo)  # a bad file: one line, exit 2, before anything starts
    s = virtual_to_real.LoopSettings(
        out_dir=Path(args.out),
        profile=args.profile,
        step=args.step,
        robot_servo=args.robot_servo or "",
        link=args.link,
        plots=not args.no_plots,
    )
    try:
        res, code = _runner_call("virtual-to-real", lambda: virtual_to_real.run(s))
    except (virtual_to_real.DisturbedRobotRunError, virtual_to_real.LoopInterruptedError) as exc:
        print(f"vs6577 virtual-to-real: {exc}", file=sys.stderr)
        return 3
    if res is None:
        return code
    return 0 if res[1] else 3


def _probe(args: argparse.Namespace) -> int:
    from vs6577_driver.bcap.codec import BcapError
    from vs6577_driver.bcap.probe import probe

    try:
        res = probe(args.port, args.baud, args.controller)
    except BcapError as exc:
        print(f"vs6577 probe: {args.port}: {exc}", file=sys.stderr)
        return 1
    print(res.text())
    return 0


def _recover(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .bag.recover import recover

    dest, counts, sc = recover(Path(args.bag), Path(args.out) if args.out else None)
    total = sum(counts.values())
    if sc.complete:
        state = "complete file"
    elif sc.truncated_at is not None:
        state = f"file cut at byte {sc.truncated_at}; the chunk being written then is lost"
    else:
        state = "file ends without its summary (the writer stopped between records)"
    print(f"recovered {total} messages from {sc.chunks} chunks ({state}) into {dest}")
    for t, n in sorted(counts.items()):
        print(f"  {t}: {n}")
    return 0


# a tool further than this from the flange is a typo, not a tool
MAX_TOOL_M = 2.0


def _urdf(args: argparse.Namespace) -> int:
    from vs6577_kinematics import urdf

    if args.xacro:
        print(urdf.xacro_file().read_text(), end="")
        return 0
    tool = None
    if args.tool is not None:
        parts = args.tool.split(",")
        try:
            tool = tuple(float(v) for v in parts)
        except ValueError:
            tool = ()
        if len(tool) != 3 or not all(math.isfinite(v) and abs(v) <= MAX_TOOL_M for v in tool):
            raise ValueError(
                f"--tool takes X,Y,Z in metres on the flange, each within ±{MAX_TOOL_M:g} m (e.g. 0,0,0.1), "
                f"got {args.tool!r}"
            )
    if not re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)?", args.prefix):
        raise ValueError(
            f"--prefix takes letters, digits and underscores, starting with a letter or _ (e.g. left_), as tf2 "
            f"frame names need; got {args.prefix!r}"
        )
    print(urdf.urdf(tool_xyz=tool, prefix=args.prefix), end="")  # type: ignore[arg-type]
    return 0


def one_process(args: argparse.Namespace) -> bool:
    """`vs6577 experiment`'s deployment: one process unless --processes, or --emulator without
    --one-process (the serial driver keeps a process of its own). One process costs about a third
    of five on two cores (README, "ROS pipeline")."""
    return not args.emulator if args.one_process is None else bool(args.one_process)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vs6577", description="Denso VS-6577 kinematics, experiment and analysis")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument(
            "--profile", default="short", choices=sorted(kin.PROFILES), help="timing profile (default: short)"
        )
        sp.add_argument("--step", action="store_true", help="paper-style step reference in the point-to-point phases")

    sp = sub.add_parser("experiment", help="run the paper's experiment: five nodes over DDS, bag + report + plots")
    common(sp)
    sp.add_argument("--out", help="output directory (default out/experiment_<profile>_<time>)")
    sp.add_argument(
        "--set", action="append", default=[], metavar="NODE.PARAM=VALUE", help="override a node parameter (repeatable)"
    )
    sp.add_argument(
        "--settle", type=float, default=1.0, help="seconds to keep recording after the trajectory ends (default 1)"
    )
    sp.add_argument(
        "--emulator",
        nargs="?",
        const="tcp",
        default="",
        metavar="LINK",
        type=_emulator_link,
        help="drive the controller emulator (driver mode serial): in slave mode over TCP (LINK tcp, the "
        "default) or UDP (udp, DENSO's slave-mode transport), or through via-points over a pty at LINK baud",
    )
    sp.add_argument(
        "--repeat", type=int, default=1, metavar="N", help="run N times (OUT/run_i): mean ± 95%% CI and AT/RT over them"
    )
    sp.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    how = sp.add_mutually_exclusive_group()
    how.add_argument(
        "--one-process",
        dest="one_process",
        action="store_true",
        default=None,
        help="the five nodes in one process and executor (experiment_nodes); the default, but with --emulator",
    )
    how.add_argument(
        "--processes",
        dest="one_process",
        action="store_false",
        help="each node in its own process (the default with --emulator: the serial driver's b-CAP worker "
        "never waits for the other nodes' Python)",
    )
    sp.set_defaults(func=_experiment)

    sp = sub.add_parser("offline", help="the same experiment without ROS (numpy pipeline), printing the RMSE table")
    common(sp)
    sp.add_argument("--no-lag", action="store_true", help="skip the lag estimation (faster)")
    sp.add_argument(
        "--latency",
        type=float,
        default=0.03,
        help="command delay in s, as the driver's command_delay_s (default 0.03, as config/experiment.yaml)",
    )
    sp.add_argument(
        "--servo", metavar="FILE", help="servo YAML (as the driver's servo_config; `vs6577 identify --out` writes one)"
    )
    sp.add_argument("--json", action="store_true", help="also print the per-phase figures as JSON")
    sp.set_defaults(func=_offline)

    sp = sub.add_parser(
        "identify", help="fit the servo model (per joint) to joint_command -> joint_states of one or more bags"
    )
    sp.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directory (MCAP or SQLite3) or a .mcap/.db3 file")
    sp.add_argument(
        "--out", metavar="FILE", help="write the servo YAML here (for driver.servo_config, offline --servo)"
    )
    sp.add_argument("--command-topic", help=f"topic of the commands (default {ROLES['command']})")
    sp.add_argument("--joints-topic", help=f"topic of the measured joints (default {ROLES['joints']})")
    sp.add_argument("--json", action="store_true", help="also print the fit as JSON")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    sp.set_defaults(func=_identify)

    sp = sub.add_parser("analyze", help="recompute the report from bags; several bags: comparison and repeatability")
    sp.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directory (MCAP or SQLite3) or a .mcap/.db3 file")
    sp.add_argument("--out", help="output directory (default BAG_analysis next to each bag)")
    for role, default in ROLES.items():
        sp.add_argument(f"--{role}-topic", help=f"topic of the {role} (default {default})")
    sp.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    sp.add_argument("--no-lag", action="store_true", help="skip the lag estimation")
    sp.add_argument("--quiet", action="store_true", help="no progress bar or file list")
    sp.set_defaults(func=_analyze)

    sp = sub.add_parser(
        "compare", help="runs of one trajectory side by side (simulation vs robot): table, differences, overlay plots"
    )
    sp.add_argument(
        "bags", nargs="+", metavar="BAG", help="two or more bags of the same trajectory; the first is the baseline"
    )
    sp.add_argument(
        "--labels",
        metavar="A,B,...",
        help="one label per bag (e.g. sim,robot); bags sharing a label are repeated trials: mean ± 95%% CI",
    )
    sp.add_argument("--paper", action="store_true", help="add the paper's Table 2 beside each run's circle figures")
    sp.add_argument("--out", help="output directory (default FIRST_BAG_comparison)")
    sp.add_argument("--lag", action="store_true", help="also estimate each run's lag (slower)")
    sp.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    sp.set_defaults(func=_compare)

    sp = sub.add_parser(
        "virtual-to-real",
        help="the paper's loop: a run against the emulated robot, identify its servo, rerun the simulation, compare",
    )
    sp.add_argument("--profile", default="short", choices=sorted(kin.PROFILES), help="timing profile (default: short)")
    sp.add_argument(
        "--step", action="store_true", help="the paper's step reference in the point-to-point phases (default smooth)"
    )
    sp.add_argument(
        "--robot-servo",
        metavar="FILE",
        help="the emulated robot's servo YAML (default config/robot_servo_example.yaml)",
    )
    sp.add_argument(
        "--link",
        default="tcp",
        type=_emulator_link,
        help="the robot side's link to the emulator: tcp (Ethernet slave mode, the default), udp, or a baud "
        "rate (serial, via-points)",
    )
    sp.add_argument("--out", default="out/virtual_to_real", help="output directory (default out/virtual_to_real)")
    sp.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    sp.set_defaults(func=_virtual_to_real)

    sp = sub.add_parser("recover", help="rebuild a readable bag (metadata, index) from a killed run's MCAP data")
    sp.add_argument("bag", metavar="BAG", help="the bag directory or its .mcap file")
    sp.add_argument("--out", help="where the rebuilt bag goes (default BAG_recovered)")
    sp.set_defaults(func=_recover)

    sp = sub.add_parser("urdf", help="print the VS-6577's URDF (urdf/vs6577.urdf.xacro processed with xacro)")
    sp.add_argument(
        "--tool", metavar="X,Y,Z", help="tool0 on the flange, metres in the flange frame (default: the model's tool)"
    )
    sp.add_argument("--prefix", default="", help="prefix for every link and joint name (several arms in one tree)")
    sp.add_argument("--xacro", action="store_true", help="print the xacro itself, unprocessed")
    sp.set_defaults(func=_urdf)

    sp = sub.add_parser(
        "probe",
        help="a first contact with a controller: read its version, joints and error state, move nothing",
    )
    sp.add_argument("port", metavar="PORT_OR_URL", help="a serial device, or socket://HOST:5007 (Ethernet)")
    sp.add_argument("--baud", type=int, default=38400, help="serial baud rate (default 38400)")
    sp.add_argument("--controller", choices=("rc8", "rc9", "rc7m"), default="rc8", help="its generation (default rc8)")
    sp.set_defaults(func=_probe)

    sub.add_parser(
        "emulator", help="a VS-6577 controller emulator serving b-CAP on a pty (--pty) or TCP (--tcp HOST:PORT)"
    )

    sp = sub.add_parser("trajectory", help="generate the experiment's reference and joint path and print a summary")
    common(sp)
    sp.add_argument("--rate", type=float, default=1024.0, help="sampling rate in Hz (default 1024)")
    sp.add_argument("--json", action="store_true", help="also print a JSON line")
    sp.set_defaults(func=_trajectory_summary)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["emulator"]:
        from vs6577_driver.bcap import emulator

        return emulator.main(argv[1:])
    args = build_parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        # Ctrl-C or SIGTERM outside a run (a run handles its own): what was written stays
        print(f"vs6577 {argv[0]}: interrupted; the files already written are kept", file=sys.stderr)
        return 130
    except ModuleNotFoundError as exc:
        from .entry import explain

        return explain(exc, f"vs6577 {argv[0]}")
    except (ValueError, OSError, kin.NoSolutionError) as exc:
        print(f"vs6577: error: {exc}", file=sys.stderr)
        return 2
    finally:
        signal.signal(signal.SIGTERM, previous)


def _terminated(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt  # SIGTERM ends the command as Ctrl-C does


if __name__ == "__main__":
    sys.exit(main())
