"""Analytic IK: round trips, completeness, singular and boundary cases."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

import vs6577_kinematics as kin
from vs6577_kinematics.ik_geometry import geometry

HOME = np.array([0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0])
TWO_PI = 2 * math.pi


def _angdiff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(np.mod(a - b + math.pi, TWO_PI) - math.pi)


def _pose_error(Ta: np.ndarray, Tb: np.ndarray) -> tuple[float, float]:
    pos = float(np.abs(Ta[..., :3, 3] - Tb[..., :3, 3]).max())
    rot = float(np.max(kin.rotation_angle(Ta, Tb)))
    return pos, rot


def test_batch_round_trip_and_completeness_100k(rng):
    lo, hi = kin.VS6577.limits_array()
    Q = rng.uniform(lo, hi, (100_000, 6))
    T = kin.forward_batch(Q)
    S = kin.inverse_batch(T)
    assert S.shape == (100_000, 8, 6)
    valid = ~np.isnan(S[..., 0])
    assert np.all(np.isnan(S[~valid]))  # a branch is either all-NaN or fully valid
    # Every valid solution is within limits and reproduces the pose.
    Sv = S[valid]
    assert np.all(Sv >= lo - 1e-12) and np.all(Sv <= hi + 1e-12)
    Tr = kin.forward_batch(Sv)
    Tt = np.broadcast_to(T[:, None], (100_000, 8, 4, 4))[valid]
    pos, rot = _pose_error(Tr, Tt)
    assert pos <= 1e-9 and rot <= 1e-9, (pos, rot)
    # The source configuration is always among the solutions. Joint-space
    # recovery is only as good as the wrist's conditioning: near q5 = 0 the
    # pose pins q4 to about eps / |sin q5|, so the tolerance scales with that.
    d = np.where(valid, _angdiff(S, Q[:, None, :]).max(axis=2), np.inf).min(axis=1)
    tol = 1e-9 + 1e-13 / np.abs(np.sin(Q[:, 4]))
    worst = int(np.argmax(d - tol))
    assert np.all(d <= tol), (Q[worst], d[worst])


def test_scalar_inverse_matches_batch(rng):
    lo, hi = kin.VS6577.limits_array()
    Q = rng.uniform(lo, hi, (300, 6))
    T = kin.forward_batch(Q)
    S = kin.inverse_batch(T)
    for i in range(len(Q)):
        sols = kin.inverse(T[i])
        # every batch branch appears in the scalar list (which also has the 2 pi copies)
        for b in S[i][~np.isnan(S[i, :, 0])]:
            assert np.abs(sols - b).max(axis=1).min() < 1e-9
        for s in sols:
            pos, rot = _pose_error(kin.forward(s), T[i])
            assert pos <= 1e-9 and rot <= 1e-9
            assert kin.VS6577.within_limits(s)
        assert np.abs(sols - Q[i]).max(axis=1).min() < 1e-8


def test_inverse_returns_2pi_copies_of_j4_and_j6():
    q = np.array([0.2, 0.1, 1.2, 0.5, 0.7, 0.4])
    sols = kin.inverse(kin.forward(q))
    same_arm = sols[np.abs(sols[:, :3] - q[:3]).max(axis=1) < 1e-9]
    j6 = sorted({round(s[5], 9) for s in same_arm if abs(s[3] - q[3]) < 1e-9 and abs(s[4] - q[4]) < 1e-9})
    # J6 spans +-360 deg: 0.4, 0.4 - 2 pi (and 0.4 + 2 pi is above 2 pi, out)
    assert j6 == sorted([round(0.4, 9), round(0.4 - TWO_PI, 9)])
    # J4 spans +-190 deg: the flipped wrist's q4 = 0.5 - pi has a copy + 2 pi = 3.64 rad < 3.316? no -> only one
    flipped = same_arm[np.abs(same_arm[:, 4] + q[4]) < 1e-9]
    assert set(np.round(flipped[:, 3], 9)) == {round(0.5 - math.pi, 9)}
    # a q4 near the limit does have two copies
    q2 = np.array([0.2, 0.1, 1.2, math.radians(175), 0.7, 0.4])
    sols2 = kin.inverse(kin.forward(q2))
    q4s = {
        round(s[3], 6) for s in sols2 if abs(s[4] - 0.7) < 1e-9 and abs(s[0] - 0.2) < 1e-9 and abs(s[1] - 0.1) < 1e-9
    }
    assert q4s == {round(math.radians(175), 6), round(math.radians(175) - TWO_PI, 6)}


def test_home_wrist_singularity_gives_home_back():
    T = kin.forward(HOME)
    assert np.array_equal(kin.solve_nearest(T), HOME) or np.abs(kin.solve_nearest(T) - HOME).max() < 1e-15
    sols = kin.inverse(T)
    assert np.abs(sols - HOME).max(axis=1).min() < 1e-15
    for s in sols:
        pos, rot = _pose_error(kin.forward(s), T)
        assert pos <= 1e-12 and rot <= 1e-12
    # batch, too: the non-flipped front/up branch is exactly home
    assert np.abs(kin.inverse_batch(T)[0, 0] - HOME).max() < 1e-15


def test_exact_wrist_singularity_keeps_q4_from_the_previous_configuration():
    q = np.array([0.3, -0.2, 1.7, 0.8, 0.0, -0.5])  # q5 = 0 exactly: only q4 + q6 = 0.3 matters
    T = kin.forward(q)
    prev = np.array([0.3, -0.2, 1.7, 0.8, 0.0, -0.5])
    np.testing.assert_allclose(kin.solve_nearest(T, prev), q, atol=1e-12)
    # from a previous with a different split, the change of q4 + q6 is shared evenly
    prev2 = np.array([0.3, -0.2, 1.7, 0.7, 0.001, -0.3])  # sum 0.4, target sum 0.3: change -0.1
    got = kin.solve_nearest(T, prev2)
    np.testing.assert_allclose(got[3], 0.7 - 0.05, atol=1e-12)
    np.testing.assert_allclose(got[5], -0.3 - 0.05, atol=1e-12)
    pos, rot = _pose_error(kin.forward(got), T)
    assert pos < 1e-12 and rot < 1e-12
    # the batch solver with a hint does the same split
    b = kin.inverse_batch(T, hint=prev2)[0, 0]
    np.testing.assert_allclose(b[[3, 5]], got[[3, 5]], atol=1e-12)


def _shoulder_singular_config() -> np.ndarray:
    """A configuration with the wrist centre exactly on the J1 axis (rho = 0)."""
    g = geometry(kin.VS6577)
    m = kin.VS6577
    q3 = math.radians(150.0)
    t3 = q3 - math.pi / 2
    # rho(t2) = a1 + a2 c2 + L cos(t2 + t3 + phi) = 0  ->  A cos t2 - B sin t2 = -a1
    A = m.a2 + g.L * math.cos(t3 + g.phi)
    B = g.L * math.sin(t3 + g.phi)
    R = math.hypot(A, B)
    t2 = math.acos(-m.a1 / R) - math.atan2(B, A)
    q2 = math.remainder(t2 + math.pi / 2, TWO_PI)
    return np.array([0.4, q2, q3, 0.3, 0.6, -0.2])


def test_shoulder_singularity_wrist_centre_on_j1_axis():
    q = _shoulder_singular_config()
    assert kin.VS6577.within_limits(q)
    wc = kin.wrist_centre(q)
    assert math.hypot(wc[0], wc[1]) < 1e-12
    assert kin.singularity(q).shoulder_m < 1e-12
    T = kin.forward(q)
    sols = kin.inverse(T)
    assert len(sols) > 0
    for s in sols:
        pos, rot = _pose_error(kin.forward(s), T)
        assert pos <= 1e-9 and rot <= 1e-9
    # J1 is free there: the path's own J1 is kept, so nothing is lost
    np.testing.assert_allclose(kin.solve_nearest(T, q), q, atol=1e-9)
    S = kin.inverse_batch(T, hint=q)[0]
    assert np.nanmin(_angdiff(S, q).max(axis=1)) < 1e-9


def test_reach_boundary_stretched_elbow():
    g = geometry(kin.VS6577)
    q3 = math.pi / 2 - g.phi  # theta3 + phi = 0: forearm in line with the upper arm
    q = np.array([0.1, 0.3, q3, 0.2, 0.5, 0.1])
    assert kin.singularity(q).elbow < 1e-15
    T = kin.forward(q)
    sols = kin.inverse(T)
    assert np.abs(sols - q).max(axis=1).min() < 1e-6  # sqrt-conditioned at the boundary
    for s in sols:
        pos, rot = _pose_error(kin.forward(s), T)
        assert pos <= 1e-9 and rot <= 1e-9
    # 0.1 mm further out along the stretched arm is out of reach: no solution at all
    T_out = T.copy()
    wc = kin.wrist_centre(q)
    shoulder = np.array([m := kin.VS6577.a1 * math.cos(0.1), kin.VS6577.a1 * math.sin(0.1), kin.VS6577.d1])
    del m
    direction = (wc - shoulder) / np.linalg.norm(wc - shoulder)
    T_out[:3, 3] += 1e-4 * direction
    assert len(kin.inverse(T_out)) == 0
    assert all(b is None for b in kin.branches(T_out)[:4])  # front shoulder cannot reach it
    assert np.all(np.isnan(kin.inverse_batch(T_out)[0, :4]))


def test_reach_boundary_folded_elbow_branches():
    # Folded (theta3 + phi = pi) is outside J3's limits on the VS-6577, but the
    # closed form must still produce it as a branch, exactly.
    g = geometry(kin.VS6577)
    q = np.array([0.0, 0.2, math.pi / 2 + math.pi - g.phi, 0.1, 0.4, 0.0])
    T = kin.forward(q)
    found = [b for b in kin.branches(T) if b is not None]
    assert found
    best = min(found, key=lambda b: _angdiff(np.array(b), q).max())
    assert _angdiff(np.array(best), q).max() < 1e-6
    for b in found:
        pos, rot = _pose_error(kin.forward(list(b)), T)
        assert pos <= 1e-9 and rot <= 1e-9
    # the folded configuration itself is outside J3's limits, so inverse() must not return it
    assert not kin.VS6577.within_limits(q)
    assert all(_angdiff(s, q).max() > 1e-3 for s in kin.inverse(T))


@pytest.mark.parametrize("xyz", [(2.0, 0.0, 0.5), (0.0, 0.0, 2.0), (0.0, 0.0, -1.5)])
def test_unreachable_poses_give_no_solution(xyz):
    T = kin.pose_matrix(xyz)
    assert kin.inverse(T).shape == (0, 6)
    assert all(b is None for b in kin.branches(T))
    assert np.all(np.isnan(kin.inverse_batch(T)))
    with pytest.raises(kin.NoSolutionError, match="out of reach"):
        kin.solve_nearest(T)


def test_reachable_only_outside_limits_says_which_joint():
    # Every branch of this pose needs J2 or J3 past its limits (found by a random search):
    # the closed form still finds the branches, inverse() keeps none, and the error names them.
    q = np.array([1.23, -1.3, -3.13, 2.97, -1.27, -1.17])
    T = kin.forward(q)
    assert any(b is not None for b in kin.branches(T))
    assert kin.inverse(T).shape == (0, 6)
    with pytest.raises(kin.NoSolutionError, match=r"only outside the joint limits: joint [23] = "):
        kin.solve_nearest(T)


def test_solve_nearest_prefers_elbow_up_front_without_previous():
    T = kin.pose_matrix((0.35, 0.0, 0.60), rpy=(0.0, math.pi, 0.0))
    q = kin.solve_nearest(T)
    np.testing.assert_allclose(np.degrees(q), [0.0, -22.121, 118.441, 0.0, 83.680, 0.0], atol=1e-3)
    # and it is the only in-limit arm/elbow branch there, as DESIGN says
    arms = {tuple(np.round(s[:3], 9)) for s in kin.inverse(T)}
    assert arms == {tuple(np.round(q[:3], 9))}


def test_solve_nearest_unwraps_j6():
    q = np.array([0.1, 0.2, 1.4, 0.3, 0.6, -3.0])
    T = kin.forward(q)
    prev = q.copy()
    prev[5] = -3.0 + TWO_PI + 0.01  # the arm had wound J6 once already (limit is +-360 deg)
    got = kin.solve_nearest(T, prev)
    np.testing.assert_allclose(got[5], -3.0 + TWO_PI, atol=1e-12)
    np.testing.assert_allclose(kin.solve_nearest(T, q), q, atol=1e-12)
    # a copy outside the limits is never chosen, however near
    prev[5] = -3.0 - TWO_PI
    assert kin.VS6577.within_limits(kin.solve_nearest(T, prev))


@pytest.mark.parametrize(
    "T, fragment",
    [
        (np.full((4, 4), np.nan), "NaN"),
        (np.array([[1, 0, 0, np.nan], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]), "NaN"),  # position only
        (np.array([[1, 0, 0, 0.3], [0, 1, 0, -np.inf], [0, 0, 1, 0], [0, 0, 0, 1.0]]), "NaN or Inf"),
        (np.array([[1, 0, 0, 0.3], [0, 1, np.inf, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]), "NaN or Inf"),
        (np.array([[1, 0, 0, 0.3], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, np.nan, 1.0]]), "NaN"),  # last row
        (np.eye(3), "4x4"),
        (np.diag([1.0, 1.0, 1.1, 1.0]), "orthonormal"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "determinant"),
        (np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1.0]]), "last row"),
    ],
)
def test_ik_refuses_bad_poses(T, fragment):
    for fn in (kin.inverse, kin.solve_nearest, kin.inverse_batch):
        with pytest.raises(kin.PoseError, match=fragment):
            fn(T)


def test_a_huge_but_finite_position_is_a_pose_out_of_reach():
    T = np.eye(4)
    T[:3, 3] = 1e308  # sums to Inf: the fast check hands it to the exact one, which accepts it
    assert kin.inverse(T).shape == (0, 6)


def test_batch_error_names_the_bad_pose():
    T = np.broadcast_to(kin.forward(HOME), (10, 4, 4)).copy()
    T[7, 0, 0] = 2.0
    with pytest.raises(kin.PoseError, match=r"T\[7\]"):
        kin.inverse_batch(T)


def test_solve_nearest_refuses_bad_previous():
    T = kin.forward(HOME)
    with pytest.raises(kin.PoseError, match="q_prev"):
        kin.solve_nearest(T, [0.0, float("nan"), 0, 0, 0, 0])
    with pytest.raises(kin.PoseError, match="q_prev"):
        kin.solve_nearest(T, [0.0, 0.0])


def test_jacobian_matches_finite_differences(rng):
    lo, hi = kin.VS6577.limits_array()
    for q in rng.uniform(lo * 0.8, hi * 0.8, (20, 6)):
        J = kin.jacobian(q)
        h = 1e-7
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            Tp, Tm = kin.forward(q + dq), kin.forward(q - dq)
            v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ kin.forward(q)[:3, :3].T
            w = np.array([dR[2, 1], dR[0, 2], dR[1, 0]])
            np.testing.assert_allclose(J[:3, j], v, atol=1e-6)
            np.testing.assert_allclose(J[3:, j], w, atol=1e-6)


def test_singularity_measures():
    assert kin.manipulability(HOME) < 1e-12  # q5 = 0: the home pose is wrist-singular
    assert "wrist" in kin.singularity(HOME).nearest()
    q = np.radians([0.0, -22.12, 118.44, 0.0, 83.68, 0.0])
    s = kin.singularity(q)
    assert s.nearest() == [] and s.manipulability > 1e-3
    assert "shoulder" in kin.singularity(_shoulder_singular_config()).nearest()


def _every_copy_brute_force(T: np.ndarray, model: kin.RobotModel) -> np.ndarray:
    """inverse()'s contract by enumeration: every 2 pi copy k in -3..3 of every branch inside the limits
    (within 1e-12, clamped), repeated configurations once; no pruning, no fast path."""
    rows = []
    for b in kin.branches(T, model):
        if b is None:
            continue
        per_joint = []
        for v, lo, hi in zip(b, model.lower, model.upper):
            c = [min(max(v + k * TWO_PI, lo), hi) for k in range(-3, 4) if lo - 1e-12 <= v + k * TWO_PI <= hi + 1e-12]
            per_joint.append(c)
        for combo in itertools.product(*per_joint):
            if not any(np.abs(np.array(combo) - r).max() < 1e-9 for r in rows):
                rows.append(np.array(combo))
    return np.array(rows).reshape(-1, 6)


@pytest.mark.parametrize("wide_j1", [False, True], ids=["vs6577_limits", "j1_beyond_a_turn"])
def test_inverse_equals_the_brute_force_enumeration(rng, wide_j1):
    # The VS-6577's limits take inverse's pruned fast path; J1 at +-200 deg takes the general one.
    model = kin.VS6577
    if wide_j1:
        model = dataclasses.replace(
            model, lower=(math.radians(-200), *model.lower[1:]), upper=(math.radians(200), *model.upper[1:])
        )
    lo, hi = model.limits_array()
    Q = rng.uniform(lo, hi, (400, 6))
    Q[:40, 4] = rng.uniform(0.2, 1.0, 40)  # away from q5 = 0, where inverse adds limit-split copies
    Q[:20, 1] = hi[1]  # exactly at limits: the tolerance band must keep them
    Q[20:40, 2] = lo[2]
    for q in Q:
        if abs(math.sin(q[4])) < 0.11:
            continue
        T = kin.forward(q)
        got, want = kin.inverse(T, model), _every_copy_brute_force(T, model)
        assert len(got) == len(want), (q, got, want)
        for w in want:
            assert np.abs(got - w).max(axis=1).min() < 1e-12
        assert np.abs(got - q).max(axis=1).min() < 1e-8


def test_wrist_joints_at_their_limits_near_the_wrist_singularity_are_found():
    # near q5 = 0 q4 and q6 are each recovered only to ~eps / |sin q5|: at a J4 or J6 limit the
    # copy lands just outside it and must be kept, on the limit (hypothesis found both cases)
    lo, hi = kin.VS6577.limits_array()
    found = 0
    for q4 in (lo[3], hi[3], lo[3] + 1e-15, hi[3] - 1e-15, 0.3):
        for q6 in (lo[5], hi[5], lo[5] + 2e-15, hi[5] - 2e-15, -0.2):
            for q5 in (1e-6, -6.103515625e-05, 3e-4):
                q = np.array([0.1, 0.0, 0.2, q4, q5, q6])
                sols = kin.inverse(kin.forward(q))
                tol = 1e-9 + 1e-13 / abs(math.sin(q5))
                assert np.abs(sols - q).max(axis=1).min() <= tol, q
                assert all(kin.VS6577.within_limits(s) for s in sols)
                found += 1
    assert found == 75
