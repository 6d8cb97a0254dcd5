"""Shared fixtures for the vs6577 test suite."""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vs6577_eval import reference

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
# a path with corners: a circle's poses at 100 Hz, replayed piecewise linear (docs/feedforward.md)
CIRCLE_POSES = REPO / "config" / "paths" / "circle_poses.yaml"
# CI and developer machines have the project's shared/ folder beside the repository.
SHARED_REFERENCE = REPO.parent / "shared" / "reference" / "fk_vectors.json"


# The short profile's shape in 10 s instead of 30 s, for tests that need a whole run but not its
# length (synthetic bags for compare, plots and bag integrity).
BRIEF = reference.ExperimentProfile(name="brief", transition_s=2.0, circle_s=6.0, return_s=2.0)


def brief_path_file(directory: Path) -> Path:
    """config/paths/paper.yaml with BRIEF's durations, as a path file in directory: the paper's
    experiment over ROS in 10 s, for tests that check what a run does, not its figures."""
    import yaml

    spec = yaml.safe_load((REPO / "config" / "paths" / "paper.yaml").read_text())
    spec.pop("profiles")
    spec["name"] = BRIEF.name
    for seg, s in zip(spec["segments"], (BRIEF.transition_s, BRIEF.circle_s, BRIEF.return_s)):
        seg["duration_s"] = s
    file = directory / "brief.yaml"
    file.write_text(yaml.safe_dump(spec))
    return file


def run_cli(*args: object) -> subprocess.CompletedProcess:
    """`vs6577 ARGS` in this process: cli.main, the installed command's own code, with its exit code,
    stdout and stderr, without an interpreter start and imports per call (~0.4 s each). An exception
    that main lets through fails the test, as its traceback would. test_cli and test_colcon run the
    command as a process. The thread's scheduling is as it was afterwards: `vs6577 emulator` raises
    its process to SCHED_FIFO before it binds, and one that could not bind left this test worker at
    that priority, above the real-time threads of the tests beside it."""
    from vs6577_eval import cli

    out, err = io.StringIO(), io.StringIO()
    argv = [str(a) for a in args]
    policy = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = cli.main(argv)
            except SystemExit as exc:  # argparse's usage errors
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    finally:
        if (os.sched_getscheduler(0), os.sched_getparam(0)) != policy:
            os.sched_setscheduler(0, *policy)
    return subprocess.CompletedProcess(["vs6577", *argv], code, out.getvalue(), err.getvalue())


INTEGRATION = Path(__file__).resolve().parent / "integration"
ROS_FIXTURES = {"ros", "ros_domain"}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark `ros` every test under test/integration/ (nodes over DDS, processes, colcon): `-m "not ros"`
    is the pure suite, test/unit/ and test/repo/. A test elsewhere that asks for a DDS domain is
    in the wrong directory, and says so."""
    for item in items:
        if INTEGRATION in item.path.parents:
            item.add_marker(pytest.mark.ros)
        elif ROS_FIXTURES & set(getattr(item, "fixturenames", ())):
            raise pytest.UsageError(f"{item.nodeid} uses a DDS domain: it belongs under test/integration/")


@pytest.fixture(scope="session")
def fk_vectors() -> list[dict]:
    return json.loads((DATA / "fk_vectors.json").read_text())["vectors"]


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture()
def ros(tmp_path):
    """(env for node processes, Procs, Probe) in a fresh DDS domain; everything is shut down after."""
    from ros_harness import Probe, Procs, next_domain, ros_env

    domain = next_domain()
    env = ros_env(domain)
    procs = Procs(env, tmp_path)
    probe = Probe(domain)
    try:
        yield env, procs, probe
    finally:
        procs.stop_all()
        probe.close()


@pytest.fixture()
def ros_domain(monkeypatch):
    """A fresh DDS domain for this test, set in this process's environment (for in-process rclpy.init)."""
    from ros_harness import next_domain, ros_env

    env = ros_env(next_domain())
    for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        monkeypatch.setenv(k, env[k])
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    return env


@pytest.fixture()
def controller_priority(tmp_path_factory):
    """For a test that serves the controller emulator, or runs the driver's link, in this process:
    this thread, and the threads it starts, at the priority of the driver's streaming thread
    (SCHED_FIFO, where the OS allows it); afterwards this thread's priority and the GIL's switch
    interval as they were (a driver's link built here raises its executor's thread, this one, and
    sets the interval). Python threads share one GIL: a thread of normal priority that holds it can
    be held off by a CPU-bound process beside the test, and with it every other thread of the
    process, past slave mode's 48 ms time-out. A test that runs a driver process against the
    emulator serves it from a process of its own instead (emulator_process.py), as a controller
    runs apart from the host. Node processes the test starts run at normal priority
    (ros_harness.Procs), as they would. Two such tests take turns across the test workers (a lock
    in their shared temporary folder): at SCHED_FIFO on two cores, the other's threads are not a
    CPU-bound process beside this one but its equal, and they held off each other's polls."""
    import fcntl

    from vs6577_driver.nodes.serial_link import FIFO_PRIORITY

    # the workers' folders share this parent (without xdist it is the user's, and sessions take turns)
    lock = open(tmp_path_factory.getbasetemp().parent / "controller_priority.lock", "w")
    fcntl.flock(lock, fcntl.LOCK_EX)
    switch = sys.getswitchinterval()
    before: tuple | None = None
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
    except (AttributeError, OSError):
        before = None  # no privilege: the test runs at the priority it has
    try:
        yield
    finally:
        if before is not None:
            os.sched_setscheduler(0, before[0], before[1])
        sys.setswitchinterval(switch)
        lock.close()  # and with it the lock
