"""`vs6577 compare`: the virtual-to-real table, repeated trials, and refusing unlike runs."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from conftest import BRIEF, run_cli

from vs6577_driver.servo_params import ServoParams
from vs6577_eval import analyze, compare
from vs6577_eval.bag import synth
from vs6577_eval.bag.read import load

ROBOT = ServoParams(natural_hz=3.0, damping=0.8, dead_time_s=0.03, noise_rad=2e-5, seed=1)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("cmp")
    sim = synth.paper_bag(root / "sim", BRIEF, step=True, tracking_error=False)
    robots = [
        synth.paper_bag(
            root / f"robot{k}", BRIEF, servo=dataclasses.replace(ROBOT, seed=k), step=True, tracking_error=False
        )
        for k in range(3)
    ]
    other = synth.paper_bag(root / "smooth", BRIEF, tracking_error=False)  # another reference: no step
    return sim, robots, other


def test_sim_versus_robot_table_differences_paper_and_plots(bags, tmp_path):
    sim, robots, _ = bags
    out = tmp_path / "cmp"
    r = run_cli("compare", sim, robots[0], "--labels", "sim,robot", "--paper", "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "comparison.json").read_text())
    rep_sim = analyze.analyse(load(sim), lag=False)["phases"]
    rep_rob = analyze.analyse(load(robots[0]), lag=False)["phases"]
    for phase in ("transition", "circle", "return", "overall"):
        for axis in ("x", "y", "z", "3d"):
            cell = res["figures"]["robot"][phase]["rmse_m"][axis]
            assert cell["mean"] == pytest.approx(rep_rob[phase]["rmse_m"][axis], rel=1e-12)
            assert cell["diff"] == pytest.approx(rep_rob[phase]["rmse_m"][axis] - rep_sim[phase]["rmse_m"][axis])
            if rep_sim[phase]["rmse_m"][axis] > 0:
                assert cell["ratio"] == pytest.approx(rep_rob[phase]["rmse_m"][axis] / rep_sim[phase]["rmse_m"][axis])
            m = res["figures"]["robot"][phase]["max_abs_m"][axis]
            assert m["mean"] == pytest.approx(rep_rob[phase]["max_abs_m"][axis], rel=1e-12)
    # the two arms' outputs against each other, on the sim's reference times
    ds, dr = load(sim), load(robots[0])
    t = ds.reference.t
    k = (t >= ds.windows_ns["circle"][0]) & (t < ds.windows_ns["circle"][1])
    rel_t = t[k] - ds.reference.t[0]
    pa = np.column_stack([np.interp(rel_t, ds.output.t - ds.reference.t[0], ds.output.v[:, i]) for i in range(3)])
    pb = np.column_stack([np.interp(rel_t, dr.output.t - dr.reference.t[0], dr.output.v[:, i]) for i in range(3)])
    diff = res["output_difference"]["robot - sim"]["circle"]
    assert diff["rmse_m"]["x"] == pytest.approx(float(np.sqrt(np.mean((pb[:, 0] - pa[:, 0]) ** 2))), rel=1e-6)
    assert diff["max_abs_m"]["3d"] == pytest.approx(float(np.linalg.norm(pb - pa, axis=1).max()), rel=1e-6)
    # the paper beside both readings of it
    rows = {row["source"]: row["values_mm"] for row in res["paper"]}
    assert rows["paper Table 2, robot"] == {"x": 3.125, "y": 1.318, "z": 0.089}
    assert rows["robot: circle RMSE"]["y"] == pytest.approx(1e3 * rep_rob["circle"]["rmse_m"]["y"])
    assert rows["robot: circle max \\|e\\|"]["y"] == pytest.approx(1e3 * rep_rob["circle"]["max_abs_m"]["y"])
    md = (out / "comparison.md").read_text()
    assert "ambiguous" in md and "| circle | y |" in md
    for name in ("compare_xyz.png", "compare_path_3d.png", "compare_error.png", "comparison.csv"):
        assert (out / name).stat().st_size > 1000, name


def test_repeated_trials_give_mean_and_95_percent_interval(bags, tmp_path):
    from scipy.stats import t as student_t  # here, not at collection (0.6 s per pytest worker)

    sim, robots, _ = bags
    datas = [load(b) for b in (sim, *robots)]
    res, _ = compare.compare([str(b) for b in (sim, *robots)], ["sim", "robot", "robot", "robot"], datas, paper=False)
    vals = [analyze.analyse(d, lag=False)["phases"]["circle"]["rmse_m"]["x"] for d in datas[1:]]
    cell = res["figures"]["robot"]["circle"]["rmse_m"]["x"]
    assert cell["n"] == 3
    assert cell["mean"] == pytest.approx(np.mean(vals))
    assert cell["ci95"] == pytest.approx(student_t.ppf(0.975, 2) * np.std(vals, ddof=1) / math.sqrt(3))
    assert cell["ci95"] > 0  # the noise seeds differ, so the runs do
    assert "ci95" not in res["figures"]["sim"]["circle"]["rmse_m"]["x"]
    assert set(res["repeatability"]) == {"robot"}  # tracking accuracy and repeatability only over a label's own runs
    assert res["repeatability"]["robot"]["runs"] == 3


def test_runs_of_different_references_are_refused(bags, tmp_path):
    sim, robots, other = bags
    r = run_cli("compare", sim, other, "--quiet", "--no-plots", "--out", tmp_path / "x")
    assert r.returncode == 2
    assert "different references" in r.stderr and "Traceback" not in r.stderr
    # analyze still reports each run, but no mean, CI or tracking accuracy and repeatability across unlike runs
    r = run_cli("analyze", sim, robots[0], other, "--quiet", "--no-plots", "--no-lag", "--out", tmp_path / "a")
    assert r.returncode == 0, r.stderr
    assert "no figures across the runs" in r.stdout and "different references" in r.stdout
    r = run_cli("analyze", sim, robots[0], "--quiet", "--no-plots", "--no-lag", "--out", tmp_path / "b")
    assert r.returncode == 0 and "mean ± 95 % CI" in r.stdout and "tracking accuracy" in r.stdout
    r = run_cli("compare", sim, robots[0], "--labels", "a", "--quiet")
    assert r.returncode == 2 and "one non-empty label per bag" in r.stderr


def test_the_comparison_says_how_each_runs_commands_were_made():
    made = {"run": {"valid": True, "driver": {"feedforward": "m.yaml sha256:ab", "correction": "c.npz sha256:cd"}}}
    plain = {"run": {"valid": True, "driver": {"feedforward": ""}}}
    assert compare.compensation(made) == {"feedforward": "m.yaml sha256:ab", "correction": "c.npz sha256:cd"}
    assert compare.compensation(plain) == {"feedforward": "", "correction": ""}
    result = {
        "figures": {"unc": {}, "ilc": {}},
        "runs_per_label": {"unc": 1, "ilc": 1},
        "runs": [
            {"label": "unc", "bag": "a", "valid": True, **compare.compensation(plain)},
            {"label": "ilc", "bag": "b", "valid": True, **compare.compensation(made)},
        ],
        "output_difference": {},
        "repeatability": {},
    }
    md = compare.markdown(result)
    assert "- unc (a): no feedforward, no correction" in md
    assert "- ilc (b): feedforward m.yaml sha256:ab, correction c.npz sha256:cd" in md
