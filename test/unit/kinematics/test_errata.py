"""The paper's DH table and equations versus the corrected model (DESIGN section 2)."""

from __future__ import annotations

import itertools
import math

import numpy as np

import vs6577_kinematics as kin
from vs6577_kinematics.model import DHRow

D1, A1, A2, A3, D4, D6 = 0.335, 0.075, 0.365, 0.09, 0.405, 0.118
HOME_XYZ = np.array([0.598, 0.0, 0.790])
H = math.pi / 2


def _rows(alphas) -> list[DHRow]:
    return [
        DHRow(d=d, a=a, alpha=al, offset=0.0) for d, a, al in zip((D1, 0, 0, D4, 0, D6), (A1, A2, A3, 0, 0, 0), alphas)
    ]


TABLE1 = _rows((H, 0.0, -H, H, -H, 0.0))  # as printed: alpha1 = +pi/2, theta_i = q_i


def _upright_tcps(rows, offsets=(0.0,) * 6) -> list[np.ndarray]:
    """TCP of every upright posture: upper arm vertical up, J4 axis horizontal, wrist straight."""
    out = []
    quarter = [k * H for k in range(-2, 3)]
    for q2, q3, q4, q5 in itertools.product(quarter, quarter, quarter, quarter):
        q = np.array([0.0, q2, q3, q4, q5, 0.0]) - np.array(offsets)
        F = kin.dh_chain(q, rows)
        upper = F[2][:3, 3] - F[1][:3, 3]
        j4_axis = F[3][:3, 2]
        flange_axis = F[6][:3, 2]
        if (
            upper[2] > 0.3
            and abs(upper[0]) < 1e-12
            and abs(j4_axis[2]) < 1e-12
            and np.allclose(flange_axis, j4_axis, atol=1e-12)
        ):
            out.append(F[6][:3, 3])
    return out


def test_table1_upright_posture_never_reaches_the_papers_home():
    tcps = _upright_tcps(TABLE1)
    assert tcps, "the search must find upright postures"
    for p in tcps:
        assert np.linalg.norm(p - HOME_XYZ) > 0.1
    found = {tuple(np.round(p, 6)) for p in tcps}
    # the two places the printed table does put it (mirrored elbow offset)
    assert found == {(-0.448, 0.0, 0.79), (0.598, 0.0, 0.61)}


def test_corrected_model_upright_posture_is_the_home():
    # DESIGN's home q = (0, 0, 90 deg, 0, 0, 0) is the upright posture of the corrected model
    F = kin.dh_chain([0.0, 0.0, H, 0.0, 0.0, 0.0], kin.VS6577.dh)
    upper = F[2][:3, 3] - F[1][:3, 3]
    assert abs(upper[0]) < 1e-15 and upper[2] > 0.3
    assert abs(F[3][:3, 2][2]) < 1e-15
    np.testing.assert_allclose(F[6][:3, 3], HOME_XYZ, atol=1e-15)
    np.testing.assert_allclose(HOME_XYZ, (A1 + D4 + D6, 0.0, D1 + A2 + A3), atol=1e-15)


def test_eq2_first_matrix_drops_the_a1_terms():
    q1 = 0.7
    c1, s1 = math.cos(q1), math.sin(q1)
    paper_T01 = np.array([[c1, 0, s1, 0], [s1, 0, -c1, 0], [0, 1, 0, D1], [0, 0, 0, 1]])
    dh_T01 = kin.fk.dh_matrix(q1, D1, A1, H)  # eq. (1) with Table 1's row 1
    np.testing.assert_allclose(paper_T01[:3, :3], dh_T01[:3, :3], atol=1e-15)
    np.testing.assert_allclose(dh_T01[:2, 3], (A1 * c1, A1 * s1), atol=1e-15)
    # the printed matrix puts frame 1 on the J1 axis, a1 = 75 mm short of where eq. (1) puts it
    assert abs(np.linalg.norm(paper_T01[:3, 3] - dh_T01[:3, 3]) - A1) < 1e-15


