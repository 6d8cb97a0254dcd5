"""A process-wide setting for a process that fits servos: BLAS on one thread.

The fit's matrices (about 1e5 x 5) are too small to gain from BLAS threads, and on two cores the
threads of two fit workers fight each other (docs/benchmarks.md, identify). The process that owns
the fit sets this: `vs6577 identify` and `vs6577 virtual-to-real` (cli), the benchmarks, the tests.
"""

from __future__ import annotations

_BLAS_SETTERS = ("openblas_set_num_threads", "scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads")


def one_blas_thread() -> None:
    """Run OpenBLAS single-threaded in this process (numpy's and scipy's copies) and in the fit
    workers it forks. Best effort: a BLAS that is not OpenBLAS is left as it is."""
    import ctypes

    # scipy has an OpenBLAS of its own, mapped only once scipy.linalg is imported: set before
    # that, only numpy's would be found
    import scipy.linalg  # noqa: F401

    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower() and line.rstrip().endswith(".so")}
    except OSError:
        return
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _BLAS_SETTERS:
            if hasattr(lib, name):
                getattr(lib, name)(1)
