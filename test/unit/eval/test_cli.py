"""The `vs6577` command line, as installed."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import REPO, run_cli


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "vs6577_eval.cli", *args], capture_output=True, text=True, cwd=REPO, timeout=120
    )


def test_trajectory_summary_short():
    proc = _run("trajectory", "--profile", "short", "--json")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "generated, solved and checked" in out  # checked: the limits, speeds and reach held
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["samples"] == 30 * 1024 + 1
    assert summary["fk_error_m"] < 1e-12
    for phase in ("transition", "circle", "return"):
        assert phase in out


def test_a_path_file_is_summarised_by_its_segments_and_a_bad_one_refused(tmp_path):
    proc = _run("trajectory", "--path", "config/paths/square.yaml")
    assert proc.returncode == 0, proc.stderr
    for seg, kind in (("approach", "move_pose"), ("side_1", "line"), ("side_4", "line"), ("home", "move_joint")):
        assert any(line.split()[:2] == [seg, kind] for line in proc.stdout.splitlines()), proc.stdout
    bad = tmp_path / "fast.yaml"
    bad.write_text("segments:\n  - {name: fast, move_joint: {joints_deg: [90, 0, 90, 0, 0, 0]}, duration_s: 0.2}\n")
    for cmd in ("trajectory", "offline"):
        proc = _run(cmd, "--path", str(bad))
        assert proc.returncode == 2, proc.stderr
        assert "segment 1 ('fast', move_joint)" in proc.stderr and "over its limit 328 deg/s" in proc.stderr
        assert "Traceback" not in proc.stderr
    proc = _run("offline", "--path", "config/paths/square.yaml", "--profile", "paper")
    assert proc.returncode == 2 and "path 'square' has no profile 'paper'; it has none" in proc.stderr


def test_bad_arguments_are_explained():
    proc = _run("trajectory", "--rate", "-5")
    assert proc.returncode == 2
    assert "rate_hz must be in [1, 10000]" in proc.stderr
    proc = _run("trajectory", "--profile", "nope")
    assert (
        proc.returncode == 2 and "unknown profile 'nope'; choose one of ['paper', 'paper_sim', 'short']" in proc.stderr
    )
    # the evaluation commands' errors, as a process (their other tests call cli.main in the test process)
    proc = _run("analyze", "/nonexistent/bag")
    assert proc.returncode == 2 and proc.stderr.strip().splitlines() == [
        "vs6577: error: /nonexistent/bag: no such bag (give a rosbag2 directory or a .mcap / .db3 file)"
    ]


@pytest.mark.parametrize(
    "code",
    [
        "from vs6577_eval.cli import main; sys.exit(main(['experiment']))",
        "sys.argv = ['/usr/bin/vs6577-driver']; from vs6577_eval.entry import main; sys.exit(main())",
    ],
)
def test_without_ros_one_line_says_what_is_missing(code):
    # rclpy hidden, as on a machine without ROS 2: no traceback, exit 2, how to get it
    proc = subprocess.run([sys.executable, "-c", "import sys; sys.modules['rclpy'] = None\n" + code],
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "needs ROS 2 Jazzy" in proc.stderr and "rclpy" in proc.stderr and "requirements-ros.txt" in proc.stderr


@pytest.mark.parametrize(
    ("argv", "one"),
    [
        ([], True),
        (["--processes"], False),
        (["--one-process"], True),
        (["--emulator"], False),
        (["--emulator", "tcp", "--one-process"], True),
        (["--emulator", "115200"], False),
    ],
)
def test_experiment_runs_in_one_process_unless_told_or_serial(argv, one):
    from vs6577_eval import cli
    from vs6577_eval.cli import experiment

    assert experiment.one_process(cli.build_parser().parse_args(["experiment", *argv])) is one


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_during_identify_ends_it_with_one_line_and_no_traceback(sig, tmp_path):
    # sent to the whole process group, as a terminal's Ctrl-C or `kill -- -PGID` does, while the
    # fit's worker processes run (the signal lands in the fit, not before it)
    import os
    import signal
    import time

    from conftest import BRIEF

    from vs6577_eval.bag import synth

    bag = synth.paper_bag(tmp_path / "bag", BRIEF, servo=synth.known_servo(), step=True, tracking_error=False)
    # as from a terminal: Ctrl-C at its default, even where the suite runs with SIGINT ignored (a
    # shell's background job), which Python and so `vs6577 identify` would respect
    identify = [sys.executable, "-m", "vs6577_eval.cli", "identify", str(bag), "--quiet"]
    launch = f"import os, signal; signal.signal(signal.SIGINT, signal.SIG_DFL); os.execv({identify[0]!r}, {identify!r})"
    p = subprocess.Popen(
        [sys.executable, "-c", launch],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        start_new_session=True,
    )
    try:
        end = time.monotonic() + 60
        while not os.listdir(f"/proc/{p.pid}/task") or not _children(p.pid):
            assert p.poll() is None and time.monotonic() < end, "the fit's workers never started"
            time.sleep(0.01)
        os.killpg(p.pid, getattr(signal, sig))
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130, (p.returncode, err)
    assert "Traceback" not in err and "Error" not in err, err
    assert err.strip().splitlines() == ["vs6577 identify: interrupted; the files already written are kept"]
    assert not _children(p.pid)


def _children(pid: int) -> list[int]:

    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(x) for x in f.read().split()]
    except OSError:
        return []


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--set", "driver.servo_config=/nonexistent/servo.yaml"], "/nonexistent/servo.yaml: No such file"),
        (["--set", "driver.initial_joints=[0,0,1.57,0,0]"], "initial_joints takes 6 numbers, got 5"),
        (["--set", "driver.initial_joints=[4,0,1.57,0,0,0]"], "outside the joint limits"),
        (["--set", "driver.servo_config=SERVO5"], "natural_hz takes one value or a list of 6 (J1..J6), got 5"),
        (["--set", "driver.feedforward_filter_hz=3"], "a feedforward filter of 3 Hz: give 5 to 500 Hz, or 0 (off)"),
        (
            ["--feedforward-filter", "20"],
            "--feedforward-filter smooths the reference the feedforward inverts: it needs",
        ),
    ],
)
def test_a_node_setting_the_node_would_refuse_is_refused_before_anything_starts(args, fragment, tmp_path):
    from conftest import run_cli

    five = tmp_path / "five.yaml"
    five.write_text("servo:\n  natural_hz: [3, 3, 3, 3, 3]\n")
    out = tmp_path / "out"
    proc = run_cli("experiment", *[a.replace("SERVO5", str(five)) for a in args], "--out", out)
    assert proc.returncode == 2 and fragment in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and not out.exists()  # nothing started, nothing left


def test_an_out_that_ros_cannot_carry_is_refused_before_anything_is_made(tmp_path):
    from conftest import run_cli

    odd = tmp_path / bytes([111, 0xFF, 116]).decode("utf-8", "surrogateescape")
    proc = run_cli("experiment", "--out", odd)
    assert proc.returncode == 2 and "is not valid UTF-8" in proc.stderr, proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_string_parameter_keeps_a_hash_and_a_quote_on_the_ros_command_line():
    from vs6577_eval.experiment import ros_value

    # rcl reads each -p value as YAML: '#' would start a comment, a leading digit make a number
    assert ros_value("/tmp/a #b") == "'/tmp/a #b'"
    assert ros_value("it's") == "'it''s'"
    assert ros_value([0.0, 1.5]) == "[0.0,1.5]" and ros_value(True) == "true"


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["urdf", "--tool", "1e300,0,0"], "each within ±2 m"),
        (["urdf", "--prefix", "left arm/"], "--prefix takes letters, digits and underscores"),
        (["compare", "A", "B", "--labels", "sim"], "--labels takes one non-empty label per bag: 2 bags, 1 labels"),
        (["compare", "A", "B", "--labels", "sim,ro|bot"], "'ro|bot' holds a character of the Markdown tables"),
        (["compare", "A", "./A", "--labels", "sim,robot"], "A is given twice"),
        (["analyze", "A", "A"], "A is given twice"),
        (["offline", "--correction", "README.md"], "README.md is not a correction (the .npz `vs6577 learn` writes"),
        (["offline", "--feedforward-filter", "20"], "it needs --feedforward"),
        (["learn", "--out", "x", "--no-feedforward", "--feedforward-filter", "20"], "leave out --no-feedforward"),
        (["emulator", "--tcp", "127.0.0.1:99999"], "the port must be a number 0 to 65535 (b-CAP's is 5007), got '99"),
        (["emulator", "--udp", "localhost:x"], "--udp 'localhost:x': the port must be a number 0 to 65535"),
        (["probe", "udp://127.0.0.1:65536"], "the port must be a number 1 to 65535 (b-CAP's is 5007), got '65536'"),
        (["probe", "socket://:5007"], "'socket://:5007' names no host: give HOST[:PORT]"),
    ],
)
def test_small_mistakes_get_one_short_line(args, fragment):
    from conftest import run_cli

    proc = run_cli(*args)
    assert proc.returncode == 2 and fragment in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and len(proc.stderr) < 300, proc.stderr


@pytest.mark.parametrize("cutoff", ["3", "nan", "600", "20Hz"])
def test_a_feedforward_filter_the_driver_would_refuse_is_refused(cutoff):
    for cmd in (["offline", "--feedforward", "own"], ["experiment", "--feedforward", "own"]):
        proc = run_cli(*cmd, "--feedforward-filter", cutoff)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert f"--feedforward-filter: takes a cutoff in [5, 500] Hz, or 0 (off), got '{cutoff}'" in proc.stderr


@pytest.mark.parametrize("delay", ["-0.03", "nan", "1.5", "30ms"])
def test_a_command_delay_the_driver_would_refuse_is_refused(delay):
    for cmd in (["offline"], ["learn", "--out", "x"], ["offline", "--latency"]):
        proc = run_cli(*cmd, *([] if cmd[-1] == "--latency" else ["--command-delay"]), delay)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert f"takes seconds in [0, 1], as the driver's command_delay_s, got '{delay}'" in proc.stderr


def test_an_emulator_that_cannot_serve_where_it_is_told_says_so_and_exits_2():
    import os
    import socket

    before = os.sched_getscheduler(0)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        proc = run_cli("emulator", "--tcp", f"127.0.0.1:{port}")
    assert proc.returncode == 2, proc.stderr
    # it raised itself to real time before it tried (where allowed); run_cli leaves this worker as it was
    assert os.sched_getscheduler(0) == before
    assert proc.stderr.startswith(f"vs6577 emulator: cannot serve on 127.0.0.1:{port}: ") and "in use" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_ros_arguments_rcl_cannot_parse_are_one_line_and_exit_2():
    # the driver started as `ros2 run` starts it, with a list of mixed types and an empty value
    for bad in ("servo_config:=", "initial_joints:=[0,0,1.57]"):
        proc = subprocess.run(
            [sys.executable, "-m", "vs6577_driver.nodes.driver", "--ros-args", "-p", bad],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=60,
        )
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr and f"Couldn't parse parameter override rule: '-p {bad}'" in proc.stderr
        assert "write [0.0, 0.0, 1.57], not [0, 0, 1.57]" in proc.stderr


def test_the_command_delay_has_one_name_and_the_old_option_still_works_with_a_warning():
    new = run_cli("offline", "--no-lag", "--json", "--command-delay", "0.01")
    old = run_cli("offline", "--no-lag", "--json", "--latency", "0.01")
    other = run_cli("offline", "--no-lag", "--json", "--command-delay", "0.05")
    assert new.returncode == old.returncode == other.returncode == 0, new.stderr + old.stderr
    assert "--latency is deprecated: write --command-delay" in old.stderr and "deprecated" not in new.stderr
    figures = [json.loads(r.stdout.strip().splitlines()[-1]) for r in (new, old, other)]
    assert figures[0] == figures[1] and figures[0] != figures[2]  # it takes effect, under either name
