"""What several benchmarks share: the paper-length bag, written once and reused; ending a node."""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
from pathlib import Path


def paper_bag() -> Path:
    """The offline paper experiment as a bag (~2.2 M messages) in $VS6577_BENCH_DIR or the temp dir."""
    from vs6577_eval.bag import synth

    bag = Path(os.environ.get("VS6577_BENCH_DIR", tempfile.gettempdir())) / "vs6577_paper_bag" / "bag"
    if not (bag / "metadata.yaml").exists():
        bag.parent.mkdir(parents=True, exist_ok=True)
        synth.paper_bag(bag)
    return bag


def stop_node(proc: subprocess.Popen) -> None:
    """End a node process as Ctrl-C would, killing it if it has not ended within 10 s."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
