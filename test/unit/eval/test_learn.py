"""Iterative learning offline: on the emulated robot's servo the error falls run after run to the
noise floor, a bad update is stopped and said so, and the learned correction replays."""

from __future__ import annotations

import dataclasses
import itertools
import json

import pytest
from conftest import BRIEF, REPO, run_cli

from vs6577_driver.servo_params import ServoParams, load_servo_file
from vs6577_eval import learn, reference

ROBOT = REPO / "config" / "robot_servo_example.yaml"


def circle(h: dict) -> float:
    return h["circle"]["rmse_m"]["3d"]


def test_on_the_emulated_robots_servo_the_error_falls_at_every_run_below_30_micrometres():
    traj = reference.generate(BRIEF)
    r = learn.learn(traj, learn.LearnSettings(iterations=4, robot=load_servo_file(ROBOT), model=ServoParams()))
    runs = [circle(h) for h in r.history]
    assert len(runs) == 5 and r.stopped == "4 iterations"
    assert runs[0] > 0.1e-3  # the default model's feedforward leaves the robot's own servo 0.1 mm+ behind
    assert runs[2] <= 0.03e-3  # within two runs of learning
    # it falls at every run until the robot's measurement noise is what is left (a micrometre)
    assert all(b <= a + 1e-6 for a, b in itertools.pairwise(runs)), runs
    assert runs[1] < runs[0] / 10


def test_an_update_that_makes_it_worse_is_stopped_and_the_best_run_kept():
    traj = reference.generate(BRIEF)
    # a model four times too slow: its inverse asks for corrections several times too large
    wrong = dataclasses.replace(ServoParams(), natural_hz=1.0)
    r = learn.learn(traj, learn.LearnSettings(iterations=6, gain=1.5, model=wrong, robot=load_servo_file(ROBOT),
                                              q_cutoff_hz=50.0, feedforward=False))  # fmt: skip
    assert r.stopped.startswith("diverging: run ") and len(r.history) < 7
    assert r.history[-1]["overall"]["rmse_m"]["3d"] > r.history[-2]["overall"]["rmse_m"]["3d"]
    best = min(range(len(r.history)), key=lambda k: r.history[k]["overall"]["rmse_m"]["3d"])
    assert r.best == best


def test_the_command_writes_the_correction_and_offline_replays_it(tmp_path):
    out = tmp_path / "learn"
    p = run_cli("learn", "--servo", ROBOT, "--iterations", "2", "--out", out)
    assert p.returncode == 0, p.stderr
    summary = json.loads((out / "convergence.json").read_text())
    assert summary["runs"] == 3 and (out / "convergence.png").stat().st_size > 0
    assert "| 2 |" in (out / "convergence.md").read_text()
    replay = run_cli("offline", "--servo", ROBOT, "--correction", out / "correction.npz", "--no-lag", "--json")
    assert replay.returncode == 0, replay.stderr
    phases = json.loads(replay.stdout.strip().splitlines()[-1])
    assert phases["circle"]["rmse_m"]["3d"] == pytest.approx(summary["rmse_3d_m"][summary["best_run"]]["circle"])
    other = run_cli("offline", "--profile", "paper_sim", "--correction", out / "correction.npz", "--no-lag")
    assert other.returncode == 2 and "learn it again for this path" in other.stderr
