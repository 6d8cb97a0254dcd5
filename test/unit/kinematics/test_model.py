"""Robot model as data: the YAML file, another OPW arm, and refusal of bad models."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

import vs6577_kinematics as kin


def test_config_yaml_is_the_builtin_model(rng):
    m = kin.load_model(REPO / "config" / "vs6577_model.yaml")
    for a, b in zip(m.dh, kin.VS6577.dh):
        assert a.d == b.d and a.a == b.a
        assert abs(a.alpha - b.alpha) < 1e-15 and abs(a.offset - b.offset) < 1e-15
    np.testing.assert_allclose(m.lower, kin.VS6577.lower, atol=1e-15)
    np.testing.assert_allclose(m.upper, kin.VS6577.upper, atol=1e-15)
    np.testing.assert_allclose(m.home, kin.VS6577.home, atol=1e-15)
    Q = rng.uniform(*kin.VS6577.limits_array(), (100, 6))
    assert np.abs(kin.forward_batch(Q, m) - kin.forward_batch(Q)).max() < 1e-15


def test_another_opw_arm_from_yaml(tmp_path: Path, rng):
    # A bigger arm of the same family with a tool: FK vs DH product, IK round trip.
    (tmp_path / "arm.yaml").write_text(
        """
robot:
  name: bigger
  dh:
    - {d: 0.5, a: 0.15, alpha_deg: -90}
    - {d: 0.0, a: 0.6, alpha_deg: 0, offset_deg: -90}
    - {d: 0.0, a: 0.12, alpha_deg: -90, offset_deg: -90}
    - {d: 0.7, a: 0.0, alpha_deg: 90}
    - {d: 0.0, a: 0.0, alpha_deg: -90}
    - {d: 0.1, a: 0.0, alpha_deg: 0, offset_deg: 180}
  limits_deg: [[-180, 180], [-90, 120], [-100, 160], [-200, 200], [-125, 125], [-270, 270]]
  home_deg: [0, 0, 90, 0, 0, 0]
  tool: {xyz: [0.0, 0.0, 0.05], rpy_deg: [0, 0, 30]}
"""
    )
    m = kin.load_model(tmp_path / "arm.yaml")
    lo, hi = m.limits_array()
    Q = rng.uniform(lo, hi, (2000, 6))
    T = kin.forward_batch(Q, m)
    for i in range(0, 2000, 50):
        assert np.abs(T[i] - kin.forward_dh(Q[i], m)).max() < 1e-13
    S = kin.inverse_batch(T, m)
    v = ~np.isnan(S[..., 0])
    Tr = kin.forward_batch(S[v], m)
    assert np.abs(Tr - np.broadcast_to(T[:, None], (*S.shape[:2], 4, 4))[v]).max() < 1e-9
    d = np.where(v, np.abs(np.mod(S - Q[:, None] + math.pi, 2 * math.pi) - math.pi).max(axis=2), np.inf).min(axis=1)
    assert np.all(d <= 1e-9 + 1e-13 / np.abs(np.sin(Q[:, 4])))


def _vs_dict(**changes):
    base = {
        "dh": [
            {"d": 0.335, "a": 0.075, "alpha_deg": -90},
            {"d": 0.0, "a": 0.365, "alpha_deg": 0, "offset_deg": -90},
            {"d": 0.0, "a": 0.09, "alpha_deg": -90, "offset_deg": -90},
            {"d": 0.405, "a": 0.0, "alpha_deg": 90},
            {"d": 0.0, "a": 0.0, "alpha_deg": -90},
            {"d": 0.118, "a": 0.0, "alpha_deg": 0, "offset_deg": 180},
        ],
        "limits_deg": [[-170, 170], [-100, 135], [-119, 169], [-190, 190], [-120, 120], [-360, 360]],
        "home_deg": [0, 0, 90, 0, 0, 0],
    }
    base.update(changes)
    return base


def test_model_dict_round_trip():
    m = kin.model_from_dict(_vs_dict())
    q = [0.1, 0.2, 1.0, 0.3, 0.4, 0.5]
    assert np.abs(kin.forward(q, m) - kin.forward(q)).max() < 1e-15


@pytest.mark.parametrize(
    "change, fragment",
    [
        ({"dh": _vs_dict()["dh"][:5]}, "6 rows"),
        ({"limits_deg": [[-170, 170]] * 5}, "6"),
        ({"limits_deg": [[170, -170]] + [[-100, 100]] * 5}, "lower < upper"),
        ({"home_deg": [0, 0, 200, 0, 0, 0]}, "home"),
    ],
)
def test_bad_models_are_refused(change, fragment):
    with pytest.raises(kin.ModelError, match=fragment):
        kin.model_from_dict(_vs_dict(**change))


def test_non_opw_twist_is_refused():
    rows = _vs_dict()["dh"]
    rows[0] = {"d": 0.335, "a": 0.075, "alpha_deg": 90}  # the paper's Table 1 twist
    with pytest.raises(kin.ModelError, match="alpha"):
        kin.model_from_dict(_vs_dict(dh=rows))
    rows = _vs_dict()["dh"]
    rows[1] = {"d": 0.05, "a": 0.365, "alpha_deg": 0, "offset_deg": -90}  # shoulder offset: not OPW here
    with pytest.raises(kin.ModelError, match="d2 must be 0"):
        kin.model_from_dict(_vs_dict(dh=rows))


def test_pose_helpers():
    T = kin.pose_matrix((1, 2, 3), rpy=(0.1, 0.2, 0.3))
    np.testing.assert_allclose(kin.matrix_to_rpy(T), (0.1, 0.2, 0.3), atol=1e-15)
    Tq = kin.pose_matrix((1, 2, 3), quaternion=kin.matrix_to_quaternion(T))
    np.testing.assert_allclose(Tq, T, atol=1e-15)
    with pytest.raises(kin.PoseError, match="unit norm"):
        kin.quaternion_to_matrix((0, 0, 0, 2.0))
    with pytest.raises(kin.PoseError, match="position"):
        kin.pose_matrix((1, 2))
    # gimbal lock keeps the rotation
    R = kin.rpy_to_matrix((0.4, math.pi / 2, 0.1))
    np.testing.assert_allclose(kin.rpy_to_matrix(kin.matrix_to_rpy(R)), R, atol=1e-12)
    # quaternion of many rotations at once, all four formula cases
    Rs = np.stack(
        [kin.rpy_to_matrix(r) for r in [(0, 0, 0), (math.pi, 0, 0), (0, math.pi, 0), (0, 0, math.pi), (1, 2, 3)]]
    )
    for R1, q in zip(Rs, kin.matrix_to_quaternion(Rs)):
        np.testing.assert_allclose(kin.quaternion_to_matrix(q), R1, atol=1e-12)
