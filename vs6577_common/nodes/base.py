"""The node class every vs6577 node derives from, and the lookup of a node's class.

``VsNode`` declares the class's ``PARAMS`` into ``self.cfg``, serves ``~/matched`` (what the
experiment runner waits on before a trajectory starts), and names the hooks the process loop
(``runtime.run_nodes``) calls: ``on_parameter`` when a dynamic parameter is set, ``done`` when
the node has finished its work, ``on_shutdown`` once before it is destroyed.
"""

from __future__ import annotations

import importlib
import json
from typing import Any, ClassVar

from rclpy.node import Node

from vs6577_common.nodes.params import declare
from vs6577_common.params import Param


class VsNode(Node):
    """A vs6577 node: its parameters declared and checked, its state for the process loop."""

    NAME: ClassVar[str]
    PARAMS: ClassVar[tuple[Param, ...]] = ()
    # The process's thread switch interval this node needs (None: Python's default). A thread that
    # keeps the GIL through a burst holds a 1 kHz callback up to one interval (5 ms by default);
    # the process loop sets the smallest its nodes ask for (docs/benchmarks.md, bag writer).
    SWITCH_INTERVAL_S: ClassVar[float | None] = None

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(self.NAME, **node_kwargs)  # e.g. context=, for a node hosted beside others
        self.done = False  # set when the node's work is over: the process loop shuts it down
        self.cfg = declare(self, self.PARAMS, self.on_parameter)
        self._serve_matched()

    def on_parameter(self, name: str, value: Any) -> None:
        """A dynamic parameter was set to value (already checked and in ``self.cfg``)."""

    def on_shutdown(self) -> None:
        """Called once before the node is destroyed (the evaluator closes its bag here)."""

    def _serve_matched(self) -> None:
        """``~/matched`` (std_srvs/Trigger): each of the node's publishers and subscriptions with
        the peers it has matched, as JSON {"pub": {topic: n}, "sub": {topic: n}}.

        The ROS graph lists an endpoint as soon as its participant is discovered, before the
        writers and readers have matched each other; messages sent in between are lost. A runner
        that starts a trajectory waits on this, each side's own count, instead."""
        from std_srvs.srv import Trigger

        def matched(req: Any, res: Any) -> Any:
            pubs: dict[str, int] = {}
            subs: dict[str, int] = {}
            for p in self.publishers:
                pubs[p.topic_name] = max(pubs.get(p.topic_name, 0), p.get_subscription_count())
            for s in self.subscriptions:
                subs[s.topic_name] = max(subs.get(s.topic_name, 0), s.get_publisher_count())
            res.success, res.message = True, json.dumps({"pub": pubs, "sub": subs})
            return res

        self.create_service(Trigger, "~/matched", matched)


def node_class(module_name: str) -> type[VsNode]:
    """The one VsNode subclass a node module defines (vs6577_common.topics.NODES names the modules)."""
    module = importlib.import_module(module_name)
    found = [
        v
        for v in vars(module).values()
        if isinstance(v, type) and issubclass(v, VsNode) and v is not VsNode and v.__module__ == module_name
    ]
    if len(found) != 1:
        raise LookupError(f"{module_name} defines {len(found)} node classes; a node module defines one")
    return found[0]
