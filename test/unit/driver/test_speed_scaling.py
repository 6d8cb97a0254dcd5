"""Speed scaling (vs6577_driver/speed_scaling.py, CommandPath): the same path in scaled time, a change
of factor reached within the acceleration limits, and the stop on cancel."""

from __future__ import annotations

import numpy as np
import pytest

from vs6577_driver.command_path import CommandPath
from vs6577_driver.joint_trajectory import NS, prepare
from vs6577_driver.speed_scaling import ScaledTime, scaling_error
from vs6577_driver.stopping import stopping
from vs6577_kinematics.model import JOINT_NAMES, VS6577

HOME = list(VS6577.home)
AMAX = np.array(VS6577.acceleration)
VMAX = np.array(VS6577.velocity)
DT = NS // 1000


def _fast_path() -> CommandPath:
    """A path whose J1 runs near its speed limit, with J2 beside it."""
    p = CommandPath(HOME, VS6577)
    far = [1.5, 0.3, *HOME[2:]]
    prep = prepare(list(JOINT_NAMES), [0.9, 1.8], [far, HOME], None, VS6577)
    assert p.install(prep, 0, 2, p.next_epoch())
    return p


def _run(p: CommandPath, until_ns: int, change=None) -> np.ndarray:
    out = []
    for t in range(0, until_ns, DT):
        if change and t in change:
            p.set_speed_scaling(change[t])
        out.append(p.set_point_at(t))
    return np.array(out)


def _accel(q: np.ndarray) -> np.ndarray:
    return np.abs(np.diff(q, 2, axis=0)) / (DT / NS) ** 2


def test_half_speed_is_the_same_path_in_twice_the_time():
    full = _run(_fast_path(), 2 * NS)
    p = _fast_path()
    p.set_speed_scaling(0.5)
    half = _run(p, 4 * NS)
    assert np.abs(half[::2][: len(full)] - full).max() < 1e-9


def test_changing_the_factor_mid_motion_never_leaves_the_acceleration_limits():
    # down to 0.2 and back up to 1 while J1 runs near its speed limit: an instant change would be
    # a velocity step of 0.8 x 1.5 rad/s in one cycle
    p = _fast_path()
    q = _run(p, 6 * NS, {300 * DT: 0.2, 900 * DT: 1.0})
    assert (_accel(q).max(axis=0) <= AMAX * (1 + 1e-6)).all(), _accel(q).max(axis=0) / AMAX
    v = np.abs(np.diff(q, axis=0)) / (DT / NS)
    assert (v.max(axis=0) <= VMAX * (1 + 1e-6)).all()
    assert np.abs(q[-1] - HOME).max() < 1e-12  # still the same path to its end
    assert p.time.factor == 1.0


def test_a_factor_reaches_its_target_and_only_in_range_is_allowed():
    s = ScaledTime()
    s.target = 0.5
    s.restart(0)
    for k in range(1, 1001):
        s.advance(k * DT, lambda: ([0.0] * 6, [0.0] * 6), AMAX)
    assert s.factor == 0.5  # no velocity: nothing limits the change but MAX_RATE
    assert scaling_error(0.01) == "" and scaling_error(1.0) == ""
    for bad in (0.0, 1.01, float("nan")):
        assert "speed_scaling must be in [0.01, 1]" in scaling_error(bad)


@pytest.mark.parametrize("factor", [1.0, 0.3])
def test_stop_decelerates_at_the_limits_and_holds(factor):
    p = _fast_path()
    p.set_speed_scaling(factor)
    at = round(0.4 / factor * NS) // DT * DT  # on the cycles' grid
    q = list(_run(p, at))
    assert p.stop(at)
    epoch = p.epoch
    for t in range(at, at + 3 * NS, DT):
        q.append(p.set_point_at(t))
    arr = np.array(q)
    assert (_accel(arr).max(axis=0) <= AMAX * (1 + 1e-6)).all()
    assert np.abs(arr[-1] - arr[-500]).max() == 0.0  # at rest, holding
    assert p.outcome(epoch) == "" and not p.progress().following  # the stop ran to its end


def test_stopping_ends_each_joint_at_rest_at_its_own_limit():
    q, v = [0.0, 0.0, 1.5, 0.0, 0.0, 0.0], [1.0, -0.5, 0.0, 0.2, 0.0, 0.0]
    plan = stopping(q, v, 0, VS6577)
    t_end = plan.end_ns
    assert plan.velocity(t_end) == [0.0] * 6
    expect = [x + vx * abs(vx) / (2 * a) for x, vx, a in zip(q, v, VS6577.acceleration)]
    assert plan.sample(t_end) == pytest.approx(expect, abs=1e-12)
    assert t_end == round(max(abs(x) / a for x, a in zip(v, VS6577.acceleration)) * NS)
