"""The experiment runner: each node in its own process (as a launch file would), then report and plots.

Used by `vs6577 experiment`. Steps: start rmse_evaluator, fk_publisher, driver,
ik_solver and trajectory_publisher (autostart off) with config/experiment.yaml
and the given overrides; wait until every stream has its subscribers; enable
the driver; start the trajectory; wait for "done" on trajectory_phase and a
settling time; stop the nodes with SIGINT (evaluator last, so the bag closes
with everything in it); print the per-phase table; draw the plots from the bag.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

NODES = (
    ("rmse_evaluator", "vs6577_eval.evaluator_node"),
    ("fk_publisher", "vs6577_kinematics.nodes.fk_publisher"),
    ("driver", "vs6577_driver.node"),
    ("ik_solver", "vs6577_kinematics.nodes.ik_solver"),
    ("trajectory_publisher", "vs6577_kinematics.nodes.trajectory_publisher"),
)
# topic -> subscribers that must have matched before the trajectory starts
REQUIRED = {"reference_pose": 2, "joint_command": 2, "joint_states": 2, "fk_pose": 1}


class ExperimentError(RuntimeError):
    """The experiment could not run to the end; the message says where it stopped."""


def config_file() -> Path:
    """config/experiment.yaml: from the installed package share if there is one, else this checkout."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            p = Path(get_package_share_directory("vs6577")) / "config" / "experiment.yaml"
            if p.exists():
                return p
        except (PackageNotFoundError, ValueError, OSError):  # OSError: no AMENT_PREFIX_PATH (not a ROS install)
            pass
    except ImportError:
        pass
    return Path(__file__).resolve().parents[1] / "config" / "experiment.yaml"


@dataclass
class Settings:
    out_dir: Path
    profile: str = "short"
    step: bool = False
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)  # node -> {param: value}
    settle_s: float = 1.0
    startup_timeout_s: float = 60.0
    python: str = sys.executable
    env: dict[str, str] | None = None
    quiet: bool = False
    emulator_baud: int = 0  # > 0: run the driver in serial mode against `vs6577 emulator --pty` at this baud


