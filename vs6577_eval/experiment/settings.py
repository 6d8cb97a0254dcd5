"""What an experiment run is given: its settings, the node parameter overrides checked before any
process starts, and how a value is written on a command line."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vs6577_common.topics import NODES
from vs6577_kinematics.share import share_file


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
    if name == "feedforward_filter_hz" and value:
        from vs6577_driver.reference_filter import cutoff_error

        return cutoff_error(float(value)) or None
    return None


def config_file() -> Path:
    """config/experiment.yaml of the installed package, or of this checkout."""
    return share_file("config", "experiment.yaml")


@dataclass
class Settings:
    out_dir: Path
    profile: str = "short"  # the paper's profile; with a path, one of the file's ("" its own durations)
    path: str = ""  # a path file; "" the paper's experiment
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
    one_process: bool = False  # the five nodes in one process and executor (experiment_nodes)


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
