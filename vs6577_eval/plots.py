"""PNG plots of a run: 3-D path, x/y/z reference vs output, error over time, per-phase RMSE, joints."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vs6577_common.topics import JOINT_COMMAND, JOINT_STATES

from .bag.read import BagData
from .metrics import error_series

# shading of the phases, in the path's order
COLORS = ("#f2e1c1", "#d6ead6", "#d9e2f3", "#eadcf0", "#f6d8d8", "#dcefef")


def pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _shade(ax: Any, windows: dict[str, tuple[int, int]], t0: int) -> None:
    for k, (name, (a, b)) in enumerate(windows.items()):
        ax.axvspan((a - t0) / 1e9, (b - t0) / 1e9, color=COLORS[k % len(COLORS)], alpha=0.6, lw=0, label=name)


MAX_POINTS = 10000  # per line: ~8 per pixel of an 1100-pixel-wide figure; 440k points took ~7 s to draw


def _thin(t: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every k-th sample, plus the sample of largest |v| in each stride so peaks stay visible."""
    n = t.shape[0]
    k = max(1, n // MAX_POINTS)
    if k == 1:
        return t, v
    m = (n // k) * k
    mag = np.abs(v[:m].reshape(-1, k, *v.shape[1:])).reshape(n // k, k, -1).max(axis=2)
    pick = np.arange(0, m, k) + np.argmax(mag, axis=1)
    return t[pick], v[pick]


# a joint that did not move is drawn over at least this span, so float noise does not look like motion
MIN_JOINT_SPAN_DEG = 1.0


def equal_box(*paths: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and half-width of one cube holding every (N, 3) path: equal scales on x, y, z."""
    pts = np.concatenate([p[:, :3] for p in paths])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-3) * 1.05


def _path_axes(ax: Any, *paths: np.ndarray) -> None:
    """A 3-D path plot's axes: one cube around every path (equal scales), labels, legend, title."""
    centre, half = equal_box(*paths)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(loc="upper left")
    ax.set_title("TCP path in base_link")


def joint_ylim(*series_deg: np.ndarray) -> tuple[float, float]:
    """The y range for one joint's plot: its data, widened to MIN_JOINT_SPAN_DEG around the middle."""
    vals = np.concatenate([np.asarray(s, float).ravel() for s in series_deg])
    lo, hi = float(vals.min()), float(vals.max())
    if hi - lo >= MIN_JOINT_SPAN_DEG:
        pad = 0.05 * (hi - lo)
        return lo - pad, hi + pad
    mid = (lo + hi) / 2
    return mid - MIN_JOINT_SPAN_DEG / 2, mid + MIN_JOINT_SPAN_DEG / 2


def make_all(data: BagData, report: dict[str, Any], out_dir: Path, keep: list[Any] | None = None) -> list[Path]:
    """Write the standard plots into out_dir; returns their paths (``keep``: the figures too, left open)."""
    plt = pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    from .metrics import Track

    ref = Track(*_thin(data.reference.t, data.reference.v))
    out = Track(*_thin(data.output.t, data.output.v))
    t0 = int(ref.t[0])
    figures = [
        ("path_3d.png", _path_3d(plt, ref, out)),
        ("xyz_reference_vs_output.png", _xyz(plt, data, ref, out, t0)),
        ("error_over_time.png", _error(plt, data, t0)),
        ("rmse_per_phase.png", _rmse_bars(plt, report)),
    ]
    if data.joints is not None:
        figures.append(("joint_angles.png", _joint_angles(plt, data, t0)))
    paths = []
    for name, fig in figures:
        p = out_dir / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        if keep is None:
            plt.close(fig)
        else:
            keep.append(fig)
        paths.append(p)
    return paths


def _path_3d(plt: Any, ref: Any, out: Any) -> Any:
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    # the reference wide and pale under the output, so both show where they overlap
    ax.plot(ref.v[:, 0], ref.v[:, 1], ref.v[:, 2], color="tab:red", lw=3.0, alpha=0.45, label="reference")
    ax.plot(out.v[:, 0], out.v[:, 1], out.v[:, 2], color="tab:blue", lw=0.9, label="output (FK of joint_states)")
    _path_axes(ax, ref.v, out.v)
    return fig


def _xyz(plt: Any, data: BagData, ref: Any, out: Any, t0: int) -> Any:
    """Per axis, reference against output, the phases shaded."""
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for k, axis in enumerate("xyz"):
        a = axes[k]
        _shade(a, data.windows_ns, t0)
        a.plot((ref.t - t0) / 1e9, ref.v[:, k], color="tab:red", lw=1.0, label="reference")
        a.plot((out.t - t0) / 1e9, out.v[:, k], color="tab:blue", lw=0.8, label="output")
        a.set_ylabel(f"{axis} (m)")
    axes[0].legend(loc="upper right", ncol=5, fontsize=8)
    axes[-1].set_xlabel("time since the first reference sample (s)")
    return fig


def _error(plt: Any, data: BagData, t0: int) -> Any:
    te, e = _thin(*error_series(data.reference, data.output, data.windows_ns))
    fig, ax = plt.subplots(figsize=(10, 4))
    _shade(ax, data.windows_ns, t0)
    for k, axis in enumerate("xyz"):
        ax.plot((te - t0) / 1e9, 1e3 * e[:, k], lw=0.8, label=f"e{axis}")
    ax.plot((te - t0) / 1e9, 1e3 * np.linalg.norm(e, axis=1), color="k", lw=0.8, label="|e|")
    ax.set_ylabel("error (mm)")
    ax.set_xlabel("time (s)")
    ax.legend(ncol=7, fontsize=8)
    ax.set_title("tracking error: output - reference")
    return fig


def _rmse_bars(plt: Any, report: dict[str, Any]) -> Any:
    fig, ax = plt.subplots(figsize=(8, 4))
    names = [p for p in report["phases"] if report["phases"][p]["n"]]
    width = 0.2
    for k, axis in enumerate(("x", "y", "z", "3d")):
        vals = [1e3 * report["phases"][n]["rmse_m"][axis] for n in names]
        bars = ax.bar(np.arange(len(names)) + (k - 1.5) * width, vals, width, label=axis)
        ax.bar_label(bars, fmt="%.3g", fontsize=7, padding=1)
    ax.set_xticks(np.arange(len(names)), names)
    # linear, with each value written on its bar: a log axis let a float-noise bar (1e-28 mm)
    # stretch the scale over 30 decades
    ax.set_ylabel("RMSE (mm)")
    ax.set_ylim(0, ax.get_ylim()[1] * 1.1)
    ax.legend()
    ax.set_title("RMSE per phase and axis")
    return fig


def _joint_angles(plt: Any, data: BagData, t0: int) -> Any:
    """Each joint's command against its measured angle."""
    assert data.joints is not None
    fig, axes = plt.subplots(6, 1, figsize=(10, 11), sharex=True)
    for j in range(6):
        a = axes[j]
        _shade(a, data.windows_ns, t0)
        if data.command is not None:
            ct, cv = _thin(data.command.t, data.command.v[:, j])
            a.plot((ct - t0) / 1e9, np.degrees(cv), color="tab:red", lw=1.0, label=JOINT_COMMAND)
        jt, jv = _thin(data.joints.t, data.joints.v[:, j])
        a.plot((jt - t0) / 1e9, np.degrees(jv), color="tab:blue", lw=0.8, label=JOINT_STATES)
        drawn = [np.degrees(jv)] + ([np.degrees(data.command.v[:, j])] if data.command is not None else [])
        a.set_ylim(*joint_ylim(*drawn))
        a.set_ylabel(f"J{j + 1} (deg)")
    axes[0].legend(loc="upper right", ncol=5, fontsize=8)
    axes[-1].set_xlabel("time (s)")
    return fig


def overlay(runs: Sequence[Any], out_dir: Path) -> list[Path]:
    """compare's plots, reference and every run on the same axes: x/y/z over time with the phases
    shaded, the 3-D path (equal scales, the reference visible under the runs), error over time."""
    plt = pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    first = runs[0].data
    t0 = int(first.reference.t[0])
    ref = _thin(first.reference.t, first.reference.v[:, :3])
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    # one colour per label (repeated trials of one label share it)
    labels = list(dict.fromkeys(r.label for r in runs))
    colour = {g: colours[(i + 1) % len(colours)] for i, g in enumerate(labels)}
    paths: list[Path] = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        fig.savefig(out_dir / name, dpi=110)
        plt.close(fig)
        paths.append(out_dir / name)

    def rel(run: Any, t: np.ndarray) -> np.ndarray:
        # each run on its own reference's clock: runs recorded at different times line up
        return (t - int(run.data.reference.t[0])) / 1e9

    def legend_once(ax: Any, label: str, seen: set[str]) -> str | None:
        if label in seen:
            return None
        seen.add(label)
        return label

    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for k, axis in enumerate("xyz"):
        a = axes[k]
        _shade(a, first.windows_ns, t0)
        a.plot((ref[0] - t0) / 1e9, ref[1][:, k], color="k", lw=2.2, alpha=0.35, label="reference")
        seen: set[str] = set()
        for r in runs:
            t, v = _thin(r.data.output.t, r.data.output.v[:, :3])
            a.plot(rel(r, t), v[:, k], color=colour[r.label], lw=0.8, label=legend_once(a, r.label, seen))
        a.set_ylabel(f"{axis} (m)")
    axes[0].legend(loc="upper right", ncol=6, fontsize=8)
    axes[-1].set_xlabel("time since the first reference sample (s)")
    axes[0].set_title("reference and each run's output (FK of joint_states)")
    save(fig, "compare_xyz.png")

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(ref[1][:, 0], ref[1][:, 1], ref[1][:, 2], color="k", lw=3.0, alpha=0.35, label="reference")
    seen = set()
    drawn = [ref[1]]
    for r in runs:
        _, v = _thin(r.data.output.t, r.data.output.v[:, :3])
        drawn.append(v)
        ax.plot(v[:, 0], v[:, 1], v[:, 2], color=colour[r.label], lw=0.8, label=legend_once(ax, r.label, seen))
    _path_axes(ax, *drawn)
    save(fig, "compare_path_3d.png")

    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    for k, name in enumerate(("e_x", "e_y", "e_z", "|e|")):
        a = axes[k]
        _shade(a, first.windows_ns, t0)
        seen = set()
        for r in runs:
            te, e = error_series(r.data.reference, r.data.output, r.data.windows_ns)
            val = np.linalg.norm(e, axis=1) if k == 3 else e[:, k]
            tt, vv = _thin(te, val)
            a.plot(rel(r, tt), 1e3 * vv, color=colour[r.label], lw=0.8, label=legend_once(a, r.label, seen))
        a.set_ylabel(f"{name} (mm)")
    axes[0].legend(loc="upper right", ncol=6, fontsize=8)
    axes[-1].set_xlabel("time since the first reference sample (s)")
    axes[0].set_title("tracking error per run: output - reference")
    save(fig, "compare_error.png")
    return paths
