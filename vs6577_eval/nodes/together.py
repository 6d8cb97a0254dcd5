"""The experiment's five nodes in one process and one executor.

    ros2 run vs6577 experiment_nodes --ros-args --params-file config/experiment.yaml
    vs6577 experiment                        (its default: the runner starts this, not five processes)
    ros2 launch vs6577 experiment.launch.py one_process:=true

The same node classes, names, topics, services and parameters as the five executables
(a parameter file keyed by node name reaches each; `-p name:=value` reaches every node that
declares name). Messages between them still go through DDS, but within one participant and
one executor: on two cores this costs about a third of the CPU of five processes (README,
pipeline benchmark). Created sinks first, stopped in reverse (the evaluator last, with
everything in its bag) on SIGINT or SIGTERM.
"""

from __future__ import annotations

import sys
from typing import Any

from vs6577_common.nodes.base import node_class
from vs6577_common.topics import NODES


def node_classes() -> list[Any]:
    """The node class of each executable, in NODES order (sinks first)."""
    return [node_class(module) for module in NODES.values()]


def main(argv: list[str] | None = None) -> int:
    from vs6577_common.nodes.runtime import run_nodes

    return run_nodes(node_classes(), argv)


if __name__ == "__main__":
    sys.exit(main())
