"""The experiment's processes: the nodes (five, or the five in one), the controller emulator when
the driver talks to one, their logs, their CPU, and their end.

The nodes run in one process group of their own, so a Ctrl-C at the terminal reaches only the
runner, which stops them in order. Each also gets SIGTERM from the kernel when the runner dies
(PR_SET_PDEATHSIG), so even a SIGKILL of the runner leaves no node behind.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from vs6577_common.topics import NODES, ONE_PROCESS

from .settings import ExperimentError, Settings, config_file, ros_value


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


class Processes:
    """Starts, watches and stops the processes of one run; ``stopping`` set once a signal came."""

    def __init__(self, s: Settings) -> None:
        self.s = s
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Any] = {}
        self.out = s.out_dir.resolve()
        self.bag = self.out / "bag"
        self.emulator: subprocess.Popen | None = None
        self.emulator_port = ""
        self.pgid = 0  # the nodes' process group
        self.stopping = False

    def params(self, node: str) -> dict[str, Any]:
        p: dict[str, Any] = {}
        if node == "trajectory_publisher":
            p.update(step=self.s.step, autostart=False, wait_for_subscribers=0)
            if self.s.path:
                p.update(path=self.s.path, path_profile=self.s.profile)
            else:
                p["profile"] = self.s.profile
        if node == "ik_solver" and self.s.step:
            p["max_step_rad"] = 0.0  # a step reference jumps on purpose
        if node == "driver":
            p["start_enabled"] = False
            if self.s.path and not self.s.emulator:  # the simulated arm starts where the path does
                p["initial_joints"] = [float(v) for v in self._path_start()]
            if self.emulator_port:
                p.update(mode="serial", port=self.emulator_port)
                if self.s.emulator not in ("tcp", "udp"):
                    p["baud"] = int(self.s.emulator)
        if node == "rmse_evaluator":
            p.update(report_dir=str(self.out), bag_path=str(self.bag))
        p.update(self.s.overrides.get(node, {}))
        return p

    def _path_start(self) -> Any:
        from ..paths.sample import start_joints
        from ..paths.spec import load_path

        return start_joints(load_path(self.s.path))

    def _spawn(self, cmd: list[str], env: dict[str, str], **kw: Any) -> subprocess.Popen:
        parent = os.getpid()
        p = subprocess.Popen(cmd, env=env, process_group=self.pgid, preexec_fn=lambda: die_with_parent(parent), **kw)
        if not self.pgid:
            self.pgid = p.pid
        return p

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
        env = dict(os.environ if self.s.env is None else self.s.env)
        env.setdefault("PYTHONUNBUFFERED", "1")
        if self.s.emulator:
            self._start_emulator(env)
        cfg = config_file()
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

    def _start_emulator(self, env: dict[str, str]) -> None:
        net = self.s.emulator in ("tcp", "udp")
        link = [f"--{self.s.emulator}", "127.0.0.1:0"] if net else ["--pty", "--baud", self.s.emulator]
        cmd = [self.s.python, "-m", "vs6577_eval.cli", "emulator", *link]
        if self.s.emulator_servo:
            cmd += ["--servo", str(Path(self.s.emulator_servo).resolve())]
        log = self._open_log("emulator")  # its faults, and how often it was held off
        self.emulator = self._spawn(cmd, env, stdout=subprocess.PIPE, stderr=log, text=True)
        assert self.emulator.stdout is not None
        where = self.emulator.stdout.readline().strip()
        if not (where.startswith("/dev/") or (net and where.startswith("127.0.0.1:"))):
            why = where or self._log_tail("emulator")
            raise ExperimentError(f"the emulator did not start: {why}")
        scheme = {"tcp": "socket://", "udp": "udp://"}.get(self.s.emulator, "")
        self.emulator_port = scheme + where

    def _start(self, name: str, cmd: list[str], env: dict[str, str]) -> None:
        self.procs[name] = self._spawn(cmd, env, stdout=self._open_log(name), stderr=subprocess.STDOUT)

    def _open_log(self, name: str) -> Any:
        """logs/NAME.log, open for a process to write; closed when it is stopped."""
        log = open(self.out / "logs" / f"{name}.log", "w")
        self.logs[name] = log
        return log

    def _log_tail(self, name: str) -> str:
        return (self.out / "logs" / f"{name}.log").read_text()[-2000:]

    def check_alive(self) -> None:
        if self.stopping:  # stopping anyway; a node killed by a second signal is no surprise
            return
        for name, p in self.procs.items():
            if p.poll() is not None:
                raise ExperimentError(f"node {name} exited early with code {p.returncode}:\n{self._log_tail(name)}")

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
                self.emulator.wait()
        if "emulator" in self.logs:
            self.logs["emulator"].close()

    def cpu(self) -> dict[str, float]:
        """CPU seconds of each node process so far."""
        out = {}
        for name, p in self.procs.items():
            cpu = process_cpu_s(p.pid)
            if cpu is not None:
                out[name] = cpu
        return out
