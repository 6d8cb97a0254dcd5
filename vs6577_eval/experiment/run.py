"""One run of the experiment, as `vs6577 experiment` makes it: the nodes started (each in its own
process, as a launch file would, or the five in one), the trajectory started once every stream
is matched, its phases followed, a settling time, the nodes stopped in order (the evaluator last,
so the bag closes with everything in it), then the report and the plots.

Signals: SIGINT, SIGTERM or SIGHUP stops the trajectory and then the nodes in order, as at the
end of a run: the evaluator closes the bag and writes the report, marked interrupted. A second
signal kills the whole group at once.
"""

from __future__ import annotations

import json
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .processes import Processes
from .settings import ExperimentError, KilledError, Settings, check_overrides


class Experiment:
    def __init__(self, s: Settings) -> None:
        self.s = s
        self.procs = Processes(s)
        self.out, self.bag = self.procs.out, self.procs.bag
        self.cpu_s: dict[str, float] = {}  # CPU seconds per node while the trajectory ran
        self.wall_s = 0.0
        self.signals = 0  # SIGINT/SIGTERM/SIGHUP received
        self.killed = False

    @property
    def interrupted(self) -> bool:
        """A signal came: the trajectory and the nodes are being stopped in order."""
        return self.procs.stopping

    def say(self, text: str) -> None:
        if not self.s.quiet:
            print(text, flush=True)

    def on_signal(self, signum: int, frame: Any) -> None:
        self.signals += 1
        if self.signals == 1:
            self.procs.stopping = True
            self.say(
                f"\n{signal.Signals(signum).name}: stopping the trajectory and the nodes in order (again: kill at once)"
            )
            return
        self.killed = True
        self.procs.kill_all()

    def run(self) -> dict[str, Any]:
        handlers = {sig: signal.signal(sig, self.on_signal) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
        try:
            return self._run()
        finally:
            for sig, old in handlers.items():
                signal.signal(sig, old)

    def _run(self) -> dict[str, Any]:
        from ..nodes.watch import Watcher  # rclpy

        watch = None
        try:
            self.procs.start_nodes()
            watch = Watcher(lambda: self.interrupted, self.procs.check_alive, self.s.startup_timeout_s)
            watch.wait_graph()
            if not self.interrupted:
                watch.start()
                what = f"path {self.s.path}" if self.s.path else f"{self.s.profile} profile"
                self.say(f"experiment started ({what}); output in {self.out}")
            cpu0, t0 = self.procs.cpu(), time.time()
            seen = 0
            while "done" not in watch.phases and not self.interrupted:
                watch.spin()
                self.procs.check_alive()
                while seen < len(watch.phases):
                    self.say(f"  phase: {watch.phases[seen]}")
                    seen += 1
            cpu1 = self.procs.cpu()
            self.wall_s = time.time() - t0
            self.cpu_s = {n: cpu1[n] - cpu0[n] for n in cpu1 if n in cpu0}
            end = time.time() + (0.0 if self.interrupted else self.s.settle_s)
            while time.time() < end and not self.interrupted:
                watch.spin()
        finally:
            if watch is not None:
                watch.close()
            self.procs.stop_all()
        if self.killed:
            raise KilledError(
                "interrupted twice: every node was killed at once; the bag may lack metadata.yaml (`vs6577 "
                "recover` rebuilds it)"
            )
        rep_path = self.out / "report.json"
        if not rep_path.exists():
            err = self.out / "report_error.txt"
            raise ExperimentError(
                "the evaluator wrote no report" + (f": {err.read_text().strip()}" if err.exists() else "")
            )
        return json.loads(rep_path.read_text())


def interrupted(rep: dict[str, Any]) -> bool:
    """Whether a signal (Ctrl-C, SIGTERM) stopped the run whose report this is."""
    return bool(rep.get("runner", {}).get("interrupted"))


def run(s: Settings, plots_too: bool = True) -> dict[str, Any]:
    """Run the experiment; returns report.json's content. Plots go next to it."""
    from .. import plots, report
    from ..bag import load

    exp = Experiment(s)
    rep = exp.run()
    # interrupted: a signal stopped this run; a command of several runs stops there too
    rep["runner"] = {"cpu_s": exp.cpu_s, "wall_s": exp.wall_s, "interrupted": exp.interrupted}
    exp.say("")
    exp.say(report.table(rep))
    names = "none (no motion recorded)" if plots_too else "not drawn (--no-plots)"
    if plots_too and any(ph["n"] for ph in rep["phases"].values()):
        paths = plots.make_all(load(exp.bag), rep, exp.out)
        names = ", ".join(p.name for p in paths)
    exp.say(f"\nbag: {exp.bag}\nreport: {exp.out / 'report.json'}, {exp.out / 'report.md'}\nplots: {names}")
    return rep


def learning_runs(
    out: Path, driver: dict[str, Any], label: str = "run", **settings: Any
) -> Callable[[int, Path | None], tuple[dict[str, Any], Path]]:
    """``learn.learn_over_ros``'s ``run``: run k of the experiment, in OUT/LABEL_k, with the driver
    overrides ``driver`` and the correction file given (none for the first run); its report and
    bag. ``settings`` are the runs' other Settings. A run a signal interrupted stops the learning."""

    def one(k: int, correction: Path | None) -> tuple[dict[str, Any], Path]:
        over = dict(driver, **({"correction": str(Path(correction).resolve())} if correction else {}))
        where = out / f"{label}_{k}"
        s = Settings(out_dir=where, overrides=check_overrides({"driver": over}), quiet=True, **settings)
        rep = run(s, plots_too=False)
        if interrupted(rep):
            raise ExperimentError(f"run {k} was interrupted: the learning stops; what it did is in {out}")
        return rep, where / "bag"

    return one
