"""FollowJointTrajectory semantics (vs6577_driver/goal.py): tolerances as joint_trajectory_controller
resolves them, joint names, and when a running goal succeeds or aborts."""

from __future__ import annotations

import pytest

from vs6577_driver import goal
from vs6577_driver.goal import GoalError, Monitor, Tolerance, defaults, resolve, violation

BASE = defaults([0.1] * 6, [0.01] * 6, 0.02, 1.5)
HOME = [0.0, 0.0, 1.5708, 0.0, 0.0, 0.0]


def test_a_goal_tolerance_overrides_zero_keeps_and_minus_one_erases_the_default():
    tol = resolve(BASE, [("joint_2", 0.3, 0.0, 0.0), ("joint_3", -1.0, 0.5, 0.0)], [("joint_6", 0.0, -1.0, 0.0)], 0.0)
    assert tol.path[1] == Tolerance(0.3, 0.0, 0.0)
    assert tol.path[2] == Tolerance(0.0, 0.5, 0.0)  # position check removed, velocity added
    assert tol.path[0] == BASE.path[0]  # joints not named keep the default
    assert tol.goal[5] == Tolerance(0.01, 0.0, 0.0)  # the stopped-velocity default erased
    assert tol.goal_time_s == 1.5  # 0: the default goal time (ros2_controllers #1192)
    assert resolve(BASE, [], [], 4.0).goal_time_s == 4.0  # given: the goal's own (#716)
    assert resolve(BASE, [], [], -1.0).goal_time_s == 0.0


@pytest.mark.parametrize(
    "path, goal_tol, gt, code, words",
    [
        ([("joint_9", 0.1, 0, 0)], [], 0.0, goal.INVALID_JOINTS, "joint_9"),
        ([("joint_1", -0.5, 0, 0)], [], 0.0, goal.INVALID_GOAL, "path_tolerance of joint_1 position is -0.5"),
        ([], [("joint_4", 0, 0, float("nan"))], 0.0, goal.INVALID_GOAL, "acceleration is nan"),
        ([], [], -3.0, goal.INVALID_GOAL, "goal_time_tolerance is -3.0"),
    ],
)
def test_an_illegal_tolerance_makes_the_goal_invalid_with_the_reason(path, goal_tol, gt, code, words):
    with pytest.raises(GoalError) as e:
        resolve(BASE, path, goal_tol, gt)
    assert e.value.code == code and words in str(e.value)


@pytest.mark.parametrize(
    "names, words",
    [
        (["joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_7"], "unknown joint(s) ['joint_7']"),
        (["joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_5"], "a joint twice"),
        (["joint_1", "joint_2", "joint_3"], "lacks ['joint_4', 'joint_5', 'joint_6']"),
    ],
)
def test_joint_names_must_be_the_six_each_once(names, words):
    with pytest.raises(GoalError) as e:
        goal.check_joint_names(names)
    assert e.value.code == goal.INVALID_JOINTS and words in str(e.value)
    goal.check_joint_names(list(reversed(["joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6"])))


def test_violation_names_the_first_joint_outside_and_ignores_unchecked_tolerances():
    tol = [Tolerance(0.1, 0.2), Tolerance(), *[Tolerance(0.1)] * 4]
    assert violation(tol, HOME, HOME) == ""
    off = [0.05, 5.0, *HOME[2:]]  # joint_2 far off, but it is not checked
    assert violation(tol, HOME, off) == ""
    far = [0.15, 0.0, *HOME[2:]]
    assert violation(tol, HOME, far) == "joint_1 position error -0.15 rad beyond its tolerance 0.1 rad"
    assert "joint_1 velocity error +0.3" in violation(tol, HOME, HOME, [0.3] + [0.0] * 5, [0.0] * 6)


def test_a_goal_succeeds_once_inside_its_goal_tolerance_or_aborts_after_the_goal_time():
    m = Monitor(defaults([0.0] * 6, [0.01] * 6, 0.02, 0.5), HOME)
    still = [0.0] * 6
    assert m.moving(HOME, [0.5, *HOME[1:]], still, still) is None  # no path tolerance: unchecked
    assert m.settle(0, [0.02, *HOME[1:]], still) is None  # outside, still in time
    out = m.settle(400_000_000, [0.005, *HOME[1:]], [0.05] + [0.0] * 5)  # in position, still moving
    assert out is None
    out = m.settle(600_000_000, [0.02, *HOME[1:]], still)
    assert out is not None and out.code == goal.GOAL_TOLERANCE_VIOLATED and "0.600 s after the end" in out.message
    m2 = Monitor(BASE, HOME)
    assert m2.settle(0, [0.005, *HOME[1:]], [0.01] + [0.0] * 5).code == goal.SUCCESSFUL
    m3 = Monitor(defaults([0.1] * 6, [0.0] * 6, 0.0, 0.0), HOME)
    out = m3.moving(HOME, [0.2, *HOME[1:]], still, still)
    assert out is not None and out.code == goal.PATH_TOLERANCE_VIOLATED and "joint_1 position error" in out.message
    # goal_time 0: it waits as long as it takes
    assert Monitor(defaults([0.0] * 6, [0.01] * 6, 0.0, 0.0), HOME).settle(10**12, [1.0, *HOME[1:]], still) is None
