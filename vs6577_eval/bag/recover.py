"""`vs6577 recover`: a complete bag (metadata, index) rebuilt from the MCAP data a killed writer left."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

from vs6577_common import cdr
from vs6577_common.topics import TRAJECTORY_WINDOWS

from . import mcap_index
from .read import AnalysisError, Source, locate, match_topic, scan_mcap
from .rosbag2_write import TYPESTORE, Rosbag2Writer


def recover(path: Path, out: Path | None = None) -> tuple[Path, dict[str, int], mcap_index.Scan]:
    """Rebuild a complete bag (metadata, index) from the MCAP data a killed writer left."""
    p = Path(path)
    mcaps = sorted(p.glob("*.mcap")) if p.is_dir() else []
    # a damaged metadata.yaml is what recovery replaces: do not insist on reading it
    src = Source(p, mcaps[0], p, "mcap") if len(mcaps) == 1 else locate(p)
    if src.mcap is None:
        raise AnalysisError(f"{path}: recovery reads MCAP bags (an SQLite3 bag keeps what it committed)")
    sc = scan_mcap(src.mcap)
    if sc.messages == 0:
        raise AnalysisError(f"{src.mcap}: no complete chunk on disk: nothing to recover")
    base = src.bag_dir or src.mcap.parent
    dest = Path(out) if out else base.with_name(base.name + "_recovered")
    if dest.exists():
        raise AnalysisError(f"{dest} exists already: choose another --out")
    skipped = [
        f"{t} ({top.channel.msgtype})" for t, top in sc.topics.items() if top.channel.msgtype not in TYPESTORE.types
    ]
    if len(skipped) == len(sc.topics):
        raise AnalysisError(
            f"{src.mcap}: every topic has a message type unknown to ROS 2 Jazzy's standard set ({', '.join(skipped)}): "
            "nothing to recover"
        )
    try:
        counts = _rebuild(dest, src, sc)
    except BaseException:
        shutil.rmtree(dest, ignore_errors=True)  # a half-written bag would block the next try
        raise
    if skipped:
        print(f"note: skipped topics of unknown types: {skipped}", file=sys.stderr)
    return dest, counts, sc


def _rebuild(dest: Path, src: Source, sc: mcap_index.Scan) -> dict[str, int]:
    assert src.mcap is not None
    writer = Rosbag2Writer(dest, "mcap")
    counts: dict[str, int] = {}
    conns = {}
    for topic, top in sc.topics.items():
        if top.channel.msgtype not in TYPESTORE.types:
            continue
        conns[topic] = writer.add_connection(topic, top.channel.msgtype)
    # write in time order across topics, as a recorder would have
    order: list[tuple[np.ndarray, np.ndarray]] = []
    for topic, top in sc.topics.items():
        if topic in conns:
            order.append((top.log_time, np.full(len(top), len(order))))
    names = [t for t in sc.topics if t in conns]
    times = np.concatenate([o[0] for o in order])
    which = np.concatenate([o[1] for o in order])
    index = np.concatenate([np.arange(len(sc.topics[t])) for t in names])
    raws = {t: sc.topics[t] for t in names}
    for k in np.argsort(times, kind="stable"):
        t = names[which[k]]
        top = raws[t]
        data = top.block[index[k]].tobytes() if top.block is not None else top.items[index[k]]  # type: ignore[index]
        writer.write(conns[t], int(times[k]), data)
        counts[t] = counts.get(t, 0) + 1
    wt = match_topic(names, TRAJECTORY_WINDOWS)
    if wt is not None:
        writer.set_custom("vs6577_windows", cdr.string(raws[wt].raw()[-1]))
    writer.set_custom("vs6577_recovered_from", str(src.mcap))
    writer.close()
    return counts
