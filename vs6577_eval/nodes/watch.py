"""The experiment runner's own small node: it waits until the nodes' graph and streams are up,
enables the driver, starts the trajectory and follows its phases. It has a context and an
executor of its own, and no signal handlers: the runner decides what a signal does."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String
from std_srvs.srv import Trigger

from vs6577_common.nodes.qos import LATCHED_QOS
from vs6577_common.topics import TRAJECTORY_PHASE
from vs6577_eval.experiment.graph import MATCHED, REQUIRED
from vs6577_eval.experiment.settings import ExperimentError


class Watcher:
    """``stopped()`` ends every wait early (a signal came); ``check()`` raises if a node died."""

    def __init__(self, stopped: Callable[[], bool], check: Callable[[], None], timeout_s: float) -> None:
        self.stopped, self.check, self.timeout_s = stopped, check, timeout_s
        self.phases: list[str] = []
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("vs6577_experiment", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.node.create_subscription(String, TRAJECTORY_PHASE, self._on_phase, LATCHED_QOS)

    def _on_phase(self, msg: Any) -> None:
        self.phases.append(msg.data)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        if self.context.ok():
            rclpy.shutdown(context=self.context)

    def spin(self, timeout_s: float = 0.05) -> None:
        self.executor.spin_once(timeout_sec=timeout_s)  # short: a signal is handled only between waits

    def start(self) -> None:
        """Enable the driver, then start the trajectory."""
        deadline = time.time() + 20.0
        res = None
        while res is None and not self.stopped():  # enabling twice holds as once
            res = self.call("/driver/enable", check=False)
            if res is None and time.time() > deadline:
                raise ExperimentError("/driver/enable gave no answer")
        if res is not None and not res.success:
            raise ExperimentError(f"/driver/enable refused: {res.message}")
        while True:  # the trajectory refuses until the driver's status says it accepts commands
            res = self.call("/trajectory_publisher/start", check=False)
            # "already started": an earlier call's answer was lost, the call itself was not
            if (res is not None and (res.success or res.message == "already started")) or self.stopped():
                return
            why = res.message if res is not None else "no answer"
            if (res is not None and "not ready" not in res.message) or time.time() > deadline:
                raise ExperimentError(f"/trajectory_publisher/start refused: {why}")
            self._pause(0.1)

    def wait_graph(self) -> None:
        """Until every stream has its subscribers and the services are up, then until every writer
        and reader has matched its peers."""
        deadline = time.time() + self.timeout_s
        while not self.stopped():
            self.check()
            missing = {t: n for t, n in REQUIRED.items() if self.node.count_subscribers(t) < n}
            services = {s for s, _ in self.node.get_service_names_and_types()}
            need = {"/driver/enable", "/trajectory_publisher/start"} - services
            if not missing and not need:
                break
            if time.time() > deadline:
                raise ExperimentError(
                    f"nodes did not come up within {self.timeout_s:g} s: waiting for subscribers "
                    f"{missing}, services {sorted(need)}"
                )
            self.spin(0.1)
        self._wait_matched(deadline)

    def _wait_matched(self, deadline: float) -> None:
        pending = dict(MATCHED)
        while pending and not self.stopped():
            self.check()
            for name in list(pending):
                res = self.call(f"/{name}/matched", check=False)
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
                    f"nodes did not match their peers within {self.timeout_s:g} s: still waiting for "
                    + "; ".join(f"{n} {k} {t} ({c} peers)" for n, e in pending.items() for k, t, c in e)
                )
            self._pause(0.1)

    def _pause(self, seconds: float) -> None:
        end = time.time() + seconds
        while time.time() < end:
            self.spin(0.02)

    def call(self, name: str, check: bool = True) -> Any:
        """A std_srvs/Trigger service's answer; with check, ExperimentError if it has none or refuses.
        Without, None for no answer within 10 s: a service can be ready before its answers reach
        a new client, and the caller asks again."""
        client = self.node.create_client(Trigger, name)
        try:
            deadline = time.time() + 10.0
            while not client.service_is_ready():
                if time.time() > deadline or self.stopped():
                    raise ExperimentError(f"service {name} is not available")
                self.spin()
            fut = client.call_async(Trigger.Request())
            deadline = time.time() + 10.0
            while not fut.done() and time.time() < deadline:
                self.spin()
            res = fut.result() if fut.done() else None
            if check and (res is None or not res.success):
                raise ExperimentError(f"{name} refused: {getattr(res, 'message', 'no answer')}")
            return res
        finally:
            self.node.destroy_client(client)
