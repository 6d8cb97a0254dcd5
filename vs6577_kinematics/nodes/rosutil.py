"""Shared rclpy plumbing for the vs6577 nodes: QoS, validated parameters, executor, main().

Only node modules import this (it imports rclpy); the kinematics core does not.
"""

from __future__ import annotations

import gc
import importlib
import math
import os
import re
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future

from vs6577_common.topics import DIAGNOSTICS, QOS_CLASSES
from vs6577_kinematics.model import ModelError, RobotModel, default_model_path, finite, load_model, order_joints


def qos_profile(kind: str) -> QoSProfile:
    """The rclpy profile of a QoS class of vs6577_common.topics (the one place the QoS is written)."""
    reliability, durability, depth = QOS_CLASSES[kind]
    return QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE if reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if durability == "transient_local" else DurabilityPolicy.VOLATILE,
    )


STREAM_QOS = qos_profile("stream")
STREAM_DEPTH = STREAM_QOS.depth
LATCHED_QOS = qos_profile("latched")
STATUS_QOS = qos_profile("status")
DIAGNOSTICS_QOS = qos_profile("diagnostics")


class ParameterError(ValueError):
    """A parameter value outside what is allowed (the message says what is)."""


@dataclass(frozen=True)
class Param:
    """A declared parameter: default, description, and what values are allowed."""

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    choices: Sequence[str] | None = None
    # True: the node reads it at each use, so set_parameters takes effect at once. False: read
    # at start-up only, declared read-only so that set_parameters is refused with the reason.
    dynamic: bool = False

    def allowed(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(self.choices)
        if self.lo is not None and self.hi is not None:
            return f"[{self.lo:.10g}, {self.hi:.10g}]"
        if isinstance(self.default, bool):
            return "true or false"
        if isinstance(self.default, list):
            return f"{len(self.default)} numbers"
        return "a string"

    def check(self, value: Any) -> str | None:
        """None when value is allowed, else the reason."""
        if isinstance(self.default, bool):
            return None if isinstance(value, bool) else f"{self.name} must be true or false, got {value!r}"
        if isinstance(self.default, (int, float)) and not isinstance(value, bool):
            if not isinstance(value, (int, float)):
                return f"{self.name} must be a number {self.allowed()}, got {value!r}"
            if self.lo is not None and not (self.lo <= value <= (self.hi if self.hi is not None else value)):
                return f"{self.name}={value!r} is out of range: allowed {self.allowed()}"
            if value != value:  # NaN
                return f"{self.name} must not be NaN"
        if self.choices is not None and value not in self.choices:
            return f"{self.name}={value!r} is not allowed: choose {self.allowed()}"
        return None


def declare(node: Node, params: Sequence[Param]) -> dict[str, Any]:
    """Declare parameters with descriptors and ranges; refuse bad values with the allowed range.

    Values come from the defaults, a --params-file or -p overrides. At run time,
    set_parameters on a read-only parameter is refused by rclpy ("read-only"); on a
    dynamic one it is checked the same way, and once accepted the returned dict holds the
    new value (nodes read it at each use) and ``node.on_parameter(name, value)`` is called
    if the node defines it.
    """
    by_name = {p.name: p for p in params}
    values: dict[str, Any] = {}
    for p in params:
        when = "settable at run time" if p.dynamic else "read-only: set it at start-up"
        desc = ParameterDescriptor(
            description=f"{p.description} (allowed: {p.allowed()}; {when})", read_only=not p.dynamic
        )
        if p.lo is not None and p.hi is not None:
            if isinstance(p.default, int) and not isinstance(p.default, bool):
                desc.integer_range = [IntegerRange(from_value=int(p.lo), to_value=int(p.hi), step=0)]
            elif isinstance(p.default, float):
                desc.floating_point_range = [FloatingPointRange(from_value=float(p.lo), to_value=float(p.hi), step=0.0)]
        try:
            value = node.declare_parameter(p.name, p.default, desc).value
        except Exception as exc:  # rclpy raises several types for a bad override
            raise ParameterError(f"parameter {p.name}: {exc}; allowed {p.allowed()}") from None
        if isinstance(p.default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        reason = p.check(value)
        if reason:
            raise ParameterError(reason)
        values[p.name] = value

    def on_set(changes: list[Any]) -> SetParametersResult:
        accepted = []
        for c in changes:
            spec = by_name.get(c.name)
            if spec is None:
                continue
            value = c.value
            if isinstance(spec.default, float) and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            reason = spec.check(value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            accepted.append((spec.name, value))
        hook = getattr(node, "on_parameter", None)
        for name, value in accepted:
            values[name] = value
            if hook is not None:
                hook(name, value)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    return values


def make_executor() -> Any:
    """The executor named by VS6577_EXECUTOR: 'events' (default), 'single' or 'multi'.

    rclpy's EventsExecutor (C++, rclpy.experimental) is the default: with the
    SingleThreadedExecutor the nodes cannot keep up with 1024 Hz on two cores
    (queues grew to 2 s); see the README's pipeline benchmark.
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
    which at 1 kHz per stream cost a node process more CPU than its own work (README, pipeline)."""
    executor.spin_until_future_complete(_NEVER, timeout_sec=timeout_s)


_NEVER = Future()  # spin_slice's stop condition: never done, so each slice ends at its timeout


def run_node(factory: Callable[[], Node], argv: Sequence[str] | None = None) -> int:
    """Create, spin and cleanly destroy a node; SIGINT and SIGTERM both shut it down.

    The node may define ``on_shutdown()``, called once before destruction
    (the evaluator closes its bag there).
    """
    return run_nodes([factory], argv)


def run_nodes(factories: Sequence[Callable[[], Node]], argv: Sequence[str] | None = None) -> int:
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
    nodes: list[Node] = []
    executor = None
    stop = {"flag": False}

    def request_stop(signum: int, frame: Any) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    code = 0

    def finish(node: Node, drain_s: float) -> None:
        nonlocal code
        nodes.remove(node)
        hook = getattr(node, "on_shutdown", None)
        if hook is not None:
            try:
                hook()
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
            serve_matched(nodes[-1])
        # Start-up data (a 440k-sample trajectory, message classes...) lives for the whole
        # run: keep it out of the garbage collector's scans, whose pauses stall callbacks.
        gc.collect()
        gc.freeze()
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        while nodes and rclpy.ok() and not stop["flag"]:
            spin_slice(executor)  # a signal is seen between slices
            for node in [n for n in nodes if getattr(n, "done", False)]:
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


def _node_name(factories: Sequence[Callable[[], Node]]) -> str:
    return ", ".join(getattr(f, "__name__", "node") for f in factories)


def ros_args_error(text: str) -> str:
    """rcl's message for --ros-args it cannot parse, as one line with what is allowed."""
    text = text.removeprefix("failed to initialize rcl: ")
    text = re.sub(r",? at /\S+:\d+", "", text).replace("Error: error not set", "").strip().rstrip(".")
    return (
        f"{text}. Write each parameter as -p name:=value with a YAML value: a list holds one type "
        "(write [0.0, 0.0, 1.57], not [0, 0, 1.57]), and an empty string is -p name:=''"
    )


def serve_matched(node: Node) -> None:
    """``~/matched`` (std_srvs/Trigger): each of the node's publishers and subscriptions with the
    peers it has matched, as JSON {"pub": {topic: n}, "sub": {topic: n}}.

    The ROS graph lists an endpoint as soon as its participant is discovered, before the writers
    and readers have matched each other; messages sent in between are lost. A runner that starts a
    trajectory waits on this, each side's own count, instead."""
    import json

    from std_srvs.srv import Trigger

    def matched(req: Any, res: Any) -> Any:
        pubs: dict[str, int] = {}
        subs: dict[str, int] = {}
        for p in node.publishers:
            pubs[p.topic_name] = max(pubs.get(p.topic_name, 0), p.get_subscription_count())
        for s in node.subscriptions:
            subs[s.topic_name] = max(subs.get(s.topic_name, 0), s.get_publisher_count())
        res.success, res.message = True, json.dumps({"pub": pubs, "sub": subs})
        return res

    node.create_service(Trigger, "~/matched", matched)


class Diagnostics:
    """Counts refusals by reason and publishes a DiagnosticArray on ``/diagnostics`` once a second.

    Level is WARN while refusals happened in the last period, OK otherwise;
    ``error(...)`` latches ERROR until ``clear_error()``.
    """

    def __init__(self, node: Node, name: str, period_s: float = 1.0) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.node = node
        self.name = name
        self.counts: dict[str, int] = {}
        self.values: dict[str, str] = {}
        self.last_reason = ""
        self._recent = 0
        self._error: str | None = None
        # an error that was raised and cleared between two reports must still be reported
        self._error_since_report: str | None = None
        self.errors = 0
        self._logged: dict[str, float] = {}
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAGNOSTICS_QOS)
        node.create_timer(period_s, self.publish)

    def refuse(self, reason_key: str, detail: str) -> None:
        """Count one refused input; log it, rate-limited so a flood cannot swamp the log."""
        self.counts[reason_key] = self.counts.get(reason_key, 0) + 1
        self.last_reason = detail
        self._recent += 1
        # at most one line per reason and second, so one flood cannot hide another reason
        now = time.monotonic()
        if now - self._logged.get(reason_key, -math.inf) >= 1.0:
            self._logged[reason_key] = now
            self.node.get_logger().warning(f"refused ({reason_key}): {detail} [{self.counts[reason_key]} so far]")

    def error(self, message: str) -> None:
        self._error = message
        self._error_since_report = message
        self.errors += 1
        self.values["errors"] = str(self.errors)
        self.values["last_error"] = message
        self.node.get_logger().error(message)

    def clear_error(self) -> None:
        self._error = None

    def publish(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        st = DiagnosticStatus()
        st.name = f"{self.node.get_fully_qualified_name().lstrip('/')}: {self.name}"
        st.hardware_id = "vs6577"
        if self._error:
            st.level, st.message = DiagnosticStatus.ERROR, self._error
        elif self._error_since_report:
            st.level, st.message = DiagnosticStatus.ERROR, f"recovered from: {self._error_since_report}"
        elif self._recent:
            st.level, st.message = (
                DiagnosticStatus.WARN,
                f"{self._recent} refused in the last period; last: {self.last_reason}",
            )
        else:
            st.level, st.message = DiagnosticStatus.OK, "ok"
        self._recent = 0
        self._error_since_report = None
        st.values = [KeyValue(key=f"refused_{k}", value=str(v)) for k, v in sorted(self.counts.items())]
        st.values += [KeyValue(key=k, value=v) for k, v in sorted(self.values.items())]
        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        arr.status = [st]
        self.pub.publish(arr)


def message_class(type_name: str) -> Any:
    """The rclpy message class of a ROS type name such as "geometry_msgs/msg/PoseStamped"."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


class NodeClock:
    """A node's clock now, in ns, for callbacks at 1 kHz: time.time_ns() (what the node's ROS
    clock reads) unless use_sim_time made that clock follow /clock.

    rclpy's ROSClock.now() builds a Time object and ros_time_is_active takes a lock and calls C
    (~1 us a call, several calls a cycle); whether ROS time is active is read here only when
    use_sim_time is set, so switching it at run time still takes effect at once."""

    __slots__ = ("_clock", "_sim")
    _clock: Any  # a ROSClock (its type says Clock)

    def __init__(self, node: Node) -> None:
        self._clock = node.get_clock()
        self._sim = bool(self._clock.ros_time_is_active)
        node.add_post_set_parameters_callback(self._on_set)

    def _on_set(self, params: list[Any]) -> None:
        if any(p.name == "use_sim_time" for p in params):
            self._sim = bool(self._clock.ros_time_is_active)

    def __call__(self) -> int:
        return self._clock.now().nanoseconds if self._sim else time.time_ns()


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
ROBOT_MODEL = Param("robot_model", str(default_model_path()), "robot model YAML (DH, joint limits, speed bounds)")


def robot_model(cfg: dict[str, Any]) -> RobotModel:
    """The arm named by the robot_model parameter, or ParameterError saying what is wrong with the file."""
    path = cfg["robot_model"]
    try:
        return load_model(path)
    except OSError as exc:
        raise ParameterError(f"robot_model {path}: {exc.strerror or exc}") from None
    except (ModelError, ValueError, TypeError, KeyError) as exc:
        raise ParameterError(f"robot_model {path}: {exc}") from None
