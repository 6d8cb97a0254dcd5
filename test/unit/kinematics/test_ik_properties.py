"""Property-based round trips (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

import vs6577_kinematics as kin

LO, HI = kin.VS6577.limits_array()

joints = st.tuples(
    *[st.floats(min_value=float(lo), max_value=float(hi), allow_nan=False) for lo, hi in zip(LO, HI)]
).map(np.array)


@settings(max_examples=400, deadline=None)
@given(joints)
# found by hypothesis on another machine: J4 exactly at its +190 deg limit, the wrist nearly singular
@example(np.array([0.0, 0.0, 0.0, 3.316125578789226, 1e-06, 0.0]))
# and here, under load: J6 within rounding of its +360 deg limit, the wrist nearly singular
@example(np.array([0.0, 0.0, 0.0, 3.3125, -6.103515625e-05, 6.283185307179585]))
def test_every_solution_round_trips_and_source_is_found(q):
    T = kin.forward(q)
    sols = kin.inverse(T)
    assert len(sols) >= 1
    for s in sols:
        Ts = kin.forward(s)
        assert np.abs(Ts[:3, 3] - T[:3, 3]).max() <= 1e-9
        assert float(kin.rotation_angle(Ts, T)) <= 1e-9
        assert kin.VS6577.within_limits(s)
    # the pose fixes the source up to the wrist's conditioning (eps / |sin q5|)
    tol = 1e-9 + 1e-13 / max(abs(math.sin(q[4])), 1e-300)
    if abs(math.sin(q[4])) > 1e-12:
        assert np.abs(sols - q).max(axis=1).min() <= tol


@settings(max_examples=300, deadline=None)
@given(joints, st.lists(st.floats(-0.01, 0.01), min_size=6, max_size=6))
def test_solve_nearest_follows_a_small_step(q, dq):
    # From q, a pose a small joint step away is solved back to that step.
    q2 = np.clip(q + np.array(dq), LO, HI)
    # near singular sets "nearest" may legitimately be another branch: hypothesis draws others
    assume(
        abs(math.sin(q2[4])) >= 0.05 and kin.singularity(q2).elbow >= 0.05 and kin.singularity(q2).shoulder_m >= 0.05
    )
    got = kin.solve_nearest(kin.forward(q2), q)
    np.testing.assert_allclose(got, q2, atol=1e-8)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-math.pi, math.pi),
    st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3),
    st.floats(-math.pi, math.pi),
)
def test_rpy_and_quaternion_round_trip(r, p, y):
    R = kin.rpy_to_matrix((r, p, y))
    np.testing.assert_allclose(kin.rpy_to_matrix(kin.matrix_to_rpy(R)), R, atol=1e-12)
    qt = kin.matrix_to_quaternion(R)
    assert abs(np.linalg.norm(qt) - 1) < 1e-12 and qt[3] >= 0
    np.testing.assert_allclose(kin.quaternion_to_matrix(qt), R, atol=1e-12)
    # the vectorised form gives the scalar one's matrix, and takes an unnormalised quaternion
    batch = kin.quaternions_to_matrices(np.array([qt, 3.0 * qt]))
    np.testing.assert_allclose(batch[0], kin.quaternion_to_matrix(qt), rtol=0, atol=1e-15)
    np.testing.assert_allclose(batch[1], R, atol=1e-12)


def test_a_joint_within_rounding_of_its_limit_is_kept_on_the_limit():
    # near q5 = 0 the closed form gives q4 to ~eps / |sin q5| only: at a J4 limit the recovered
    # value lands just outside; it must be kept, clamped onto the limit (q6 takes the difference)
    for q5 in (1e-7, 1e-6, 1.0000001e-6, 3e-6, 1e-5, 1e-4, 1e-3):
        for q4 in (float(HI[3]), float(LO[3])):
            q = np.array([0.2, -0.3, 1.2, q4, q5, 0.4])
            sols = kin.inverse(kin.forward(q))
            tol = 1e-9 + 1e-13 / abs(math.sin(q5))
            assert len(sols) and np.abs(sols - q).max(axis=1).min() <= tol, (q4, q5)
            assert all(kin.VS6577.within_limits(s, tol=0.0) for s in sols)
