"""The serial driver's set-point limiter: inside every limit whatever it is told, exact when it can be."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vs6577_driver.limits import StepLimiter
from vs6577_kinematics.model import VS6577

LO, HI = np.array(VS6577.lower), np.array(VS6577.upper)
VMAX, AMAX = np.array(VS6577.velocity), np.array(VS6577.acceleration)
EPS = 1e-9


def _check_step(lim: StepLimiter, q_prev: np.ndarray, v_prev: np.ndarray, q: np.ndarray, dt: float) -> None:
    v = (q - q_prev) / dt
    assert np.all(q >= LO - EPS) and np.all(q <= HI + EPS), "set-point outside the joint limits"
    assert np.all(np.abs(v) <= VMAX * lim.scale * (1 + EPS) + EPS), f"speed {v} over the limit"
    assert np.all(np.abs(v - v_prev) <= AMAX * dt * (1 + EPS) + EPS), "speed change over amax * dt"


targets = st.lists(
    st.tuples(
        st.lists(st.floats(-8.0, 8.0, allow_nan=False), min_size=6, max_size=6),  # jumps, also past the limits
        st.floats(1e-3, 0.05),  # the link's period varies
        st.integers(1, 40),  # held for this many steps
    ),
    min_size=1,
    max_size=12,
)


@settings(max_examples=300, deadline=None)
@given(targets, st.sampled_from([1.0, 0.9, 0.3]))
def test_every_set_point_is_inside_joint_speed_and_acceleration_limits(seq, scale):
    lim = StepLimiter(VS6577.home, velocity_scale=scale)
    q_prev, v_prev = np.array(lim.q), np.zeros(6)
    for target, dt, hold in seq:
        for _ in range(hold):
            q = np.array(lim.step(target, dt))
            _check_step(lim, q_prev, v_prev, q, dt)
            q_prev, v_prev = q, np.array(lim.v)


def test_a_jumped_target_is_reached_without_overshoot():
    lim = StepLimiter([0.0] * 6)
    out = [lim.step([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.02)[0] for _ in range(200)]
    assert out[-1] == pytest.approx(1.0) and max(out) <= 1.0


def test_a_target_at_the_joint_limit_is_approached_braking_in_time():
    lim = StepLimiter([0.0] * 6)
    q_prev, v_prev = np.array(lim.q), np.zeros(6)
    for _ in range(400):  # far past the upper limits: clamped there, reached at rest
        q = np.array(lim.step(HI + 1.0, 0.02))
        _check_step(lim, q_prev, v_prev, q, 0.02)
        q_prev, v_prev = q, np.array(lim.v)
    assert np.allclose(q, HI) and np.allclose(lim.v, 0.0)


def test_a_smooth_command_passes_unchanged():
    # The circle's joint motion as the serial link samples it (~45 Hz): every set-point is the
    # target itself. The stop-at-target rule alone lagged it by v^2 / (2 amax), ~1e-4 rad on J1.
    lim = StepLimiter(VS6577.home)
    dt = 1 / 44.5
    t = np.arange(0, 20, dt)
    amp = np.array([0.1, 0.08, 0.06, 0.0, 0.05, 0.1])
    w = 2 * math.pi / 20
    ramp_in = np.clip(t / 2.0, 0, 1)[:, None] ** 3  # starts at rest, so the first step is in reach
    q_t = np.array(VS6577.home) + ramp_in * amp * np.sin(w * t)[:, None]
    err = np.array([np.array(lim.step(q, dt)) - q for q in q_t])
    assert np.max(np.abs(err)) == 0.0


def test_a_command_faster_than_allowed_is_followed_at_the_limit_then_caught_up():
    lim = StepLimiter([0.0] * 6)
    dt = 0.02
    speed = 2.0 * VS6577.velocity[0]  # twice what J1 may do, for 0.2 s (2.3 rad), then held
    q_prev, v_prev = np.array(lim.q), np.zeros(6)
    fastest = 0.0
    for k in range(1, 300):
        target = [min(speed * k * dt, speed * 0.2), 0, 0, 0, 0, 0]
        q = np.array(lim.step(target, dt))
        _check_step(lim, q_prev, v_prev, q, dt)
        q_prev, v_prev = q, np.array(lim.v)
        fastest = max(fastest, lim.v[0])
    assert fastest == pytest.approx(VS6577.velocity[0])  # it ran at J1's limit on the way
    assert q[0] == pytest.approx(speed * 0.2) and lim.v[0] == pytest.approx(0.0)


@pytest.mark.parametrize("dt", [1 / 1024, 0.008])  # the driver's stream, the controller's cycle
def test_a_moving_target_once_out_of_reach_is_caught_up_with_not_lagged_while_it_moves(dt):
    # J1 at 1 rad/s, the set-point 0.03 rad behind it (a command that once asked for too much)
    lim = StepLimiter([0.0] * 6)
    lim.q[0], lim.v[0], lim.target_v[0] = -0.03, 1.0, 1.0
    q_prev, v_prev = np.array(lim.q), np.array(lim.v)
    err = []
    for k in range(1, round(0.8 / dt)):
        q = np.array(lim.step([1.0 * k * dt, 0, 0, 0, 0, 0], dt))
        _check_step(lim, q_prev, v_prev, q, dt)
        q_prev, v_prev = q, np.array(lim.v)
        err.append(q[0] - 1.0 * k * dt)
    e = np.array(err)
    caught = int(np.nonzero(e)[0][-1]) + 1
    # on the target within 0.1 s and on it exactly from then on, without passing it on the way
    # (closing the gap as if the target were at rest lags it by v^2 / (2 amax) while it moves)
    assert caught * dt < 0.1 and np.all(e[caught:] == 0.0) and e.max() <= 0.0
