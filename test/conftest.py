"""Shared fixtures for the vs6577 test suite."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
# CI and developer machines have the project's shared/ folder beside the repository.
SHARED_REFERENCE = REPO.parent / "shared" / "reference" / "fk_vectors.json"


# modules whose every test needs DDS (test_pipeline's module fixture runs the five nodes)
ROS_MODULES = {"test_pipeline"}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test that starts DDS nodes or talks over DDS `ros`: `-m "not ros"` is the pure suite."""
    for item in items:
        fixtures = set(getattr(item, "fixturenames", ()))
        if fixtures & {"ros", "ros_domain"} or item.module.__name__ in ROS_MODULES:  # type: ignore[attr-defined]
            item.add_marker(pytest.mark.ros)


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
