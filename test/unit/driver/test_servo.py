"""The simulated servo model (pure code)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vs6577_kinematics as kin
from vs6577_driver.servo import ServoModel, joint_response, simulate, simulate_linear
from vs6577_driver.servo_params import ServoConfigError, ServoParams
from vs6577_eval import reference

DT = 1.0 / 1024
HOME = list(kin.VS6577.home)


def test_ramp_lag_is_two_zeta_over_wn():
    # A type-1 second-order loop follows a ramp 2*zeta/wn behind.
    p = ServoParams(natural_hz=4.0, damping=1.0)
    n = 4096
    speed = 0.1  # rad/s, far from the limits
    cmds = [[HOME[0] + speed * k * DT, *HOME[1:]] for k in range(n)]
    pos, _ = simulate(p, DT, cmds, HOME)
    # the state after the k-th step belongs to time (k + 1) dt, when the ramp is at speed (k + 1) dt
    lag = (HOME[0] + speed * n * DT - pos[-1][0]) / speed
    assert lag == pytest.approx(2 * 1.0 / (2 * math.pi * 4.0), rel=2e-3)


def test_step_respects_velocity_and_acceleration_limits():
    p = ServoParams(natural_hz=20.0)
    target = [1.5, -0.5, 2.5, 2.0, 1.0, -3.0]
    pos, vel = simulate(p, DT, [target] * 3000, HOME)
    q = np.array(pos)
    v = np.diff(np.vstack([HOME, q]), axis=0) / DT
    a = np.diff(np.vstack([np.zeros(6), np.array(vel)]), axis=0) / DT
    assert np.all(np.abs(v) <= np.array(p.velocity_limit) * (1 + 1e-9))
    assert np.all(np.abs(a) <= np.array(p.acceleration_limit) * (1 + 1e-9))
    np.testing.assert_allclose(q[-1], target, atol=1e-6)


def test_never_leaves_the_joint_limits_even_when_commanded_at_them_fast():
    p = ServoParams(natural_hz=50.0, damping=0.3)  # underdamped: would overshoot
    hi = list(kin.VS6577.upper)
    pos, _ = simulate(p, DT, [hi] * 4000, HOME)
    q = np.array(pos)
    assert np.all(q <= np.array(hi) + 1e-12) and np.all(q >= np.array(kin.VS6577.lower) - 1e-12)


def test_dead_time_backlash_quantisation_and_seeded_noise():
    base = [[HOME[0] + 0.2 * k * DT, *HOME[1:]] for k in range(2048)]
    ref, _ = simulate(ServoParams(), DT, base, HOME)
    # a dead time of whole periods shifts the response by that many samples
    whole, _ = simulate(ServoParams(dead_time_s=51 * DT), DT, base, HOME)
    np.testing.assert_allclose(np.array(whole)[1000:, 0], np.array(ref)[1000 - 51 : -51, 0], atol=1e-12)
    # 50 ms is 51.2 periods: not rounded to 51, but 0.8 of the 51-period response and 0.2 of the 52's
    delayed, _ = simulate(ServoParams(dead_time_s=0.05), DT, base, HOME)
    r = np.array(ref)[:, 0]
    np.testing.assert_allclose(
        np.array(delayed)[1000:, 0], 0.8 * r[1000 - 51 : -51] + 0.2 * r[1000 - 52 : -52], atol=1e-12
    )
    play, _ = simulate(ServoParams(backlash_rad=0.01), DT, base, HOME)
    assert np.array(play)[-1, 0] == pytest.approx(
        np.array(ref)[-1, 0] - 0.005, abs=1e-9
    )  # link trails by half the play
    q, _ = simulate(ServoParams(encoder_counts=2**16), DT, base, HOME)
    step = 2 * math.pi / 2**16
    r = np.array(q) / step
    np.testing.assert_allclose(r, np.round(r), atol=1e-6)
    a, _ = simulate(ServoParams(noise_rad=1e-4, seed=3), DT, base, HOME)
    b, _ = simulate(ServoParams(noise_rad=1e-4, seed=3), DT, base, HOME)
    c, _ = simulate(ServoParams(noise_rad=1e-4, seed=4), DT, base, HOME)
    assert a == b and a != c
    assert np.std(np.array(a)[:, 1] - HOME[1]) == pytest.approx(1e-4, rel=0.1)


def test_halt_and_brake():
    s = ServoModel(ServoParams(), DT, HOME)
    target = [1.0, *HOME[1:]]
    for _ in range(200):
        s.step(target)
    assert s.vel[0] > 0.5
    s.brake()
    v_prev = s.vel[0]
    while any(s.vel):
        s.step(target)  # ignored while braking
        assert 0.0 <= s.vel[0] <= v_prev
        assert (v_prev - s.vel[0]) <= kin.VS6577.acceleration[0] * DT * (1 + 1e-12)
        v_prev = s.vel[0]
    rest = s.motor[0]
    for _ in range(100):
        s.step(target)
    assert s.motor[0] == rest and rest < 1.0
    s.release()
    for _ in range(200):
        s.step(target)
    assert s.vel[0] > 0.0
    s.halt()
    assert s.vel == [0.0] * 6 and s.target[0] == s.motor[0]


@pytest.mark.parametrize(
    "kw, fragment",
    [
        ({"natural_hz": 0.0}, "natural_hz"),
        ({"damping": float("nan")}, "damping"),
        ({"encoder_counts": -1}, "encoder_counts"),
        ({"velocity_limit": (1.0,) * 5}, "velocity_limit"),
        # the noise's seed, as the driver's seed parameter takes it (numpy refuses a negative one)
        ({"seed": -1}, r"seed must be an integer in \[0, 2147483647\], got -1"),
        ({"seed": 1.5}, "seed must be an integer"),
        ({"seed": 2**31}, "seed must be an integer"),
        ({"seed": True}, "seed must be an integer"),
    ],
)
def test_bad_servo_parameters(kw, fragment):
    with pytest.raises(ServoConfigError, match=fragment):
        ServoParams(**kw)


def test_servo_params_from_yaml_dict_refuses_typos():
    assert ServoParams.from_dict({"natural_hz": 6.0}).natural_hz == 6.0
    with pytest.raises(ServoConfigError, match="natrual_hz"):
        ServoParams.from_dict({"natrual_hz": 6.0})


def test_the_three_servo_forms_agree():
    """ServoModel stepped (the definition), simulate_linear (convolution) and joint_response (IIR,
    identify's) give the same positions: all three away from the limits, the stepped one and the
    IIR one with the limits acting, where the convolution declines."""
    traj = reference.generate(reference.profile("short", transition_s=2.0, circle_s=3.0, return_s=2.0))
    for p in (
        ServoParams(),
        ServoParams(dead_time_s=0.02, encoder_counts=2**20),  # 20.48 periods: the fractional part too
        ServoParams(dead_time_s=(0.0, 0.3 * DT, 0.0205, 7 * DT, 0.04, 0.001)),
        ServoParams(natural_hz=30.0, damping=0.7),
    ):
        loop, _ = simulate(p, DT, traj.q.tolist(), traj.q[0])
        fast = simulate_linear(p, DT, traj.q, traj.q[0])
        assert fast is not None
        assert np.abs(np.array(loop) - fast).max() < 1e-12
        if not any(p.joint("dead_time_s")) and not any(p.joint("encoder_counts")):
            for j in range(6):
                f, z = p.joint("natural_hz")[j], p.joint("damping")[j]
                y, clipped = joint_response(traj.q[:, j], f, z, DT, p.velocity_limit[j], p.acceleration_limit[j])
                assert clipped == 0 and np.abs(y - np.array(loop)[:, j]).max() < 1e-9, j
    # where a limit would act, or backlash/noise need the step-by-step model, the convolution declines
    step = np.tile(traj.q[-1], (2000, 1))
    step[:, 0] += 1.0
    assert simulate_linear(ServoParams(), DT, step, traj.q[-1]) is None
    assert simulate_linear(ServoParams(backlash_rad=0.001), DT, traj.q, traj.q[0]) is None
    assert simulate_linear(ServoParams(noise_rad=1e-5), DT, traj.q, traj.q[0]) is None
    # ... and the IIR form steps the limits exactly as ServoModel does
    t = np.arange(12000) * DT
    u = np.where(t < 0.5, 0.0, 1.2) + np.where(t > 6, 0.4 * np.sin(3 * (t - 6)), 0.0)
    params = ServoParams(
        natural_hz=(5.0, 3.0, 9.0, 0.7, 4.0, 4.0),
        damping=(0.7, 1.2, 0.5, 2.0, 1.0, 1.0),
        velocity_limit=(2.0, 1.0, 50.0, 0.3, 50.0, 50.0),
        acceleration_limit=(20.0, 100.0, 5.0, 3.0, 100.0, 100.0),
    )
    ref = np.asarray(simulate(params, DT, np.tile(u[:, None], (1, 6)).tolist(), [0.0] * 6)[0])
    for j in range(4):
        f, z = params.joint("natural_hz")[j], params.joint("damping")[j]
        y, clipped = joint_response(u, f, z, DT, params.velocity_limit[j], params.acceleration_limit[j])
        assert clipped > 0
        assert np.abs(y - ref[:, j]).max() < 1e-9, j


def test_per_joint_parameters_are_each_joints_own_servo():
    """A list of six values gives each joint its own loop: joint j moves as a servo with only j's values."""
    import numpy as np

    per = ServoParams(
        natural_hz=(2.0, 3.0, 4.0, 5.0, 6.0, 7.0),
        damping=(0.6, 0.8, 1.0, 1.2, 1.4, 1.6),
        dead_time_s=(0.0, 0.01, 0.02, 0.03, 0.04, 0.05),
        encoder_counts=(0, 2**16, 0, 2**18, 0, 2**20),
    )
    base = [[h + 0.2 * min(k / 300, 1.0) for h in HOME] for k in range(1500)]
    got, _ = simulate(per, DT, base, HOME)
    for j in range(6):
        alone = ServoParams(
            natural_hz=per.joint("natural_hz")[j],
            damping=per.joint("damping")[j],
            dead_time_s=per.joint("dead_time_s")[j],
            encoder_counts=per.joint("encoder_counts")[j],
        )
        ref, _ = simulate(alone, DT, base, HOME)
        assert np.array_equal(np.asarray(got)[:, j], np.asarray(ref)[:, j]), j
    assert simulate_linear(per, DT, base, HOME) is not None
    assert np.allclose(simulate_linear(per, DT, base, HOME), got, atol=1e-12)
    assert ServoParams.from_dict({"natural_hz": [1, 2, 3, 4, 5, 6]}).joint("natural_hz") == (1, 2, 3, 4, 5, 6)
    with pytest.raises(ServoConfigError, match="list of 6"):
        ServoParams(natural_hz=(1.0, 2.0))
    with pytest.raises(ServoConfigError, match="damping"):
        ServoParams(damping=(1.0, 1.0, 1.0, 1.0, 1.0, 50.0))


def test_a_servo_file_cannot_raise_the_limits_above_the_arms(tmp_path):
    from vs6577_driver.servo_params import ServoConfigError, load_servo_file

    f = tmp_path / "fast.yaml"
    f.write_text(
        "servo:\n  velocity_limit: [100, 100, 100, 100, 100, 100]\n"
        "  acceleration_limit: [1e6, 1e6, 1e6, 1e6, 1e6, 1e6]\n"
    )
    with pytest.raises(ServoConfigError, match=r"velocity_limit of J1 is 100 rad/s, above the robot model's 5\.72"):
        load_servo_file(f)
    f.write_text("servo:\n  acceleration_limit: [1e6, 1, 1, 1, 1, 1]\n")
    with pytest.raises(ServoConfigError, match=r"acceleration_limit of J1 is 1e\+06 rad/s\^2, above"):
        load_servo_file(f)
    f.write_text("servo:\n  velocity_limit: [2.0, 1, 1, 1, 1, 1]\n")  # lower is the servo's own business
    assert load_servo_file(f).velocity_limit[0] == 2.0