def _eq8(q):
    c1, c2, c3, c4, c5, _ = (math.cos(x) for x in q)
    s1, s2, s3, s4, s5, _ = (math.sin(x) for x in q)
    px = (
        A1 * c1
        + D6 * (c5 * (c1 * c2 * s3 + c1 * c3 * s2) + s5 * (s1 * s4 - c4 * (c1 * c2 * c3 - c1 * s2 * s3)))
        + D4 * (c1 * c2 * s3 + c1 * c3 * s2)
        + A2 * c1 * c2
        - A3 * c1 * s2 * s3
        + A3 * c1 * c2 * c3
    )
    py = (
        A1 * s1
        + D6 * (c5 * (c2 * s1 * s3 + c3 * s1 * s2) - s5 * (c1 * s4 + c4 * (c2 * c3 * s1 - s1 * s2 * s3)))
        + D4 * (c2 * s1 * s3 + c3 * s1 * s2)
        + A2 * c2 * s1
        - A3 * s1 * s2 * s3
        + A3 * c2 * c3 * s1
    )
    pz = D1 - A2 * s2 + D4 * (c2 * c3 - s2 * s3) + D6 * (c5 * (c2 * c3 - s2 * s3) + c4 * s5 * (c2 * s3 + c3 * s2))
    pz += -A3 * c2 * s3 - A3 * c3 * s2
    return np.array([px, py, pz])


def test_eq8_matches_neither_table1_nor_the_arm(rng):
    eq8_alphas = _rows((-H, 0.0, H, H, -H, 0.0))
    worst_eq8 = worst_t1 = 0.0
    for q in rng.uniform(-3, 3, (200, 6)):
        p = _eq8(q)
        worst_eq8 = max(worst_eq8, np.abs(p - kin.dh_chain(q, eq8_alphas)[-1][:3, 3]).max())
        worst_t1 = max(worst_t1, np.abs(p - kin.dh_chain(q, TABLE1)[-1][:3, 3]).max())
    assert worst_eq8 < 1e-14  # eq. (8) is the chain with alpha = (-pi/2, 0, +pi/2, +pi/2, -pi/2, 0)
    assert worst_t1 > 0.1  # ... which is not Table 1
    # nor the real arm: eq. (8) at the Denso home does not give the home point
    assert np.linalg.norm(_eq8([0.0, 0.0, H, 0.0, 0.0, 0.0]) - HOME_XYZ) > 0.1


def _paper_wrist(q, T):
    """The paper's eq. (24) (theta4) and eq. (25) (theta6) from the true theta1..theta3 and the pose."""
    N, O, A = T[:3, 0], T[:3, 1], T[:3, 2]
    c1, s1 = math.cos(q[0]), math.sin(q[0])
    c23, s23 = math.cos(q[1] + q[2]), math.sin(q[1] + q[2])  # eqs. (26), (27)
    t4 = math.atan((A[0] * c1 - A[1] * s1) / (A[0] * c23 * s1 - A[1] * s23 + A[2] * c1 * c23))
    t6 = math.atan(-(O[2] * c23 + O[0] * c1 * s23 + O[1] * s1 * s23) / (N[2] * c23 + N[0] * c1 * s23 + N[1] * s1 * s23))
    return t4, t6


def test_eq24_for_theta4_is_wrong_eq25_for_theta6_is_right(rng):
    # on the paper's own eq. (8) chain, with theta1..theta3 given exactly: eq. (24) returns the
    # right theta4 even modulo pi in none of 300 random poses; eq. (25) gives theta6 in all 300
    eq8_chain = _rows((-H, 0.0, H, H, -H, 0.0))
    right4 = right6 = 0
    for q in rng.uniform(-3, 3, (300, 6)):
        t4, t6 = _paper_wrist(q, kin.dh_chain(q, eq8_chain)[-1])
        right4 += abs(math.remainder(t4 - q[3], math.pi)) < 1e-6
        right6 += abs(math.remainder(t6 - q[5], math.pi)) < 1e-6
    assert (right4, right6) == (0, 300)


def test_the_papers_initial_posture_is_outside_its_limits_and_not_home():
    # "theta2 = -90 deg, theta3 = -180 deg": J3 below its -119 deg limit, and eq. (8) puts the TCP
    # at (0.598, 0, 0.61), not at the home (0.598, 0, 0.79) the paper starts from
    q = [0.0, -H, -math.pi, 0.0, 0.0, 0.0]
    assert q[2] < kin.VS6577.lower[2]
    np.testing.assert_allclose(_eq8(q), (0.598, 0.0, 0.61), atol=1e-12)
    assert np.linalg.norm(_eq8(q) - HOME_XYZ) > 0.1
