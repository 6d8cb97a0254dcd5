"""A number written with an exponent and no dot reads as a number in every file the package reads."""

from __future__ import annotations

import pytest

from vs6577_common import config_yaml
from vs6577_driver.servo_params import load_servo_file
from vs6577_eval.paths.spec import load_path
from vs6577_kinematics.model import load_model


def test_an_exponent_without_a_dot_is_a_float_and_the_rest_is_as_safe_load_reads_it():
    assert config_yaml.load("[1e-5, 2E3, -3e+2, +4e0]") == [1e-5, 2000.0, -300.0, 4.0]
    # what YAML 1.1 already reads stays as it was; an exponent alone, a version or a word stays text
    assert config_yaml.load("[1.0e-5, 12, 0x1F, 1_000]") == [1e-5, 12, 31, 1000]
    assert config_yaml.load("[e5, 1e, 1.2.3, 1e5x, '1e5', true, ~]") == ["e5", "1e", "1.2.3", "1e5x", "1e5", True, None]
    with pytest.raises(Exception, match="could not determine a constructor"):
        config_yaml.load("!!python/object:os.system ls")  # still a safe loader


def test_servo_path_and_arm_files_take_a_number_written_1e_minus_5(tmp_path):
    servo = tmp_path / "servo.yaml"
    servo.write_text("servo:\n  noise_rad: 1e-5\n  natural_hz: 4e0\n")
    p = load_servo_file(servo)
    assert p.noise_rad == 1e-5 and p.natural_hz == 4.0
    path = tmp_path / "line.yaml"
    path.write_text("name: line\nsegments:\n  - {name: a, line: {xyz: [0.35, 0, 0.6]}, speed: 5e-2, accel: 25e-2}\n")
    seg = load_path(path).segments[0]
    assert (seg.speed, seg.accel) == (0.05, 0.25)
    from vs6577_kinematics.model import MODEL_FILE
    from vs6577_kinematics.share import share_file

    text = share_file(*MODEL_FILE).read_text()
    arm = tmp_path / "arm.yaml"
    arm.write_text(text.replace("{d: 0.335, a: 0.075,", "{d: 335e-3, a: 75e-3,", 1))
    assert arm.read_text() != text
    model, ours = load_model(arm), load_model(share_file(*MODEL_FILE))
    assert model.dh[0] == ours.dh[0] and model.dh[0].d == 0.335
