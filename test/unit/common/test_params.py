"""Parameter specs (vs6577_common.params): loose values coerced, bad ones refused with what is allowed."""

from __future__ import annotations

import math

import pytest

from vs6577_common.params import Param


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


def test_a_list_parameter_set_at_run_time_as_an_array_is_checked_element_by_element():
    from array import array

    from vs6577_common.params import Param

    p = Param("tol", [0.0] * 6, "tolerances", 0.0, 10.0, dynamic=True)
    value = p.coerce(array("d", [0.05] * 6))  # as set_parameters delivers a double array
    assert value == [0.05] * 6 and p.check(value) is None
    assert p.check(p.coerce(array("d", [0.05, -1.0, 0, 0, 0, 0]))) == "tol takes numbers in [0, 10], got -1.0"
    assert "takes 6 numbers" in p.check([0.0] * 5)
