"""The arm as the nodes see it: the robot model they compute with (the ``robot_model``
parameter) and joint_states read in joint_1..joint_6 order."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from vs6577_common.config_yaml import ConfigError
from vs6577_common.params import Param, ParameterError
from vs6577_kinematics.model import ModelError, RobotModel, default_model_path, finite, load_model, order_joints


class JointStream:
    """Reads a raw sensor_msgs/JointState subscription: (stamp ns, the six positions in
    joint_1..joint_6 order or None, why not). Each message's names are compared as bytes
    with the last (cdr.JointPositions), and their order is worked out once per name list:
    a node at 1 kHz pays for neither a Python message nor a name lookup per sample."""

    def __init__(self) -> None:
        from vs6577_common import cdr

        self._read = cdr.JointPositions()
        self._names: list[str] | None = None
        self._order: list[int] | None = None
        self._why = ""

    def __call__(self, raw: bytes) -> tuple[int, Sequence[float] | None, str]:
        t, names, pos = self._read(raw)  # cdr.CdrError if the bytes are no JointState
        if names is not self._names:
            found, why = order_joints(names, range(len(names)))
            self._names, self._why = names, why
            self._order = None if found is None else [int(i) for i in found]
        order = self._order
        if order is None:
            return t, None, self._why
        if len(pos) != len(names):
            return t, None, f"{len(names)} names but {len(pos)} positions"
        q = pos if order == _IDENTITY6 and len(pos) == 6 else [pos[i] for i in order]
        if not finite(q):
            return t, None, "positions contain NaN/Inf"
        return t, q, ""


_IDENTITY6 = list(range(6))


# Every node that computes with the arm takes it from this file (read-only: the arm does not
# change while a node runs); the default is the installed config/vs6577_model.yaml.
ROBOT_MODEL = Param(
    "robot_model",
    str(default_model_path()),
    "robot model YAML: DH, joint limits, speed bounds (a file with another arm's numbers, same format)",
)


def robot_model(cfg: dict[str, Any]) -> RobotModel:
    """The arm named by the robot_model parameter, or ParameterError saying what is wrong with the file."""
    path = cfg["robot_model"]
    try:
        return load_model(path)
    except ConfigError as exc:  # it names the file
        raise ParameterError(f"robot_model: {exc}") from None
    except (ModelError, ValueError, TypeError, KeyError) as exc:
        raise ParameterError(f"robot_model {path}: {exc}") from None
