"""The YAML files the package reads: a number written with an exponent and no dot is a number, and a
file that cannot be read or is not YAML is named with what is wrong."""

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


def test_a_file_that_is_missing_binary_or_not_yaml_is_named_with_what_is_wrong(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("servo:\n  natural_hz: [6\n")
    binary = tmp_path / "b.yaml"
    binary.write_bytes(b"\x7fELF\x02\x01\x01\x00\xff\xfe")
    for f, fragment in (
        (tmp_path / "none.yaml", "cannot read servo file {f}: No such file or directory"),
        (binary, "servo file {f} is not a text file (invalid start byte at byte 8): give YAML"),
        (bad, "servo file {f} is not valid YAML: expected ',' or ']', but got '<stream end>' at line 3, column 1"),
    ):
        with pytest.raises(config_yaml.ConfigError) as exc:
            config_yaml.read(f, "servo file")
        assert str(exc.value) == fragment.format(f=f)
    # each loader says it as its own error, which the nodes and the command line report in one line
    from vs6577_common.params import ParameterError
    from vs6577_driver.servo_params import ServoConfigError
    from vs6577_eval.paths.spec import PathError
    from vs6577_kinematics.nodes.arm import robot_model

    not_yaml = "{what} {f} is not valid YAML: expected ',' or ']', but got '<stream end>' at line 3, column 1"
    for load, error, message in (
        (load_servo_file, ServoConfigError, not_yaml.format(what="servo file", f=bad)),
        (load_path, PathError, not_yaml.format(what="path file", f=bad)),
        (
            lambda f: robot_model({"robot_model": str(f)}),
            ParameterError,
            "robot_model: " + not_yaml.format(what="robot model", f=bad),
        ),
    ):
        with pytest.raises(error) as exc:
            load(bad)
        assert str(exc.value) == message
    with pytest.raises(ParameterError) as exc:
        robot_model({"robot_model": str(tmp_path / "none.yaml")})
    assert str(exc.value) == f"robot_model: cannot read robot model {tmp_path / 'none.yaml'}: No such file or directory"
