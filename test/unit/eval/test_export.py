"""TUM export: evo, run on the exported files, finds the report's RMSE (within 1 %), with the lag
taken out by its own --t_offset as the report takes it out."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import BRIEF, run_cli

from vs6577_eval import analyze
from vs6577_eval.bag import load, synth

EVO_APE = Path(sys.executable).parent / "evo_ape"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    bag = synth.paper_bag(d / "bag", profile=BRIEF)
    return d, bag, analyze.analyse(load(bag))["phases"]["overall"]


def _evo_rmse(d: Path, tum: Path, *extra: str) -> float:
    res = d / f"ape{len(list(d.glob('ape*.zip')))}.zip"
    env = dict(os.environ, HOME=str(d))  # evo keeps its settings under ~/.evo
    p = subprocess.run(
        [str(EVO_APE), "tum", str(tum / "reference.tum"), str(tum / "output.tum"), "--save_results", str(res), *extra],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        cwd=d,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    with zipfile.ZipFile(res) as z:
        return float(json.loads(z.read("stats.json"))["rmse"])


def test_evo_finds_the_reports_rmse_and_with_the_lag_its_compensated_rmse(run):
    d, bag, overall = run
    tum = d / "tum"
    p = run_cli("export", bag, "--tum", tum, "--reference-rate", "16384")
    assert p.returncode == 0, p.stderr
    rows = np.loadtxt(tum / "output.tum")
    assert rows.shape[1] == 8 and np.all(np.diff(rows[:, 0]) > 0)
    np.testing.assert_allclose(np.linalg.norm(rows[:, 4:], axis=1), 1.0, atol=1e-8)
    assert _evo_rmse(d, tum) == pytest.approx(overall["rmse_m"]["3d"], rel=0.01)
    lag = overall["lag_s"]
    assert lag > 0.05  # the servo's lag: what the offset must take out
    compensated = _evo_rmse(d, tum, "--t_offset", f"{-lag:.9f}")
    assert compensated == pytest.approx(overall["rmse_compensated_m"]["3d"], rel=0.01)
    assert compensated < 0.2 * overall["rmse_m"]["3d"]  # the lag was most of the error


def test_a_bag_that_is_not_there_is_named(tmp_path):
    p = run_cli("export", tmp_path / "nope", "--tum", tmp_path / "t")
    assert p.returncode == 2 and "nope" in p.stderr and "Traceback" not in p.stderr
