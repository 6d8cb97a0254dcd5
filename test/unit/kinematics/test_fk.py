"""Forward kinematics against the independent reference and the DH product."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import DATA, SHARED_REFERENCE

import vs6577_kinematics as kin


def _ref_matrix(v: dict) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = v["rotation"]
    T[:3, 3] = v["position_m"]
    return T


def test_reference_copy_matches_shared():
    # The repo carries a copy of shared/reference so a bare clone can test;
    # where shared/ is present it must be the same data.
    if not SHARED_REFERENCE.exists():
        pytest.skip("shared/reference not beside this checkout")
    assert json.loads(SHARED_REFERENCE.read_text()) == json.loads((DATA / "fk_vectors.json").read_text())


def test_fk_matches_every_reference_vector(fk_vectors):
    assert len(fk_vectors) == 50
    for v in fk_vectors:
        T = kin.forward(v["q_rad"])
        assert np.abs(T - _ref_matrix(v)).max() <= 1e-12, v["q_rad"]


def test_fk_batch_matches_reference(fk_vectors):
    Q = np.array([v["q_rad"] for v in fk_vectors])
    T = kin.forward(Q)
    assert T.shape == (50, 4, 4)
    for i, v in enumerate(fk_vectors):
        assert np.abs(T[i] - _ref_matrix(v)).max() <= 1e-12


def test_dh_product_matches_reference(fk_vectors):
    for v in fk_vectors:
        assert np.abs(kin.forward_dh(v["q_rad"]) - _ref_matrix(v)).max() <= 1e-12


def test_home_pose():
    T = kin.forward([0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(T[:3, 3], (0.598, 0.0, 0.790), atol=1e-15)
    np.testing.assert_allclose(T[:3, :3], kin.pose.rot_y(math.pi / 2), atol=1e-15)


def test_circle_start_configuration():
    q = np.radians([0.0, -22.12, 118.44, 0.0, 83.68, 0.0])
    T = kin.forward(q)
    np.testing.assert_allclose(T[:3, 3], (0.35, 0.0, 0.60), atol=2e-4)
    np.testing.assert_allclose(T[:3, :3], np.diag([-1.0, 1.0, -1.0]), atol=1e-4)


def test_closed_form_equals_dh_product_everywhere(rng):
    lo, hi = kin.VS6577.limits_array()
    Q = rng.uniform(lo - 1.0, hi + 1.0, (2000, 6))  # outside the limits too: FK does not care
    Tb = kin.forward_batch(Q)
    for i in range(0, 2000, 7):
        Td = kin.forward_dh(Q[i])
        assert np.abs(Tb[i] - Td).max() < 1e-14
        assert np.abs(kin.forward(Q[i]) - Td).max() < 1e-14


def test_inputs_of_any_sequence_type():
    q = [0.1, 0.2, 1.3, 0.4, 0.5, 0.6]
    ref = kin.forward(np.array(q))
    assert np.array_equal(kin.forward(tuple(q)), ref)
    assert np.array_equal(kin.forward([0, 0, 1, 0, 0, 0]), kin.forward(np.array([0.0, 0, 1, 0, 0, 0])))


@pytest.mark.parametrize(
    "bad, fragment",
    [
        ([0.0, 0.0, float("nan"), 0.0, 0.0, 0.0], "finite"),
        ([0.0, float("inf"), 0.0, 0.0, 0.0, 0.0], "finite"),
        ([0.0] * 5, "6 joint angles"),
        (np.zeros((3, 7)), "6 joint angles"),
        (np.zeros((2, 3, 6)), "6 joint angles"),
    ],
)
def test_fk_refuses_bad_input(bad, fragment):
    with pytest.raises(kin.PoseError, match=fragment):
        kin.forward(bad)


def test_tool_transform_is_applied():
    tool = kin.pose_matrix((0.0, 0.0, 0.1))
    model = kin.RobotModel(
        name="with_tool",
        dh=kin.VS6577.dh,
        lower=kin.VS6577.lower,
        upper=kin.VS6577.upper,
        velocity=kin.VS6577.velocity,
        acceleration=kin.VS6577.acceleration,
        home=kin.VS6577.home,
        tool=tool,
    )
    q = [0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0]
    np.testing.assert_allclose(kin.forward(q, model)[:3, 3], (0.698, 0.0, 0.790), atol=1e-15)
    np.testing.assert_allclose(kin.forward_batch(np.array([q]), model)[0], kin.forward(q, model), atol=1e-15)
    # and IK undoes it
    sols = kin.inverse(kin.forward(q, model), model)
    assert np.abs(sols - np.array(q)).max(axis=1).min() < 1e-12
