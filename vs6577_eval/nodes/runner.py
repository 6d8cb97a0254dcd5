"""The experiment runner: each node in its own process (as a launch file would), then report and plots.

Used by `vs6577 experiment`. Steps: start rmse_evaluator, fk_publisher, driver,
ik_solver and trajectory_publisher (autostart off) with config/experiment.yaml
and the given overrides; wait until every stream has its subscribers; enable
the driver; start the trajectory; wait for "done" on trajectory_phase and a
settling time; stop the nodes with SIGINT (evaluator last, so the bag closes
with everything in it); print the per-phase table; draw the plots from the bag.

Stops: the nodes run in one process group of their own, so a Ctrl-C at the terminal
reaches only this runner. SIGINT, SIGTERM or SIGHUP here stops the trajectory and then
the nodes in order, as at the end of a run: the evaluator closes the bag and writes the
report, marked interrupted. A second signal kills the whole group at once. Each node
also gets SIGTERM from the kernel when this process dies (PR_SET_PDEATHSIG), so even a
SIGKILL of the runner leaves no node behind, and the evaluator still closes its bag.
"""

from __future__ import annotations

import ctypes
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

import yaml

from vs6577_common.topics import (
    FK_POSE,
    JOINT_COMMAND,
    JOINT_STATES,
    NODES,
    ONE_PROCESS,
    REFERENCE_POSE,
    TRAJECTORY_PHASE,
)
from vs6577_kinematics.share import share_file

# topic -> subscribers that must be in the graph before the trajectory starts
REQUIRED = {REFERENCE_POSE: 2, JOINT_COMMAND: 2, JOINT_STATES: 2, FK_POSE: 1}
# node -> ("pub" | "sub", topic, peers it must have matched itself): each writer has matched each
# reader of its stream and each reader its writer, as the nodes see it (their ~/matched service)
MATCHED = {
    "trajectory_publisher": (("pub", REFERENCE_POSE, 2),),
    "ik_solver": (("sub", REFERENCE_POSE, 1), ("pub", JOINT_COMMAND, 2)),
    "driver": (("sub", JOINT_COMMAND, 1), ("pub", JOINT_STATES, 2)),
    "fk_publisher": (("sub", JOINT_STATES, 1), ("pub", FK_POSE, 1)),
    "rmse_evaluator": tuple(("sub", t, 1) for t in (REFERENCE_POSE, JOINT_COMMAND, JOINT_STATES, FK_POSE)),
}


class ExperimentError(RuntimeError):
    """The experiment could not run to the end; the message says where it stopped."""


class SettingsError(ExperimentError):
    """A --set override names an unknown node or parameter, or a value it does not allow."""


class KilledError(ExperimentError):
    """Stopped by a second signal: everything was killed at once."""


