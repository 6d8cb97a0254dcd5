"""Parameters declared on a node from their specs (``vs6577_common.params.Param``): ranges in
the descriptors, bad values refused with what is allowed, read-only unless the spec is dynamic."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node

from vs6577_common.params import Param, ParameterError


def declare(node: Node, params: Sequence[Param], on_change: Callable[[str, Any], None] | None = None) -> dict[str, Any]:
    """Declare parameters with descriptors and ranges; refuse bad values with the allowed range.

    Values come from the defaults, a --params-file or -p overrides. At run time,
    set_parameters on a read-only parameter is refused by rclpy ("read-only"); on a
    dynamic one it is checked the same way, and once accepted the returned dict holds the
    new value (nodes read it at each use) and ``on_change(name, value)`` is called.
    """
    by_name = {p.name: p for p in params}
    values: dict[str, Any] = {}
    for p in params:
        try:
            value = node.declare_parameter(p.name, p.default, _descriptor(p)).value
        except Exception as exc:  # rclpy raises several types for a bad override
            raise ParameterError(f"parameter {p.name}: {exc}; allowed {p.allowed()}") from None
        value = p.coerce(value)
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
            value = spec.coerce(c.value)
            reason = spec.check(value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            accepted.append((spec.name, value))
        for name, value in accepted:
            values[name] = value
            if on_change is not None:
                on_change(name, value)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    return values


def _descriptor(p: Param) -> ParameterDescriptor:
    when = "settable at run time" if p.dynamic else "read-only: set it at start-up"
    desc = ParameterDescriptor(description=f"{p.description} (allowed: {p.allowed()}; {when})", read_only=not p.dynamic)
    if p.lo is not None and p.hi is not None:
        if isinstance(p.default, int) and not isinstance(p.default, bool):
            desc.integer_range = [IntegerRange(from_value=int(p.lo), to_value=int(p.hi), step=0)]
        elif isinstance(p.default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(p.lo), to_value=float(p.hi), step=0.0)]
    return desc
