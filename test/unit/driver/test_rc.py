"""The controller's slave mode as DENSO documents it (vs6577_driver/bcap/rc.py): known answers,
each one a row of docs/controller.md."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vs6577_kinematics as kin
from vs6577_driver.bcap import rc
from vs6577_eval import reference

MODEL = kin.VS6577
LIMITS = rc.CycleLimits(MODEL.lower, MODEL.upper, MODEL.velocity, MODEL.acceleration)
HOME = tuple(MODEL.home)


def ramp(n, speed=0.5, joint=0, start=HOME):
    """n set-points, one a cycle, joint ``joint`` moving at ``speed`` rad/s after an accelerating start."""
    out, q, v = [], list(start), 0.0
    for _ in range(n):
        v = min(speed, v + 0.9 * MODEL.acceleration[joint] * rc.CYCLE_S)
        q[joint] += v * rc.CYCLE_S
        out.append(tuple(q))
    return out


def test_the_cycle_and_the_time_outs_are_denso_s():
    assert rc.CYCLE_S == 0.008 and rc.CYCLE_NS == 8_000_000
    assert (rc.TIMEOUT_SYNC_S, rc.TIMEOUT_ASYNC_S, rc.RETRIES) == (0.016, 0.008, 3)
    assert rc.DENSO_DEFAULT_MODE == 0x202
    assert {f: rc.SLOTS[f] for f in (rc.BUFFERED, rc.OVERWRITE, rc.HELD)} == {0x000: 3, 0x100: 1, 0x200: 3}


def test_codes_are_named_as_denso_names_them():
    assert rc.BUFFER_EMPTY == 0x84201482 and "buffer is empty" in rc.describe(0x84201482)
    assert rc.BUFFER_FULL == 0x83201483 and rc.BUFFER_FULL_OK == 0x0F200501
    assert rc.NOT_SLAVE == 0x83500121 and rc.REFUSED_IN_SLAVE == 0x83501032
    assert rc.speed_over(0) == 0x84204051 and rc.acceleration_over(5) == 0x84204046
    assert rc.software_limit(2) == 0x83204073
    assert rc.describe(rc.speed_over(2)) == "0x84204053 (J3 command speed over)"


def test_a_set_point_every_20_ms_while_moving_empties_the_buffer_within_three_cycles():
    # what a serial link at 115200 baud delivers: one slvMove per ~20 ms round trip
    sc = rc.SlaveCycle(0x202, HOME, LIMITS)
    points = iter(ramp(100))
    t_next_offer, errors = 0.0, []
    for k in range(10):
        t = k * rc.CYCLE_S
        while t_next_offer <= t and sc.free:
            assert sc.offer(next(points)) == rc.S_OK
            t_next_offer += 0.020
        code = sc.cycle()
        if code:
            errors.append((k, code))
            break
    assert errors and errors[0][1] == rc.BUFFER_EMPTY and errors[0][0] < 3, errors
    assert not sc.active and sc.offer(HOME) == rc.NOT_SLAVE  # slave mode left


def test_an_empty_buffer_at_rest_is_no_error():
    sc = rc.SlaveCycle(0x202, HOME, LIMITS)
    for _ in range(100):
        assert sc.cycle() == 0
    assert sc.active


def test_the_paper_profile_at_8_ms_with_the_buffer_kept_full_raises_nothing():
    # 430.6 s of the paper's real-robot run, its joint path sampled every 8 ms, three set-points
    # always waiting: not one error, and every set-point executed
    traj = reference.generate(reference.profile("paper"))
    t = np.arange(0.0, traj.t[-1], rc.CYCLE_S)
    q = np.column_stack([np.interp(t, traj.t, traj.q[:, j]) for j in range(6)])
    sc = rc.SlaveCycle(0x202, tuple(q[0]), LIMITS)
    k = 0
    rows = [tuple(r) for r in q.tolist()]
    while k < len(rows) and sc.free:
        sc.offer(rows[k])
        k += 1
    for _ in range(len(rows) + 5):
        assert sc.cycle() == 0, (sc.cycles, rc.describe(sc.error))
        while sc.free:  # after the last set-point, the driver goes on sending where the arm holds
            sc.offer(rows[min(k, len(rows) - 1)])
            k += 1
    assert sc.cycles > 53_000 and sc.q == pytest.approx(rows[-1])


@pytest.mark.parametrize(("joint", "what"), [(0, "speed"), (4, "acceleration")])
def test_a_set_point_past_the_per_cycle_limit_is_refused_as_the_controller_refuses_it(joint, what):
    sc = rc.SlaveCycle(0x202, HOME, LIMITS)
    q = list(HOME)
    if what == "speed":  # accelerate within the limit until the speed is over
        pts = ramp(400, speed=2 * MODEL.velocity[joint], joint=joint)
        expected = rc.speed_over(joint)
    else:  # a step from rest: more acceleration than the joint has
        q[joint] += 2 * MODEL.acceleration[joint] * rc.CYCLE_S**2
        pts = [tuple(q)]
        expected = rc.acceleration_over(joint)
    code = 0
    for p in pts:
        sc.offer(p)
        code = sc.cycle()
        if code:
            break
    assert code == expected, rc.describe(code)
    assert not sc.active


def test_a_set_point_outside_the_joint_limits_is_a_software_limit():
    q = list(HOME)
    q[1] = MODEL.upper[1] - 1e-4
    sc = rc.SlaveCycle(0x202, q, LIMITS)
    q2 = list(q)
    q2[1] = MODEL.upper[1] + 1e-5  # 0.014 rad past in one cycle: within speed and acceleration
    sc.q_prev = (q[0], q[1] - 1.4e-4, *q[2:])  # already moving up at the same speed
    sc.offer(q2)
    assert sc.cycle() == rc.software_limit(1)


def test_buffer_full_and_overwrite():
    sc = rc.SlaveCycle(0x002, HOME, LIMITS)  # 0x0**: three slots, immediate reply
    assert [sc.offer(HOME) for _ in range(4)] == [rc.S_OK, rc.S_OK, rc.BUFFER_FULL_OK, rc.BUFFER_FULL]
    assert sc.active  # a full buffer refuses the set-point but stays in slave mode
    ow = rc.SlaveCycle(0x102, HOME, LIMITS)  # 0x1**: one slot, overwritten
    step = 0.5 * MODEL.acceleration[0] * rc.CYCLE_S**2  # within the acceleration from rest
    a, b = (HOME[0] + 0.2 * step, *HOME[1:]), (HOME[0] + step, *HOME[1:])
    assert ow.offer(a) == rc.S_OK and ow.offer(b) == rc.S_OK and ow.free == 0
    assert ow.cycle() == 0 and ow.q == b  # the newest set-point, not the first
    assert ow.cycle() == 0 and ow.q == b  # and an empty slot holds it (no underflow in 0x1**)


def test_rc7m_refuses_the_held_reply_mode_and_rc8_accepts_it():
    assert rc.RC8.refuse_mode(0x202) is None and rc.RC8.refuse_mode(0x001) is None
    why = rc.RC7M.refuse_mode(0x202)
    assert why is not None and "0x202 is not one rc7m accepts" in why and "0x102" in why
    assert rc.RC7M.refuse_mode(0x102) is None and rc.RC7M.refuse_mode(0) is None
    assert rc.RC8.refuse_mode(0x204) is not None


def test_a_serial_link_cannot_keep_the_cycle():
    from vs6577_driver.bcap.session import link_rate_hz

    for baud in (38400, 115200):
        assert not rc.link_cycle_ok(1.0 / link_rate_hz(baud))
    # the baud rate it would need: a 2260-bit round trip inside one cycle
    assert math.isclose(2260 / rc.CYCLE_S, 282_500)
    assert rc.link_cycle_ok(1.0 / link_rate_hz(300_000))