def check_overrides(overrides: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The overrides with each value as its parameter declares it, or SettingsError before anything starts."""
    from vs6577_common.nodes.base import node_class  # the node modules import rclpy

    modules = NODES
    out: dict[str, dict[str, Any]] = {}
    for node, params in overrides.items():
        if node not in modules:
            raise SettingsError(f"--set {node}.*: no node {node!r}; the nodes are {', '.join(sorted(modules))}")
        specs = {p.name: p for p in node_class(modules[node]).PARAMS}
        for name, value in params.items():
            spec = specs.get(name)
            if spec is None:
                raise SettingsError(
                    f"--set {node}.{name}: {node} has no parameter {name!r}; it has {', '.join(sorted(specs))}"
                )
            value = spec.coerce(value)
            if isinstance(spec.default, str) and not isinstance(value, str):
                value = json.dumps(value)  # a frame or port name that looks like a number
            why = spec.check(value)
            if why is None:
                why = _node_check(node, name, value, {**overrides.get(node, {})})
            if why:
                raise SettingsError(f"--set {node}.{name}={value!r}: {why}")
            out.setdefault(node, {})[name] = value
    return out


def _node_check(node: str, name: str, value: Any, given: dict[str, Any]) -> str | None:
    """What a node would refuse at start-up, found before anything starts: the driver's servo file
    and initial joints against the arm's limits."""
    if node != "driver":
        return None
    from vs6577_kinematics.model import ModelError, default_model_path, load_model

    try:
        model = load_model(str(given.get("robot_model") or default_model_path()))
    except (OSError, ModelError, ValueError) as exc:
        return f"robot_model: {exc}"
    if name == "servo_config" and value:
        from vs6577_driver.servo_params import ServoConfigError, load_servo_file

        try:
            load_servo_file(value, model)
        except ServoConfigError as exc:
            return str(exc)
    if name == "initial_joints" and not model.within_limits([float(v) for v in value]):
        return f"initial_joints {value} are outside the joint limits (rad)"
    return None


def die_with_parent(parent: int) -> None:
    """In the child before exec: get SIGTERM when the runner dies, however it dies (Linux)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the runner died between fork and prctl
        os._exit(1)


def process_cpu_s(pid: int) -> float | None:
    """CPU seconds (user + system, all threads) of a live process so far, from /proc; None if gone."""
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / tick
    except (OSError, IndexError, ValueError):
        return None


def config_file() -> Path:
    """config/experiment.yaml of the installed package, or of this checkout."""
    return share_file("config", "experiment.yaml")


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
    # the driver in mode serial against `vs6577 emulator`: "" none, "tcp" or "udp" (Ethernet slave mode), or a
    # baud rate as text (a pty at that baud; below ~283 kbaud the driver refuses slave mode)
    emulator: str = ""
    emulator_servo: str = ""  # the emulator's servo YAML (the "robot" of a virtual-to-real loop); '' = default
    one_process: bool = False  # the five nodes in one process and executor (vs6577_eval.nodes.together)


def ros_value(v: Any) -> str:
    """A parameter value as `--ros-args -p name:=value` takes it."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(ros_value(x) for x in v) + "]"
    if isinstance(v, str):
        # a YAML single-quoted scalar: a '#', ':' or leading digit stays part of the string
        return "'" + v.replace("'", "''") + "'"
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
        self.pgid = 0  # the nodes' process group
        self.signals = 0  # SIGINT/SIGTERM/SIGHUP received
        self.interrupted = False
        self.killed = False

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
                p.update(mode="serial", port=self.emulator_port)
                if self.s.emulator not in ("tcp", "udp"):
                    p["baud"] = int(self.s.emulator)
        if node == "rmse_evaluator":
            p.update(report_dir=str(self.out), bag_path=str(self.bag))
        p.update(self.s.overrides.get(node, {}))
        return p

    def _spawn(self, cmd: list[str], env: dict[str, str], **kw: Any) -> subprocess.Popen:
        parent = os.getpid()
        p = subprocess.Popen(cmd, env=env, process_group=self.pgid, preexec_fn=lambda: die_with_parent(parent), **kw)
        if not self.pgid:
            self.pgid = p.pid
        return p

    def on_signal(self, signum: int, frame: Any) -> None:
        self.signals += 1
        if self.signals == 1:
            self.interrupted = True
            self.say(
                f"\n{signal.Signals(signum).name}: stopping the trajectory and the nodes in order (again: kill at once)"
            )
            return
        self.killed = True
        self.kill_all()

    def kill_all(self) -> None:
        if self.pgid:
            try:
                os.killpg(self.pgid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def start_nodes(self) -> None:
        if self.bag.exists():
            raise ExperimentError(f"{self.bag} exists already: choose a new --out directory")
        (self.out / "logs").mkdir(parents=True, exist_ok=True)
        cfg = config_file()
        env = dict(os.environ if self.s.env is None else self.s.env)
        env.setdefault("PYTHONUNBUFFERED", "1")
        if self.s.emulator:
            net = self.s.emulator in ("tcp", "udp")
            link = [f"--{self.s.emulator}", "127.0.0.1:0"] if net else ["--pty", "--baud", self.s.emulator]
            cmd = [self.s.python, "-m", "vs6577_eval.cli", "emulator", *link]
            if self.s.emulator_servo:
                cmd += ["--servo", str(Path(self.s.emulator_servo).resolve())]
            self.emulator = self._spawn(cmd, env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            assert self.emulator.stdout is not None
            where = self.emulator.stdout.readline().strip()
            if not (where.startswith("/dev/") or (net and where.startswith("127.0.0.1:"))):
                raise ExperimentError(f"the emulator did not start: {where}")
            scheme = {"tcp": "socket://", "udp": "udp://"}.get(self.s.emulator, "")
            self.emulator_port = scheme + where
        if self.s.one_process:
            # one process, so each node's values go in a file keyed by node name (-p reaches every node)
            overrides = self.out / "logs" / "parameters.yaml"
            overrides.write_text(
                yaml.safe_dump({f"/**/{name}": {"ros__parameters": self.params(name)} for name in NODES})
            )
            name, module = ONE_PROCESS
            cmd = [
                self.s.python,
                "-m",
                module,
                "--ros-args",
                "--params-file",
                str(cfg),
                "--params-file",
                str(overrides),
            ]
            self._start(name, cmd, env)
            return
        for name, module in NODES.items():
            cmd = [self.s.python, "-m", module, "--ros-args", "--params-file", str(cfg)]
            for k, v in self.params(name).items():
                cmd += ["-p", f"{k}:={ros_value(v)}"]
            self._start(name, cmd, env)

    def _start(self, name: str, cmd: list[str], env: dict[str, str]) -> None:
        log = open(self.out / "logs" / f"{name}.log", "w")
        self.logs[name] = log
        self.procs[name] = self._spawn(cmd, env, stdout=log, stderr=subprocess.STDOUT)

    def check_alive(self) -> None:
        if self.interrupted:  # stopping anyway; a node killed by a second signal is no surprise
            return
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
        if self.s.one_process:  # run_nodes stops the process's nodes in that order itself
            self.stop([ONE_PROCESS[0]], 300.0)
        for name in ("trajectory_publisher", "ik_solver", "driver", "fk_publisher"):
            self.stop([name], 20.0)
            time.sleep(0.2 if name in self.procs else 0.0)
        self.stop(["rmse_evaluator"], 300.0)
        if self.emulator is not None and self.emulator.poll() is None:
            self.emulator.send_signal(signal.SIGINT)
            try:
                self.emulator.wait(5)
            except subprocess.TimeoutExpired:
                self.emulator.kill()

    def run(self) -> dict[str, Any]:
        handlers = {sig: signal.signal(sig, self.on_signal) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
        try:
            return self._run()
        finally:
            for sig, old in handlers.items():
                signal.signal(sig, old)

    def _run(self) -> dict[str, Any]:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        from vs6577_common.nodes.qos import LATCHED_QOS

        context = None
        executor = None
        node = None
        try:
            self.start_nodes()
            # rclpy's own handlers would shut the context down under us on Ctrl-C: ours decide
            context = rclpy.Context()
            rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
            node = rclpy.create_node("vs6577_experiment", context=context)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            phases: list[str] = []

            def on_phase(msg: Any) -> None:
                phases.append(msg.data)

            node.create_subscription(String, TRAJECTORY_PHASE, on_phase, LATCHED_QOS)
            self._wait_graph(executor, node)
            if not self.interrupted:
                self._call(executor, node, Trigger, "/driver/enable")
                self._start_trajectory(executor, node, Trigger)
                self.say(f"experiment started ({self.s.profile} profile); output in {self.out}")
            cpu0, t0 = self._cpu(), time.time()
            seen = 0
            while "done" not in phases and not self.interrupted:
                executor.spin_once(timeout_sec=0.05)  # short: a signal is handled only between waits
                self.check_alive()
                while seen < len(phases):
                    self.say(f"  phase: {phases[seen]}")
                    seen += 1
            cpu1 = self._cpu()
            self.wall_s = time.time() - t0
            self.cpu_s = {n: cpu1[n] - cpu0[n] for n in cpu1 if n in cpu0}
            end = time.time() + (0.0 if self.interrupted else self.s.settle_s)
            while time.time() < end and not self.interrupted:
                executor.spin_once(timeout_sec=0.05)
        finally:
            if executor is not None:
                executor.shutdown()
            if node is not None:
                node.destroy_node()
            if context is not None and context.ok():
                rclpy.shutdown(context=context)
            self.stop_all()
        if self.killed:
            raise KilledError(
                "interrupted twice: every node was killed at once; the bag may lack metadata.yaml (`vs6577 "
                "recover` rebuilds it)"
            )
        rep_path = self.out / "report.json"
        if not rep_path.exists():
            err = self.out / "report_error.txt"
            raise ExperimentError(
                "the evaluator wrote no report" + (f": {err.read_text().strip()}" if err.exists() else "")
            )
        return json.loads(rep_path.read_text())

    def _start_trajectory(self, executor: Any, node: Any, srv: Any) -> None:
        """Start the trajectory; it refuses until the driver's status says it accepts commands."""
        deadline = time.time() + 20.0
        while True:
            res = self._call(executor, node, srv, "/trajectory_publisher/start", check=False)
            if res.success or self.interrupted:
                return
            if "not ready" not in res.message or time.time() > deadline:
                raise ExperimentError(f"/trajectory_publisher/start refused: {res.message}")
            end = time.time() + 0.1
            while time.time() < end:
                executor.spin_once(timeout_sec=0.02)

    def _cpu(self) -> dict[str, float]:
        """CPU seconds of each node process so far."""
        out = {}
        for name, p in self.procs.items():
            cpu = process_cpu_s(p.pid)
            if cpu is not None:
                out[name] = cpu
        return out

    def _wait_graph(self, executor: Any, node: Any) -> None:
        deadline = time.time() + self.s.startup_timeout_s
        while not self.interrupted:
            self.check_alive()
            missing = {t: n for t, n in REQUIRED.items() if node.count_subscribers(t) < n}
            services = {s for s, _ in node.get_service_names_and_types()}
            need = {"/driver/enable", "/trajectory_publisher/start"} - services
            if not missing and not need:
                break
            if time.time() > deadline:
                raise ExperimentError(
                    f"nodes did not come up within {self.s.startup_timeout_s:g} s: waiting for subscribers "
                    f"{missing}, services {sorted(need)}"
                )
            executor.spin_once(timeout_sec=0.1)
        self._wait_matched(executor, node, deadline)

    def _wait_matched(self, executor: Any, node: Any, deadline: float) -> None:
        """Until every stream's writer and readers have matched each other, as each node reports it."""
        from std_srvs.srv import Trigger

        pending = dict(MATCHED)
        while pending and not self.interrupted:
            self.check_alive()
            for name in list(pending):
                res = self._call(executor, node, Trigger, f"/{name}/matched", check=False)
                seen = json.loads(res.message) if res is not None and res.success else {"pub": {}, "sub": {}}
                short = [(k, t, n) for k, t, n in pending[name] if seen[k].get("/" + t, 0) < n]
                if short:
                    pending[name] = tuple(short)
                else:
                    del pending[name]
            if not pending:
                return
            if time.time() > deadline:
                raise ExperimentError(
                    f"nodes did not match their peers within {self.s.startup_timeout_s:g} s: still waiting for "
                    + "; ".join(f"{n} {k} {t} ({c} peers)" for n, e in pending.items() for k, t, c in e)
                )
            end = time.time() + 0.1
            while time.time() < end:
                executor.spin_once(timeout_sec=0.02)

    def _call(self, executor: Any, node: Any, srv_type: Any, name: str, check: bool = True) -> Any:
        client = node.create_client(srv_type, name)
        try:
            deadline = time.time() + 10.0
            while not client.service_is_ready():
                if time.time() > deadline or self.interrupted:
                    raise ExperimentError(f"service {name} is not available")
                executor.spin_once(timeout_sec=0.05)
            fut = client.call_async(srv_type.Request())
            deadline = time.time() + 10.0
            while not fut.done() and time.time() < deadline:
                executor.spin_once(timeout_sec=0.05)
            res = fut.result()
            if res is None or (check and not res.success):
                raise ExperimentError(f"{name} refused: {getattr(res, 'message', 'no answer')}")
            return res
        finally:
            node.destroy_client(client)


def interrupted(rep: dict[str, Any]) -> bool:
    """Whether a signal (Ctrl-C, SIGTERM) stopped the run whose report this is."""
    return bool(rep.get("runner", {}).get("interrupted"))


def run(s: Settings, plots_too: bool = True) -> dict[str, Any]:
    """Run the experiment; returns report.json's content. Plots go next to it."""
    from vs6577_eval import plots, report
    from vs6577_eval.bag import load

    exp = Experiment(s)
    rep = exp.run()
    # interrupted: a signal stopped this run; a command of several runs stops there too
    rep["runner"] = {"cpu_s": exp.cpu_s, "wall_s": exp.wall_s, "interrupted": exp.interrupted}
    exp.say("")
    exp.say(report.table(rep))
    names = "none (no motion recorded)" if plots_too else "not drawn (--no-plots)"
    if plots_too and any(ph["n"] for ph in rep["phases"].values()):
        paths = plots.make_all(load(exp.bag), rep, exp.out)
        names = ", ".join(p.name for p in paths)
    exp.say(f"\nbag: {exp.bag}\nreport: {exp.out / 'report.json'}, {exp.out / 'report.md'}\nplots: {names}")
    return rep
