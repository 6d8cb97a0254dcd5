"""What several benchmarks share: the paper-length bag, written once and reused."""

from __future__ import annotations

import os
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
