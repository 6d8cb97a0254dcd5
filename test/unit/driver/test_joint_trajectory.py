"""Joint trajectories: checked whole before anything moves, sampled through their waypoints."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vs6577_kinematics as kin
from vs6577_driver.joint_trajectory import NS, TrajectoryError, join, plan, prepare

NAMES = [f"joint_{i}" for i in range(1, 7)]
HOME = [0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0]
W1 = [0.3, 0.1, 1.4, 0.2, 0.3, 0.1]
W2 = [0.5, -0.1, 1.6, 0.0, 0.5, -0.2]


def _plan(points, names=NAMES, start=HOME, v=None):
    return plan(names, points, start, 5 * NS, kin.VS6577, start_v=v)


def test_passes_each_waypoint_at_its_time_from_the_start_set_point():
    p = _plan([(1.0, W1, []), (2.5, W2, [])])
    assert p.sample(5 * NS) == pytest.approx(HOME)  # starts where the arm is
    assert p.sample(6 * NS) == pytest.approx(W1, abs=1e-12)
    assert p.sample(round(7.5 * NS)) == pytest.approx(W2, abs=1e-12)
    assert p.sample(100 * NS) == pytest.approx(W2)  # and holds the last point
    # positions only: a monotone cubic, so between two waypoints each joint stays between them
    for t in np.linspace(6.0, 7.5, 31):
        mid = p.sample(round(t * NS))
        assert all(min(a, b) - 1e-12 <= m <= max(a, b) + 1e-12 for m, a, b in zip(mid, W1, W2))
    assert p.velocity(round(7.5 * NS)) == [0.0] * 6  # at rest at the end
    assert p.end_ns == round(7.5 * NS)


def test_joints_in_any_order():
    order = [5, 4, 3, 2, 1, 0]
    p = _plan([(1.0, [W1[i] for i in order], [])], names=[NAMES[i] for i in order])
    assert p.sample(6 * NS) == pytest.approx(W1, abs=1e-12)


def test_with_velocities_cubic_segments_meet_positions_and_velocities():
    v1 = [0.1, -0.05, 0.0, 0.2, 0.0, 0.1]
    p = _plan([(1.0, W1, v1), (2.0, W2, [0.0] * 6)])
    assert p.sample(6 * NS) == pytest.approx(W1, abs=1e-12)
    h = 1e-6
    a, b = np.array(p.sample(6 * NS - round(h * NS))), np.array(p.sample(6 * NS + round(h * NS)))
    np.testing.assert_allclose((b - a) / (2 * h), v1, atol=1e-5)  # the waypoint's velocity, from both sides


@pytest.mark.parametrize(
    ("points", "names", "fragment"),
    [
        ([(1.0, W1, [])], [*NAMES[:5], "elbow"], "joint_names must be"),
        ([], NAMES, "no points"),
        ([(1.0, W1[:5], [])], NAMES, "needs 6 positions"),
        ([(1.0, [math.nan, *W1[1:]], [])], NAMES, "NaN"),
        ([(1.0, W1, []), (2.0, [3.2, *W2[1:]], [])], NAMES, "point 1 (t = 2 s): joint_1 = 3.2 rad outside"),
        ([(1.0, W1, []), (1.0, W2, [])], NAMES, "times must increase"),
        ([(0.0, W1, [])], NAMES, "times must increase"),
        # from rest to rest over 0.05 s: the cubic's peak speed is 1.5 x the mean 6 rad/s
        ([(0.05, W1, [])], NAMES, "from the start set-point to point 0: joint_1 would move at 9.000 rad/s"),
        ([(2.0, HOME, [50.0, 0, 0, 0, 0, 0])], NAMES, "joint_1 velocity 50 rad/s beyond its limit 5.725"),
        ([(2.0, HOME, [1.7e308] * 6)], NAMES, "joint_1 velocity 1.7e+308 rad/s beyond its limit"),
        ([(1.0, W1, [0.1] * 6)], NAMES, "the last point must be at rest"),
        (
            [(1.0, W1, [0.1] * 6), (2.0, W2, [])],
            NAMES,
            "point 1: 0 velocities (point 0 has 6); every point needs 6 velocities or every point none",
        ),
        (
            [(1.0, W1, []), (1.1, W2, [])],
            NAMES,
            "between point 0 and point 1: joint_1 would accelerate at 106.931 rad/s^2",
        ),
        ([(1.0, W1, []), (math.inf, W2, [])], NAMES, "point 1 (t = inf s): NaN or Inf"),
    ],
)
def test_refused_whole_with_the_reason(points, names, fragment):
    with pytest.raises(TrajectoryError) as err:
        _plan(points, names=names)
    assert fragment in str(err.value), str(err.value)


def test_a_first_point_at_the_start_position_may_have_time_zero():
    p = _plan([(0.0, HOME, []), (1.0, W1, [])])
    assert p.times == [0.0, 1.0]


def test_the_cubic_between_knots_is_checked_not_only_the_knots():
    # both knots at 2.9 rad, inside J1's 2.967 rad limit; leaving the first at +1 rad/s the cubic
    # bulges to 2.9 + 4/27 = 3.048 rad between them
    near = [2.9, *HOME[1:]]
    with pytest.raises(TrajectoryError, match=r"between point 0 and point 1: joint_1 would leave its joint limits"):
        _plan([(1.0, near, [1.0, 0, 0, 0, 0, 0]), (2.0, near, [0.0] * 6)], start=near)
    with pytest.raises(TrajectoryError, match="between point 0 and point 1: joint_1 would leave its joint limits"):
        _plan([(0.0, near, [1.0, 0, 0, 0, 0, 0]), (1.0, near, [0.0] * 6)], start=near, v=[1.0, 0, 0, 0, 0, 0])


def test_too_many_points_are_refused_with_the_number():
    t = np.arange(1, 101) * 0.1
    with pytest.raises(TrajectoryError, match="has 100 points; at most 50 are followed"):
        prepare(NAMES, t, [HOME] * 100, None, kin.VS6577, max_points=50)


def test_sampling_in_any_order_gives_the_same_set_points():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.2, 0.4, 200))
    q = np.array(HOME) + 0.05 * np.sin(t[:, None] * np.arange(1, 7) * 0.5)
    p = join(prepare(NAMES, t, q.tolist(), None, kin.VS6577), HOME, [0.0] * 6, 0, kin.VS6577)
    ts = rng.integers(0, int(t[-1] * NS), 400)
    forward = {int(x): p.sample(int(x)) for x in np.sort(ts)}
    backward = {int(x): p.sample(int(x)) for x in ts}
    assert forward == backward
    for k in (10, 57, 199):  # and every waypoint at its time
        assert p.sample(round(t[k] * NS)) == pytest.approx(q[k], abs=1e-9)


def test_a_trajectory_joined_to_a_moving_arm_starts_at_its_velocity():
    first = _plan([(1.0, W1, []), (2.0, W2, [])])
    now = 5 * NS + round(0.6 * NS)
    here, v = first.sample(now), first.velocity(now)
    assert max(abs(x) for x in v) > 0.05
    second = plan(NAMES, [(1.5, HOME, [])], here, now, kin.VS6577, start_v=v)
    h = 1e-6
    a, b = np.array(second.sample(now)), np.array(second.sample(now + round(h * NS)))
    np.testing.assert_allclose((b - a) / h, v, atol=1e-4)  # no jump in speed at the hand-over
