"""Helpers for tests that use DDS: an isolated domain per test, node processes, a probe node.

Every test that touches DDS gets its own ROS_DOMAIN_ID (a per-run base from the
pid, plus a counter) and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, and every
process it starts is killed at teardown.
"""

from __future__ import annotations

import itertools
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from vs6577_eval.experiment import ros_value

REPO = Path(__file__).resolve().parents[1]
_BASE = 1 + (os.getpid() * 7) % 180
_COUNTER = itertools.count()


def next_domain() -> int:
    return _BASE + next(_COUNTER) % 50


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def start_emulator(*args: str) -> tuple[subprocess.Popen, str]:
    """`vs6577 emulator ARGS` in a process of its own (as a controller runs apart from the host):
    the process, and where it serves (a pty path, or HOST:PORT). The caller ends it."""
    emu = subprocess.Popen(
        [sys.executable, "-m", "vs6577_eval.cli", "emulator", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=REPO,
    )
    assert emu.stdout is not None
    return emu, emu.stdout.readline().strip()


class Procs:
    """Node processes of one test; all are stopped at the end, politely first."""

    def __init__(self, env: dict[str, str], log_dir: Path) -> None:
        self.env = env
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen] = {}

    def start(
        self, name: str, module: str, params_file: str | None = None, namespace: str = "", **params: Any
    ) -> subprocess.Popen:
        cmd = [sys.executable, "-m", module, "--ros-args"] + (["--params-file", params_file] if params_file else [])
        if os.sched_getscheduler(0) != os.SCHED_OTHER:  # a node starts at normal priority, as it would
            cmd = ["chrt", "--other", "0", *cmd]
        if namespace:
            cmd += ["-r", f"__ns:={namespace}"]
        for k, v in params.items():
            cmd += ["-p", f"{k}:={ros_value(v)}"]
        log = open(self.log_dir / f"{name}.log", "w")  # closed with the process
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=self.env, cwd=REPO, start_new_session=True)
        p._log = log  # type: ignore[attr-defined]
        self.procs[name] = p
        return p

    def log(self, name: str) -> str:
        return (self.log_dir / f"{name}.log").read_text()

    def alive(self, name: str) -> bool:
        return self.procs[name].poll() is None

    def stop(self, name: str, sig: int = signal.SIGINT, timeout: float = 30.0) -> int:
        p = self.procs[name]
        if p.poll() is None:
            p.send_signal(sig)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        p._log.close()  # type: ignore[attr-defined]
        return p.returncode

    def stop_all(self) -> None:
        for name in list(self.procs):
            self.stop(name, timeout=10.0)


class Probe:
    """An rclpy node in this test process, in the test's domain, spun by hand."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("vs6577_test_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float) -> None:
        end = time.time() + seconds
        while time.time() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, cond: Callable[[], bool], timeout: float, what: str = "condition") -> None:
        end = time.time() + timeout
        while not cond():
            if time.time() > end:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.01)

    def collect(self, msg_type: Any, topic: str, qos: Any = None) -> list:
        from vs6577_common.nodes.qos import STREAM_QOS

        got: list = []
        self.node.create_subscription(msg_type, topic, got.append, qos or STREAM_QOS)
        return got

    def call(self, srv_type: Any, name: str, request: Any = None, timeout: float = 20.0) -> Any:
        client = self.node.create_client(srv_type, name)
        self.spin_until(lambda: client.service_is_ready(), timeout, f"service {name}")
        req = request if request is not None else srv_type.Request()
        end = time.time() + timeout
        # A reply can be lost when the request reaches the server before its reply writer has
        # matched this client (DDS discovery is per endpoint): ask again after 3 s without one.
        # The services called here (parameters, enable/disable/stop) answer a repeat the same way.
        while True:
            fut = client.call_async(req)
            resend = time.time() + 3.0
            while not fut.done() and time.time() < min(resend, end):
                self.executor.spin_once(timeout_sec=0.01)
            if fut.done():
                return fut.result()
            if time.time() >= end:
                raise AssertionError(f"timed out after {timeout} s waiting for reply from {name}")

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


def _value(v: object) -> Any:
    from rcl_interfaces.msg import ParameterType, ParameterValue

    if isinstance(v, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=v)
    if isinstance(v, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=v)
    if isinstance(v, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)
    if isinstance(v, list):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[float(x) for x in v])
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(v))


def set_param(probe: Probe, node: str, name: str, value: object) -> Any:
    """Set one parameter of a running node over its set_parameters service; the result."""
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters

    req = SetParameters.Request(parameters=[Parameter(name=name, value=_value(value))])
    return probe.call(SetParameters, f"/{node}/set_parameters", req).results[0]


# What a stall of this machine does to a run (the emulator shares the CPU with the nodes; a real
# controller does not): cycles without a joint state, streams delivered late, commands late.
STALL = re.compile(
    r"(joint_states: \d+ of \d+ lost|\w+: delivered up to \d+ ms after|joint_command: \d+ commands later than"
    r"|\w+: \d+ of ~\d+ output samples)"
)


# A controller link stalled past what its buffer holds: the controller faults and the driver is
# disabled (the driver measures the stall and says so); the run's other reasons follow from that
STALL_FAULT = re.compile(r"driver: faulted .*: the link stalled longer than the buffer lasts")


def stalled(reasons: list[str]) -> bool:
    """Whether run health's reasons are a stall of the machine's and nothing else."""
    if any(STALL_FAULT.match(r) for r in reasons):
        return True
    return bool(reasons) and all(STALL.match(r) for r in reasons)


def undisturbed(run: Callable[[int], dict]) -> tuple[dict, int]:
    """``run(attempt)``'s report and the attempt, run again (at most three times in all) when the
    machine stalled it, which run health must have said, and said alone (or as the fault the rest
    follows from): any other reason fails."""
    for attempt in range(3):
        rep = run(attempt)
        if rep["run"]["valid"]:
            return rep, attempt
        assert stalled(rep["run"]["reasons"]), rep["run"]["reasons"]
    pytest.fail("three runs in a row were stalled by the machine")
