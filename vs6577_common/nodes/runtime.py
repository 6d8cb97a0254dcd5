"""A process's nodes: the executor, the main loop, signals, and the process-wide settings the
loop makes for its nodes (it owns the process; libraries set none)."""

from __future__ import annotations

import gc
import os
import re
import signal
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.task import Future

from vs6577_common.nodes.base import VsNode
from vs6577_common.params import ParameterError


def make_executor() -> Any:
    """The executor named by VS6577_EXECUTOR: 'events' (default), 'single' or 'multi'.

    rclpy's EventsExecutor (C++, rclpy.experimental) is the default: with the
    SingleThreadedExecutor the nodes cannot keep up with 1024 Hz on two cores
    (docs/benchmarks.md, pipeline).
    """
    kind = os.environ.get("VS6577_EXECUTOR", "events")
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == "multi":
        from rclpy.executors import MultiThreadedExecutor

        return MultiThreadedExecutor(num_threads=2)
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


def spin_slice(executor: Any, timeout_s: float = 0.05) -> None:
    """Run callbacks for up to timeout_s in one call: spin_once returns to Python after every event,
    which at 1 kHz per stream cost a node process more CPU than its own work (docs/benchmarks.md)."""
    executor.spin_until_future_complete(_NEVER, timeout_sec=timeout_s)


_NEVER = Future()  # spin_slice's stop condition: never done, so each slice ends at its timeout


def run_node(factory: Callable[[], VsNode], argv: Sequence[str] | None = None) -> int:
    """Create, spin and cleanly destroy a node; SIGINT and SIGTERM both shut it down."""
    return run_nodes([factory], argv)


def run_nodes(factories: Sequence[Callable[[], VsNode]], argv: Sequence[str] | None = None) -> int:
    """Several nodes in this process and one executor, created in the given order.

    SIGINT or SIGTERM stops them in reverse order (the last created first), each given a
    moment to let what it sent reach the others, so with sinks created first the evaluator
    stops last, with everything in its bag, as when the nodes run in separate processes. A
    node that sets ``done`` is shut down alone; the process ends when none is left.
    """
    args = list(sys.argv if argv is None else argv)
    if any(a in ("-h", "--help") for a in args[1:]) and "--ros-args" not in args:
        for factory in factories:
            print((sys.modules[factory.__module__].__doc__ or "").strip())
        return 0
    try:
        rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    except RuntimeError as exc:  # RCLError: the --ros-args did not parse
        print(f"{_node_name(factories)}: {ros_args_error(str(exc))}", file=sys.stderr)
        return 2
    nodes: list[VsNode] = []
    executor = None
    stop = {"flag": False}

    def request_stop(signum: int, frame: Any) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    code = 0

    def finish(node: VsNode, drain_s: float) -> None:
        nonlocal code
        nodes.remove(node)
        try:
            node.on_shutdown()
        except Exception as exc:
            print(f"{node.get_name()}: shutdown hook failed: {exc}", file=sys.stderr)
            code = 1
        if executor is not None:
            end = time.monotonic() + drain_s  # its last messages reach the nodes still running
            while nodes and time.monotonic() < end:
                spin_slice(executor, 0.02)
            executor.remove_node(node)
        node.destroy_node()

    try:
        for factory in factories:
            nodes.append(factory())
        set_switch_interval(nodes)
        freeze_startup_heap()
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        while nodes and rclpy.ok() and not stop["flag"]:
            spin_slice(executor)  # a signal is seen between slices
            for node in [n for n in nodes if n.done]:
                finish(node, 0.2)
    except ParameterError as exc:
        who = factories[len(nodes)].__name__ if len(nodes) < len(factories) else "node"
        print(f"{who}: {exc}", file=sys.stderr)
        code = 2
    finally:
        while nodes:
            finish(nodes[-1], 0.2 if len(nodes) > 1 else 0.0)
        if executor is not None:
            executor.shutdown()
        if rclpy.ok():
            rclpy.shutdown()
    return code


def set_switch_interval(nodes: Sequence[VsNode]) -> None:
    """Process-wide: the smallest thread switch interval the nodes ask for (VsNode.SWITCH_INTERVAL_S)."""
    wanted = [n.SWITCH_INTERVAL_S for n in nodes if n.SWITCH_INTERVAL_S is not None]
    if wanted and min(wanted) < sys.getswitchinterval():
        sys.setswitchinterval(min(wanted))


def freeze_startup_heap() -> None:
    """Process-wide: what the nodes built at start-up (a 440k-sample trajectory, message
    classes...) lives for the whole run, so keep it out of the garbage collector's scans,
    whose pauses stall callbacks."""
    gc.collect()
    gc.freeze()


def _node_name(factories: Sequence[Callable[[], VsNode]]) -> str:
    return ", ".join(getattr(f, "__name__", "node") for f in factories)


def ros_args_error(text: str) -> str:
    """rcl's message for --ros-args it cannot parse, as one line with what is allowed."""
    text = text.removeprefix("failed to initialize rcl: ")
    text = re.sub(r",? at /\S+:\d+", "", text).replace("Error: error not set", "").strip().rstrip(".")
    return (
        f"{text}. Write each parameter as -p name:=value with a YAML value: a list holds one type "
        "(write [0.0, 0.0, 1.57], not [0, 0, 1.57]), and an empty string is -p name:=''"
    )
