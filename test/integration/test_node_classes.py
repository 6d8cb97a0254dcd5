"""The node class every node derives from (vs6577_common.nodes.base), and the process loop's settings."""

from __future__ import annotations

import pytest

from vs6577_common.topics import NODES


@pytest.mark.parametrize("executable", sorted(NODES))
def test_each_node_module_defines_one_node_class_named_as_its_executable(executable):
    from vs6577_common.nodes.base import VsNode, node_class

    cls = node_class(NODES[executable])
    assert issubclass(cls, VsNode) and cls.NAME == executable
    assert len({p.name for p in cls.PARAMS}) == len(cls.PARAMS)


def test_the_process_loop_sets_the_smallest_switch_interval_its_nodes_ask_for():
    import sys

    from vs6577_common.nodes.runtime import set_switch_interval

    class Asks:
        def __init__(self, s):
            self.SWITCH_INTERVAL_S = s

    before = sys.getswitchinterval()
    try:
        sys.setswitchinterval(0.005)
        set_switch_interval([Asks(None), Asks(0.002), Asks(0.0005)])
        assert sys.getswitchinterval() == pytest.approx(0.0005)
        set_switch_interval([Asks(0.002)])  # never lengthened by a node that asks for less
        assert sys.getswitchinterval() == pytest.approx(0.0005)
    finally:
        sys.setswitchinterval(before)
