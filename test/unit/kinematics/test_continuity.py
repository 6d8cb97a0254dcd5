"""solve_nearest along a path through the wrist singularity while J6 winds past +-pi."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vs6577_kinematics as kin
from vs6577_eval import reference


def _true_path(n: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)
    q = np.empty((n, 6))
    q[:, 0] = 0.2 + 0.3 * t
    q[:, 1] = -0.1 + 0.2 * t
    q[:, 2] = 1.5 + 0.2 * np.sin(2 * t)
    q[:, 3] = 0.3 + 0.2 * t
    q[:, 4] = -0.5 + 1.0 * t  # crosses q5 = 0 at t = 0.5 (a sample when n is odd)
    q[:, 5] = 2.8 + 1.0 * t  # winds past +pi at t ~ 0.34
    return q


@pytest.mark.parametrize("n", [2001, 2000])  # with and without a sample exactly at q5 = 0
def test_tracks_through_wrist_singularity_without_jumps(n):
    q_true = _true_path(n)
    assert (n % 2 == 0) or q_true[n // 2, 4] == 0.0
    T = kin.forward_batch(q_true)
    q = np.empty_like(q_true)
    q[0] = kin.solve_nearest(T[0], q_true[0])
    for i in range(1, n):
        q[i] = kin.solve_nearest(T[i], q[i - 1])
    true_step = np.abs(np.diff(q_true, axis=0)).max()
    step = np.abs(np.diff(q, axis=0)).max()
    assert step <= 1.5 * true_step, (step, true_step)
    # J6 was unwrapped, not folded back into (-pi, pi]
    assert q[-1, 5] > math.pi
    # the tracked path realises every pose
    Tq = kin.forward_batch(q)
    assert np.abs(Tq - T).max() < 1e-9
    # and away from the singular sample it is the true path
    far = np.abs(q_true[:, 4]) > 1e-3
    assert np.abs(q[far] - q_true[far]).max() < 1e-8


def test_solve_path_equals_chained_solve_nearest_through_singularity():
    q_true = _true_path(2001)
    T = kin.forward_batch(q_true)
    path = kin.solve_path(T, q_true[0])
    q = q_true[0]
    for i in range(len(T)):
        q = kin.solve_nearest(T[i], q)
        assert np.abs(path[i] - q).max() < 1e-12


def test_solve_path_fast_branch_equals_chained_solve_nearest():
    traj = reference.generate(reference.profile("short", rate_hz=200.0))
    circle = traj.phase == 1
    T = traj.poses[circle]
    q0 = traj.q[np.argmax(circle) - 1]
    fast = kin.solve_path(T, q0)
    q = q0
    for i in range(0, len(T)):
        q = kin.solve_nearest(T[i], q)
        assert np.abs(fast[i] - q).max() < 1e-9
