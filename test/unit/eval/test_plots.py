"""Plots a reader can trust: equal 3-D scales, linear RMSE bars, no noise drawn as motion."""

from __future__ import annotations

import numpy as np
from conftest import BRIEF

from vs6577_eval import analyze, plots
from vs6577_eval.bag import load, synth


def test_plots_keep_scales_honest(tmp_path):
    bag = synth.paper_bag(tmp_path / "bag", profile=BRIEF)
    data = load(bag)
    # a joint that does not move but carries float noise (J6 here: 1e-15 rad)
    assert data.joints is not None
    data.joints.v[:, 5] = 1e-15 * np.sin(np.arange(len(data.joints.v)))
    rep = analyze.analyse(data, lag=False)
    rep["phases"]["transition"]["rmse_m"]["y"] = 1e-31  # a float-noise bar, as the y axis of a real run has
    figs: list = []
    paths = plots.make_all(data, rep, tmp_path / "plots", keep=figs)
    assert [p.name for p in paths] == [
        "path_3d.png", "xyz_reference_vs_output.png", "error_over_time.png", "rmse_per_phase.png", "joint_angles.png"
    ]  # fmt: skip
    path3d, _, _, bars, joints = figs
    ax = path3d.axes[0]
    spans = [np.diff(lim)[0] for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    assert max(spans) - min(spans) < 1e-12  # one scale on x, y, z
    ref = ax.lines[0]
    assert ref.get_label() == "reference" and ref.get_linewidth() > ax.lines[1].get_linewidth()  # visible under
    bar_ax = bars.axes[0]
    assert bar_ax.get_yscale() == "linear" and bar_ax.get_ylim()[0] == 0.0
    labels = [t.get_text() for t in bar_ax.texts]
    assert len(labels) == sum(len(c) for c in bar_ax.containers) and "1e-28" in labels  # every bar says its value
    j6 = joints.axes[5]
    assert np.diff(j6.get_ylim())[0] >= plots.MIN_JOINT_SPAN_DEG  # 1e-15 rad of noise is not motion
    j1 = joints.axes[0]
    q1 = np.degrees(data.joints.v[:, 0])
    lo, hi = j1.get_ylim()
    assert lo <= q1.min() and hi >= q1.max()
