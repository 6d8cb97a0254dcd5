"""The six joints fitted on worker processes, forked so they share the runs' arrays."""

from __future__ import annotations

import signal
from typing import Any

from .fit import JointFit, fit_joint
from .segment import IdentifyError, Segment

_SHARED: list[Segment] = []
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _fit_group(joints: list[int], out: Any) -> None:
    """A fit worker: the joints' fits through ``out``. It ignores Ctrl-C and SIGTERM: the command
    ends it (SIGKILL) when it is interrupted, so a worker never dies half-way through a write and
    never prints a traceback of its own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
    try:
        out.send(("ok", [fit_joint(_SHARED, j) for j in joints]))
    except Exception as exc:
        out.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        out.close()


def fit_all(segs: list[Segment], workers: int) -> list[JointFit]:
    """The six joints' fits, on `workers` processes (forked: they share the runs' arrays, nothing is copied)."""
    import multiprocessing as mp
    import os

    workers = min(workers, os.cpu_count() or 1, 6)
    if workers <= 1 or "fork" not in mp.get_all_start_methods():
        return [fit_joint(segs, j) for j in range(6)]
    ctx = mp.get_context("fork")
    # J1..J6 dealt round: the two that move least (J4, J6 in the experiment) land apart
    groups = [list(range(6))[i::workers] for i in range(workers)]
    started: list[tuple[Any, Any, list[int]]] = []
    _SHARED[:] = segs
    try:
        # A signal while the workers are forked waits until they stand (with their own handlers),
        # so that it ends them all rather than a half-made set.
        signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
        try:
            for g in groups:
                recv, send = ctx.Pipe(duplex=False)
                p = ctx.Process(target=_fit_group, args=(g, send), daemon=True)
                p.start()
                send.close()
                started.append((p, recv, g))
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
        fits: dict[int, JointFit] = {}
        for _p, recv, g in started:
            status, value = recv.recv()  # EOFError if a worker died
            if status != "ok":
                raise IdentifyError(f"the fit of joints {[j + 1 for j in g]} failed: {value}")
            fits.update(zip(g, value))
        return [fits[j] for j in range(6)]
    finally:
        for p, recv, _g in started:
            if p.is_alive():
                p.kill()
            p.join()
            recv.close()
        _SHARED.clear()
