"""The experiment's reference trajectory (DESIGN section 3)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

import vs6577_kinematics as kin
from vs6577_eval import reference
from vs6577_eval.paths.laws import QUINTIC_PEAK_SPEED

HOME_T = kin.pose_matrix((0.598, 0.0, 0.790), rpy=(0.0, math.pi / 2, 0.0))
P1_T = kin.pose_matrix((0.35, 0.0, 0.60), rpy=(0.0, math.pi, 0.0))


@functools.cache
def generated(name: str) -> reference.Trajectory:
    return reference.generate(name)  # the paper's 441k samples once for the module


@pytest.fixture(scope="module", params=["short", "paper"])
def traj(request):
    return generated(request.param)


def test_sampling_and_phases(traj):
    prof = reference.profile(traj.name)
    dt = 1.0 / prof.rate_hz
    assert traj.rate_hz == prof.rate_hz == 1024.0
    assert traj.phases == reference.PHASES
    np.testing.assert_allclose(np.diff(traj.t), dt, rtol=0, atol=1e-9)
    assert abs(traj.t[-1] - prof.duration_s) <= dt
    assert list(np.unique(traj.phase)) == [0, 1, 2]
    assert np.all(np.diff(traj.phase) >= 0)  # phases in order, each once
    for i, name in enumerate(reference.PHASES):
        start, end = traj.windows[name]
        ts = traj.t[traj.phase == i]
        assert start <= ts[0] < start + dt and end - dt <= ts[-1] <= end


def test_paper_profile_timing():
    # the generated reference follows the paper's real-robot run: phases change at 22.465 s and
    # 391.331 s, the last sample is at 430.645 s, 1024 samples a second (440,981 in all)
    traj = generated("paper")
    assert len(traj) == 440_981
    assert traj.t[-1] == pytest.approx(430.645, abs=1 / 1024)
    names = np.array(reference.PHASES)[traj.phase]
    for boundary, before, after in ((22.465, "transition", "circle"), (391.331, "circle", "return")):
        assert set(names[(traj.t > boundary - 0.01) & (traj.t < boundary - 1 / 1024)]) == {before}
        assert set(names[(traj.t > boundary + 1 / 1024) & (traj.t < boundary + 0.01)]) == {after}
    # and the circle phase is the circle: radius 5 cm about (0.30, 0, 0.60) for its whole window
    circle = traj.positions[names == "circle"]
    np.testing.assert_allclose(np.linalg.norm(circle[:, :2] - (0.30, 0.0), axis=1), 0.05, atol=1e-12)
    np.testing.assert_allclose(circle[:, 2], 0.60, atol=1e-12)


def test_within_joint_limits(traj):
    lo, hi = kin.VS6577.limits_array()
    assert np.all(traj.q >= lo) and np.all(traj.q <= hi)


def test_start_end_and_circle_poses(traj):
    assert np.abs(traj.poses[0] - HOME_T).max() < 1e-12
    assert np.abs(traj.poses[-1] - HOME_T).max() < 1e-12
    i1 = int(np.argmax(traj.phase == 1))
    assert np.abs(traj.poses[i1] - P1_T).max() < 1e-12
    circle = traj.poses[traj.phase == 1]
    centre = np.array([0.30, 0.0, 0.60])
    r = np.linalg.norm(circle[:, :3, 3] - centre, axis=1)
    np.testing.assert_allclose(r, 0.05, atol=1e-12)
    np.testing.assert_allclose(circle[:, 2, 3], 0.60, atol=1e-12)
    assert np.abs(circle[:, :3, :3] - P1_T[:3, :3]).max() < 1e-12
    # one full turn: the angle covers [0, 2 pi)
    ang = np.unwrap(np.arctan2(circle[:, 1, 3], circle[:, 0, 3] - 0.30))
    assert ang[0] == pytest.approx(0.0, abs=1e-12) and 2 * math.pi - 1e-2 < ang[-1] < 2 * math.pi
    # the joint path realises the reference everywhere
    assert np.abs(kin.forward_batch(traj.q) - traj.poses).max() < 1e-9


def test_no_joint_jump_beyond_the_time_law(traj):
    prof = reference.profile(traj.name)
    dt = 1.0 / prof.rate_hz
    steps = np.abs(np.diff(traj.q, axis=0))
    i1 = int(np.argmax(traj.phase == 1))
    i2 = int(np.argmax(traj.phase == 2))
    # point-to-point phases: quintic peak speed 1.875 |dq| / T
    for a, b, T in ((0, i1, prof.transition_s), (i2, len(traj) - 1, prof.return_s)):
        span = np.abs(traj.q[b] - traj.q[a])
        bound = QUINTIC_PEAK_SPEED * span / T * dt * (1 + 1e-9) + 1e-12
        assert np.all(steps[a:b] <= bound)
    # circle: finite-difference joint velocity equals J^-1 times the Cartesian twist
    for i in np.linspace(i1 + 5, i2 - 5, 40).astype(int):
        v = (traj.poses[i + 1, :3, 3] - traj.poses[i - 1, :3, 3]) / (2 * dt)
        qd = np.linalg.solve(kin.jacobian(traj.q[i]), np.concatenate([v, np.zeros(3)]))
        np.testing.assert_allclose((traj.q[i + 1] - traj.q[i - 1]) / (2 * dt), qd, atol=1e-6 + 1e-3 * np.abs(qd).max())
    # and the largest step on the circle is as small as a smooth 5 cm circle allows
    assert steps[i1 : i2 - 1].max() < 1e-3


def test_step_reference_jumps_to_the_target():
    tr = reference.generate(reference.profile("short", step=True))
    trans = tr.phase == 0
    ret = tr.phase == 2
    assert np.abs(tr.poses[trans] - P1_T).max() < 1e-12
    assert np.abs(tr.poses[ret] - HOME_T).max() < 1e-12
    # position jump at t=0 is the paper's ~0.3 m
    assert np.linalg.norm(tr.poses[0, :3, 3] - HOME_T[:3, 3]) > 0.3


@pytest.mark.parametrize(
    "kw, fragment",
    [
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"circle_s": -1.0}, "circle_s"),
        ({"radius_m": float("nan")}, "radius_m"),
        ({"circle_law": "zigzag"}, "circle_law"),
    ],
)
def test_bad_profiles_are_refused(kw, fragment):
    with pytest.raises(reference.ProfileError, match=fragment):
        reference.profile("short", **kw)


def test_unknown_profile_lists_the_choices():
    with pytest.raises(reference.ProfileError, match="paper"):
        reference.profile("fast")