def ros_value(v: Any) -> str:
    """A parameter value as `--ros-args -p name:=value` takes it."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(ros_value(x) for x in v) + "]"
    return str(v)


class Experiment:
    def __init__(self, s: Settings) -> None:
        self.s = s
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Any] = {}
        self.out = s.out_dir.resolve()
        self.bag = self.out / "bag"
        self.cpu_s: dict[str, float] = {}  # CPU seconds per node while the trajectory ran
        self.emulator: subprocess.Popen | None = None
        self.emulator_port = ""
        self.wall_s = 0.0

    def say(self, text: str) -> None:
        if not self.s.quiet:
            print(text, flush=True)

    def params(self, node: str) -> dict[str, Any]:
        p: dict[str, Any] = {}
        if node == "trajectory_publisher":
            p.update(profile=self.s.profile, step=self.s.step, autostart=False, wait_for_subscribers=0)
        if node == "ik_solver" and self.s.step:
            p["max_step_rad"] = 0.0  # a step reference jumps on purpose
        if node == "driver":
            p["start_enabled"] = False
            if self.emulator_port:
                p.update(mode="serial", port=self.emulator_port, baud=self.s.emulator_baud)
        if node == "rmse_evaluator":
            p.update(report_dir=str(self.out), bag_path=str(self.bag))
        p.update(self.s.overrides.get(node, {}))
        return p

    def start_nodes(self) -> None:
        if self.bag.exists():
            raise ExperimentError(f"{self.bag} exists already: choose a new --out directory")
        (self.out / "logs").mkdir(parents=True, exist_ok=True)
        cfg = config_file()
        env = dict(os.environ if self.s.env is None else self.s.env)
        env.setdefault("PYTHONUNBUFFERED", "1")
        if self.s.emulator_baud:
            cmd = [self.s.python, "-m", "vs6577_eval.cli", "emulator", "--pty", "--baud", str(self.s.emulator_baud)]
            self.emulator = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True, start_new_session=True)
            assert self.emulator.stdout is not None
            self.emulator_port = self.emulator.stdout.readline().strip()
            if not self.emulator_port.startswith("/dev/"):
                raise ExperimentError(f"the emulator did not start: {self.emulator_port}")
        for name, module in NODES:
            cmd = [self.s.python, "-m", module, "--ros-args", "--params-file", str(cfg)]
            for k, v in self.params(name).items():
                cmd += ["-p", f"{k}:={ros_value(v)}"]
            log = open(self.out / "logs" / f"{name}.log", "w")
            self.logs[name] = log
            self.procs[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)

    def check_alive(self) -> None:
        for name, p in self.procs.items():
            if p.poll() is not None:
                tail = (self.out / "logs" / f"{name}.log").read_text()[-2000:]
                raise ExperimentError(f"node {name} exited early with code {p.returncode}:\n{tail}")

    def stop(self, names: Sequence[str], timeout_s: float) -> None:
        for n in names:
            p = self.procs.get(n)
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.time() + timeout_s
        for n in names:
            p = self.procs.get(n)
            if p is None:
                continue
            try:
                p.wait(max(0.1, deadline - time.time()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            if n in self.logs:
                self.logs[n].close()

    def stop_all(self) -> None:
        """Upstream first, one at a time, so each node's queue drains into the next before it stops."""
        for name in ("trajectory_publisher", "ik_solver", "driver", "fk_publisher"):
            self.stop([name], 20.0)
            time.sleep(0.2)
        self.stop(["rmse_evaluator"], 300.0)
        if self.emulator is not None and self.emulator.poll() is None:
            self.emulator.send_signal(signal.SIGINT)
            try:
                self.emulator.wait(5)
            except subprocess.TimeoutExpired:
                self.emulator.kill()

    def run(self) -> dict[str, Any]:
        import rclpy
        from rclpy.node import Node
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        from vs6577_kinematics.rosutil import LATCHED_QOS

        self.start_nodes()
        rclpy.init()
        node = Node("vs6577_experiment")
        phases: list[str] = []
        node.create_subscription(String, "trajectory_phase", lambda m: phases.append(m.data), LATCHED_QOS)
        try:
            self._wait_graph(node)
            for srv in ("/driver/enable", "/trajectory_publisher/start"):
                self._call(node, Trigger, srv)
            self.say(f"experiment started ({self.s.profile} profile); output in {self.out}")
            cpu0, t0 = self._cpu(), time.time()
            seen = 0
            while "done" not in phases:
                rclpy.spin_once(node, timeout_sec=0.2)
                self.check_alive()
                while seen < len(phases):
                    self.say(f"  phase: {phases[seen]}")
                    seen += 1
            cpu1 = self._cpu()
            self.wall_s = time.time() - t0
            self.cpu_s = {n: cpu1[n] - cpu0[n] for n in cpu1 if n in cpu0}
            end = time.time() + self.s.settle_s
            while time.time() < end:
                rclpy.spin_once(node, timeout_sec=0.05)
        finally:
            node.destroy_node()
            rclpy.shutdown()
            self.stop_all()
        rep_path = self.out / "report.json"
        if not rep_path.exists():
            err = self.out / "report_error.txt"
            raise ExperimentError("the evaluator wrote no report" + (f": {err.read_text().strip()}" if err.exists() else ""))
        return json.loads(rep_path.read_text())

    def _cpu(self) -> dict[str, float]:
        """CPU seconds (user + system, all threads) of each node process so far, from /proc."""
        out = {}
        tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
        for name, p in self.procs.items():
            try:
                fields = Path(f"/proc/{p.pid}/stat").read_text().rsplit(")", 1)[1].split()
                out[name] = (int(fields[11]) + int(fields[12])) / tick
            except (OSError, IndexError, ValueError):
                pass
        return out

    def _wait_graph(self, node: Any) -> None:
        import rclpy

        deadline = time.time() + self.s.startup_timeout_s
        while True:
            self.check_alive()
            missing = {t: n for t, n in REQUIRED.items() if node.count_subscribers(t) < n}
            services = {s for s, _ in node.get_service_names_and_types()}
            need = {"/driver/enable", "/trajectory_publisher/start"} - services
            if not missing and not need:
                break
            if time.time() > deadline:
                raise ExperimentError(f"nodes did not come up within {self.s.startup_timeout_s:g} s: waiting for subscribers {missing}, services {sorted(need)}")
            rclpy.spin_once(node, timeout_sec=0.1)
        # let the publishers' side of discovery catch up too
        end = time.time() + 1.0
        while time.time() < end:
            rclpy.spin_once(node, timeout_sec=0.05)

    def _call(self, node: Any, srv_type: Any, name: str) -> None:
        import rclpy

        client = node.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=10.0):
            raise ExperimentError(f"service {name} is not available")
        fut = client.call_async(srv_type.Request())
        rclpy.spin_until_future_complete(node, fut, timeout_sec=10.0)
        res = fut.result()
        if res is None or not res.success:
            raise ExperimentError(f"{name} refused: {getattr(res, 'message', 'no answer')}")
        node.destroy_client(client)


def run(s: Settings, plots_too: bool = True) -> dict[str, Any]:
    """Run the experiment; returns report.json's content. Plots go next to it."""
    from . import plots, report
    from .analyze import load

    exp = Experiment(s)
    rep = exp.run()
    rep["runner"] = {"cpu_s": exp.cpu_s, "wall_s": exp.wall_s}
    if not plots_too:
        return rep
    exp.say("")
    exp.say(report.table(rep))
    data = load(exp.bag)
    paths = plots.make_all(data, rep, exp.out)
    exp.say(f"\nbag: {exp.bag}\nreport: {exp.out / 'report.json'}, {exp.out / 'report.md'}\nplots: " + ", ".join(p.name for p in paths))
    return rep
