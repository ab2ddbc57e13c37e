"""One BLAS thread for seaspline's commands: its per-ping linear algebra is on small matrices
(3 x 3 plane fits, a few dozen survey bins, 120 x 160 phase correlations), where OpenBLAS's
thread pool costs more than it gains and, on a shared 2-core machine, oversubscribes the cores.

Measured 2026-12-25 on the 2-core CI VM (docs/decisions/44-one-blas-thread.md): a 120 s
closed-loop survey with the camera 35.6 s -> 16.0 s, one phase correlation 21.7 -> 5.5 ms, the
fast test tier 448 -> 277 s (two pytest workers).

The command line calls :func:`limit_blas_threads` before any work; the library itself never
changes the process's threads when imported. In your own scripts, use threadpoolctl
(``with threadpool_limits(1, user_api="blas"): ...``)."""

from __future__ import annotations

import os

import numpy  # noqa: F401  (loads the BLAS, so the limit below reaches it)
from threadpoolctl import threadpool_limits

from seaspline.errors import SettingsError

#: Environment variable that sets the BLAS threads of seaspline's commands (default 1).
THREADS_ENV = "SEASPLINE_BLAS_THREADS"
#: The thread-count variables the BLAS and OpenMP runtimes read when they load: set for the
#: processes a command starts (the demo's second replay, Dask workers, tests' subprocesses).
_RUNTIME_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def blas_threads() -> int:
    """The BLAS threads asked for: ``SEASPLINE_BLAS_THREADS`` (a positive integer), else 1.

    Raises
    ------
    SettingsError
        When the variable is set but is not a positive integer (the message names it).
    """
    raw = os.environ.get(THREADS_ENV, "").strip()
    if not raw:
        return 1
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise SettingsError(f"{THREADS_ENV}={raw!r}: give a positive number of threads")
    return n


def limit_blas_threads() -> int:
    """Limit this process's BLAS to :func:`blas_threads` threads and set the runtimes'
    variables (where not already set) for the processes it starts; returns the number."""
    n = blas_threads()
    for name in _RUNTIME_ENV:
        os.environ.setdefault(name, str(n))
    threadpool_limits(n, user_api="blas")
    return n
