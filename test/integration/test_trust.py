"""Runs you can trust: `vs6577 experiment` as a user runs it, spoiled on purpose.

Each run is the CLI in a subprocess in its own DDS domain (short: 1.5 + 3 + 1.5 s). The
runs here use 256 Hz, so that a test passes beside other programs on a two-core machine;
the 1024 Hz figures are measured by benchmarks/validity.py. After each run the nodes'
process group must be empty.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from vs6577_common import topics
from vs6577_eval import analyze
from vs6577_eval import bag as bags

REPO = Path(__file__).resolve().parents[2]
TIMING = [
    "--set",
    "trajectory_publisher.transition_s=1.5",
    "--set",
    "trajectory_publisher.circle_s=3",
    "--set",
    "trajectory_publisher.return_s=1.5",
]
RATE = ["--set", "trajectory_publisher.rate_hz=256", "--set", "driver.rate_hz=256"]
ONE_OR_FIVE = pytest.mark.parametrize("how", [["--processes"], []], ids=["five_processes", "one_process"])


def proc_table() -> dict[int, tuple[int, int]]:
    """pid -> (parent pid, process group) of every process."""
    out = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
                out[int(d.name)] = (int(fields[1]), int(fields[2]))
            except (OSError, IndexError, ValueError):
                pass
    return out


def group_of(cli_pid: int, timeout: float = 30.0) -> int:
    """The nodes' process group: that of the CLI's children (not the CLI's own)."""
    end = time.time() + timeout
    while time.time() < end:
        table = proc_table()
        own = table.get(cli_pid, (0, os.getpgrp()))[1]
        # (a child seen between its fork and its setpgid still has the CLI's group: not the nodes')
        kids = [g for pid, (ppid, g) in table.items() if ppid == cli_pid and g != own]
        if kids:
            return kids[0]
        time.sleep(0.05)
    raise AssertionError("the CLI started no node")


def members(pgid: int) -> list[int]:
    return [pid for pid, (_, g) in proc_table().items() if g == pgid]


def wait_empty(pgid: int, timeout: float) -> float:
    t0 = time.time()
    while members(pgid):
        if time.time() - t0 > timeout:
            raise AssertionError(f"processes of the run still alive after {timeout} s: {members(pgid)}")
        time.sleep(0.05)
    return time.time() - t0


class Cli:
    """`vs6577 experiment` in a subprocess; stdout is read line by line."""

    def __init__(self, env: dict[str, str], out: Path, *extra: str) -> None:
        cmd = [
            sys.executable,
            "-m",
            "vs6577_eval.cli",
            "experiment",
            "--out",
            str(out),
            "--no-plots",
            *TIMING,
            *RATE,
            *extra,
        ]
        self.out = out
        self.p = subprocess.Popen(cmd, env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self.pgid = group_of(self.p.pid)

    def wait_for(self, text: str, timeout: float = 60.0) -> None:
        assert self.p.stdout is not None
        end = time.time() + timeout
        while time.time() < end:
            line = self.p.stdout.readline()
            if not line:
                break
            self.lines.append(line)
            if text in line:
                return
        raise AssertionError(f"no {text!r} in the output:\n{''.join(self.lines)}")

    def finish(self, timeout: float = 120.0) -> int:
        try:
            rest, _ = self.p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.p.kill()
            rest, _ = self.p.communicate()
        self.lines.append(rest or "")
        return self.p.returncode

    @property
    def text(self) -> str:
        return "".join(self.lines)

    def node_pid(self, module: str) -> int:
        for pid in members(self.pgid):
            try:
                if module in Path(f"/proc/{pid}/cmdline").read_text():
                    return pid
            except OSError:
                pass
        raise AssertionError(f"no process of {module}")

    def report(self) -> dict:
        return json.loads((self.out / "report.json").read_text())

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait()
        if self.pgid == os.getpgrp():  # never this test run's own group
            raise AssertionError("the nodes' process group is the test's own")
        try:
            os.killpg(self.pgid, signal.SIGKILL)
        except ProcessLookupError:
            pass


@pytest.fixture()
def cli(ros_domain, tmp_path):
    made: list[Cli] = []

    def start(*extra: str) -> Cli:
        c = Cli(ros_domain, tmp_path / f"run{len(made)}", *extra)
        made.append(c)
        return c

    yield start
    for c in made:
        c.kill()


@ONE_OR_FIVE
def test_an_undisturbed_run_is_valid_and_analyze_gives_the_same_verdict(cli, tmp_path, how):
    c = cli(*how)
    code = c.finish()
    assert code == 0, c.text
    run = c.report()["run"]
    assert run["valid"] and run["reasons"] == [], run
    assert all(t["lost"] == 0 and t["expected"] > 0 for t in run["topics"].values())
    assert run["driver"]["enabled_before_start"] and not run["interrupted"]
    assert "run: valid" in c.text
    again = analyze.analyse(bags.load(c.out / "bag"))["run"]
    for key in ("valid", "reasons", "topics", "late_commands", "driver", "delivery_max_ms", "phase_coverage"):
        assert again[key] == run[key], key
    wait_empty(c.pgid, 5.0)


NODES = tuple(topics.NODES.values())  # matched in each process's command line
# (how the nodes are deployed, the module matched in the stalled process's command line)
STALLS = [(["--processes"], n) for n in NODES] + [([], topics.ONE_PROCESS[1])]


@pytest.mark.parametrize(("how", "node"), STALLS)
def test_a_half_second_stall_of_any_node_makes_the_run_invalid(cli, how, node):
    c = cli(*how)
    c.wait_for("phase: circle")
    time.sleep(1.0)
    pid = c.node_pid(node)
    os.kill(pid, signal.SIGSTOP)
    time.sleep(0.5)
    os.kill(pid, signal.SIGCONT)
    code = c.finish()
    assert code == 3, c.text
    run = c.report()["run"]
    assert not run["valid"]
    assert "INVALID RUN" in c.text
    why = " ".join(run["reasons"])
    assert "later than the" in why or "delivered up to" in why or "lost" in why, run["reasons"]
    # the figures that say so: a command or a stream at least ~0.2 s behind its stamp
    worst = max([run["late_commands"]["max_ms"], *run["delivery_max_ms"].values()])
    assert worst > 200.0, run
    assert analyze.analyse(bags.load(c.out / "bag"))["run"]["valid"] is False
    wait_empty(c.pgid, 5.0)


@ONE_OR_FIVE
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_in_order_and_keeps_the_run(cli, sig, how):
    c = cli(*how)
    c.wait_for("phase: circle")
    time.sleep(0.5)
    c.p.send_signal(sig)
    code = c.finish()
    assert code == 3, c.text
    rep = c.report()
    run = rep["run"]
    assert run["interrupted"] and not run["valid"] and run["reasons"][0].startswith("interrupted")
    assert rep["phases"]["transition"]["n"] > 0 and rep["phases"]["circle"]["n"] > 0
    assert rep["phases"]["return"]["n"] == 0 and rep["phases"]["return"]["rmse_m"]["x"] is None
    meta = yaml.safe_load((c.out / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert "vs6577_windows" in meta["custom_data"]
    assert "Traceback" not in c.text and "RCLError" not in c.text
    assert not members(c.pgid)  # the CLI returned only after its nodes had gone
    part = analyze.analyse(bags.load(c.out / "bag"))
    assert part["run"]["interrupted"] and part["phases"]["return"]["n"] == 0


def test_a_second_interrupt_kills_everything_at_once(cli):
    c = cli()
    c.wait_for("phase: circle")
    c.p.send_signal(signal.SIGINT)
    c.wait_for("again: kill at once", 10)
    c.p.send_signal(signal.SIGINT)
    code = c.finish(timeout=30)
    assert code == 130, c.text
    assert "interrupted twice" in c.text
    wait_empty(c.pgid, 2.0)


@ONE_OR_FIVE
def test_sigkill_of_the_cli_leaves_no_node_and_the_bag_closed(cli, how):
    c = cli(*how)
    c.wait_for("phase: circle")
    c.p.kill()
    c.p.wait()
    took = wait_empty(c.pgid, 5.0)
    assert took < 5.0
    # the kernel's SIGTERM (PR_SET_PDEATHSIG) let the evaluator close the bag and report
    assert (c.out / "bag" / "metadata.yaml").exists()
    assert c.report()["run"]["interrupted"]


def test_bad_overrides_are_refused_before_anything_starts(ros_domain, tmp_path):
    def run(*args: str) -> subprocess.CompletedProcess:
        cmd = [sys.executable, "-m", "vs6577_eval.cli", "experiment", "--out", str(tmp_path / "x"), *args]
        return subprocess.run(cmd, env=ros_domain, cwd=REPO, capture_output=True, text=True, timeout=60)

    r = run("--set", "drivr.natural_hz=6")
    assert r.returncode == 2 and "no node 'drivr'" in r.stderr and "driver" in r.stderr
    r = run("--set", "driver.natrual_hz=6")
    assert r.returncode == 2 and "has no parameter 'natrual_hz'" in r.stderr
    r = run("--set", "driver.natural_hz=500")
    assert r.returncode == 2 and "out of range" in r.stderr
    r = run("--set", "driver.seed=1.5")
    assert r.returncode == 2 and "whole number" in r.stderr
    assert not (tmp_path / "x").exists()  # nothing started
    from vs6577_eval.experiment import check_overrides

    assert check_overrides({"driver": {"natural_hz": 6}}) == {"driver": {"natural_hz": 6.0}}


def test_the_launch_files_defaults_give_a_valid_run(ros, tmp_path):
    """The five nodes started as launch/experiment.launch.py starts them, with its defaults."""
    import ast

    from std_msgs.msg import String

    from vs6577_common.nodes.qos import LATCHED_QOS

    _, procs, probe = ros
    # the launch file's ARGUMENTS table: (name, default, description); test_colcon checks that the
    # launch file declares exactly these (executing it with stand-ins for launch and launch_ros)
    tree = ast.parse((REPO / "launch" / "experiment.launch.py").read_text())
    table = next(
        n.value for n in tree.body if isinstance(n, ast.Assign) and getattr(n.targets[0], "id", "") == "ARGUMENTS"
    )
    defaults = {name: default for name, default, _ in ast.literal_eval(table)}
    assert defaults["start_enabled"] == "true" and defaults["mode"] == "sim"
    cfg = str(REPO / "config" / "experiment.yaml")
    timing = {"transition_s": 1.5, "circle_s": 3.0, "return_s": 1.5, "rate_hz": 256.0}
    phases = probe.collect(String, "trajectory_phase", LATCHED_QOS)
    order = [
        (
            "rmse_evaluator",
            "vs6577_eval.nodes.evaluator",
            {"report_dir": str(tmp_path), "bag_path": str(tmp_path / "bag")},
        ),
        ("fk_publisher", "vs6577_kinematics.nodes.fk_publisher", {}),
        (
            "driver",
            "vs6577_driver.nodes.driver",
            {"start_enabled": defaults["start_enabled"] == "true", "rate_hz": 256.0},
        ),
        ("ik_solver", "vs6577_kinematics.nodes.ik_solver", {}),
        (
            "trajectory_publisher",
            "vs6577_eval.nodes.trajectory_publisher",
            {"profile": defaults["profile"], **timing},
        ),
    ]
    for name, module, params in order:
        procs.start(name, module, params_file=cfg, **params)
    probe.spin_until(lambda: any(m.data == "done" for m in phases), 90, "the trajectory's end")
    probe.spin_for(1.5)
    for name, *_ in order[::-1]:
        procs.stop(name)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["run"]["valid"], (rep["run"]["reasons"], rep["run"])
    assert rep["run"]["driver"]["enabled_before_start"]


def test_a_signal_during_a_repeated_run_ends_the_whole_command(cli):
    # `--repeat 2`: Ctrl-C in the first run stops there (exit 3), keeping that run; no second run starts
    c = cli("--repeat", "2")
    c.wait_for("phase: circle")
    c.p.send_signal(signal.SIGINT)
    code = c.finish()
    assert code == 3, c.text
    assert "interrupted during run 1 of 2: no more runs" in c.text, c.text
    assert (c.out / "run_1" / "report.json").exists() and not (c.out / "run_2").exists()
    assert "Traceback" not in c.text
    assert not members(c.pgid)
