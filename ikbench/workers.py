"""Local worker processes: a pool whose workers die with the main process and leave Ctrl-C and
SIGTERM to it (the main process decides what stopping means). Used by the sweep (one run a task)
and by the optimiser (one refinement a task)."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from threadpoolctl import threadpool_limits

from ikbench.errors import InputError


def worker_init(setup: Callable[..., None] | None = None, *args: Any) -> None:
    """A worker process: dies with the main process (Linux, even on kill -9), ignores SIGINT and
    SIGTERM, runs BLAS on one thread; then ``setup(*args)`` if given (per-process state)."""
    # Each worker is one of the cores: BLAS threads of its own would spin on the others'
    # (measured: 2 workers with 2 OpenBLAS threads each ran the optimiser 5x slower than with 1).
    threadpool_limits(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG: killed when the parent dies
        if os.getppid() == 1:  # the parent died before the call
            os._exit(1)
    if setup is not None:
        setup(*args)


def worker_count(workers: int | None) -> int:
    """``workers``, or the machine's cores when None; refuses fewer than one."""
    count = workers if workers is not None else (os.cpu_count() or 1)
    if count < 1:
        raise InputError(f"--workers must be >= 1, got {count}")
    return count


def process_pool(workers: int, setup: Callable[..., None] | None = None, *args: Any) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes started by :func:`worker_init` (the platform's default start:
    a fork on Linux, which costs milliseconds; elsewhere ``setup`` and ``args`` must pickle)."""
    return ProcessPoolExecutor(max_workers=workers, initializer=worker_init, initargs=(setup, *args))
