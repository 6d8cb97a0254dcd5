"""Parameter specs (vs6577_common.params) and the node class every node derives from."""

from __future__ import annotations

import math

import pytest

from vs6577_common.params import Param
from vs6577_common.topics import NODES


@pytest.mark.parametrize(
    ("spec", "given", "expected"),
    [
        (Param("rate_hz", 1024.0, "", 1.0, 1e4), 6, 6.0),
        (Param("seed", [0.0] * 6, ""), [0, 0, 1, 0, 0, 0], [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
        (Param("retries", 3, "", 1, 7), 4, 4),
        (Param("record", True, ""), True, True),
        (Param("frame_id", "base_link", ""), "map", "map"),
    ],
)
def test_coerce_writes_a_loose_value_as_the_parameter_s_type(spec, given, expected):
    value = spec.coerce(given)
    assert value == expected and type(value) is type(expected)
    if isinstance(value, list):
        assert all(type(v) is float for v in value)
    assert spec.check(value) is None


@pytest.mark.parametrize(
    ("spec", "value", "reason"),
    [
        (Param("rate_hz", 1024.0, "", 1.0, 1e4), 0.5, "rate_hz=0.5 is out of range: allowed [1, 10000]"),
        (Param("rate_hz", 1024.0, "", 1.0, 1e4), math.nan, "rate_hz must not be NaN"),
        (Param("rate_hz", 1024.0, "", 1.0, 1e4), "fast", "rate_hz must be a number [1, 10000], got 'fast'"),
        (Param("retries", 3, "", 1, 7), 2.5, "retries takes a whole number [1, 7], got 2.5"),
        (Param("record", True, ""), 1, "record must be true or false, got 1"),
        (Param("mode", "sim", "", choices=("sim", "serial")), "tcp", "choose one of sim, serial"),
        (Param("seed", [0.0] * 6, ""), [0.0] * 5, "seed takes 6 numbers, got 5"),
        (Param("seed", [0.0] * 6, ""), 1.0, "seed takes a list of 6 numbers"),
    ],
)
def test_check_names_what_is_wrong_and_what_is_allowed(spec, value, reason):
    assert reason in (spec.check(value) or "")


@pytest.mark.ros
@pytest.mark.parametrize("executable", sorted(NODES))
def test_each_node_module_defines_one_node_class_named_as_its_executable(executable):
    from vs6577_common.nodes.base import VsNode, node_class

    cls = node_class(NODES[executable])
    assert issubclass(cls, VsNode) and cls.NAME == executable
    assert len({p.name for p in cls.PARAMS}) == len(cls.PARAMS)


@pytest.mark.ros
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
