"""Local worker processes: a pool whose workers die with the main process and leave Ctrl-C and
SIGTERM to it (the main process decides what stopping means), and the one scheduler that hands them
jobs (:func:`schedule`): the sweep's runs and the optimiser's refinements."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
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


def worker_count(workers: int | None, tasks: int | None = None) -> int:
    """``workers``, or the machine's cores when None, and never more than ``tasks`` (a process with nothing
    to do only costs); refuses fewer than one or more than :data:`MAX_WORKERS_PER_CORE` per core."""
    cores = os.cpu_count() or 1
    count = workers if workers is not None else cores
    if count < 1:
        raise InputError(f"--workers must be >= 1, got {count}")
    if count > MAX_WORKERS_PER_CORE * cores:
        raise InputError(
            f"--workers must be at most {MAX_WORKERS_PER_CORE * cores} ({MAX_WORKERS_PER_CORE} per core on this "
            f"machine's {cores}), got {count}"
        )
    return max(1, min(count, tasks)) if tasks is not None else count


MAX_WORKERS_PER_CORE = 4  # more processes than this only share the cores


def process_pool(workers: int, setup: Callable[..., None] | None = None, *args: Any) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes started by :func:`worker_init` (the platform's default start:
    a fork on Linux, which costs milliseconds; elsewhere ``setup`` and ``args`` must pickle)."""
    return ProcessPoolExecutor(max_workers=workers, initializer=worker_init, initargs=(setup, *args))


def schedule(
    jobs: list[Any],
    local: Callable[[Any], Any],
    remote: Callable[[Any], Any],
    on_result: Callable[[int, Any], list[Any]],
    should_stop: Callable[[], bool] | None = None,
    workers: int = 1,
    setup: Callable[..., None] | None = None,
    setup_args: tuple = (),
) -> tuple[list[Any], bool]:
    """Run every job, in this process by ``local(job)`` (``workers`` 1) or on a pool of ``workers``
    processes by ``remote(job)`` (top level, picklable; each worker first runs ``setup(*setup_args)``).

    ``on_result(j, result)`` sees each result as it comes (in this process) and returns jobs to
    add, numbered on from the last; they run before the jobs still waiting. Jobs are handed to
    the workers as they free up (none queued ahead), so added jobs go first and a stop starts no
    other job. Once ``should_stop()`` is true no job starts any more. Returns the
    results by job number (None for a job not run) and whether ``should_stop`` stopped it.
    """
    out: list[Any] = [None] * len(jobs)
    waiting = list(enumerate(jobs))

    def finished(j: int, result: Any) -> None:
        out[j] = result
        extras = on_result(j, result)
        waiting[:0] = [(len(out) + k, extra) for k, extra in enumerate(extras)]
        out.extend([None] * len(extras))

    def stopping() -> bool:
        return should_stop is not None and should_stop()

    if workers <= 1:
        while waiting:
            j, job = waiting.pop(0)
            finished(j, local(job))
            if stopping():
                return out, True
        return out, False
    pool = process_pool(workers, setup, *setup_args)
    try:
        pending: dict[Future, int] = {}
        stopped = False
        while waiting or pending:
            while waiting and len(pending) < workers and not stopped:
                j, job = waiting.pop(0)
                pending[pool.submit(remote, job)] = j
            if not pending:
                break
            done, _ = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
            for future in done:
                try:
                    result = future.result()
                except BrokenProcessPool:
                    raise InputError(
                        "a worker process died (killed by the system: out of memory?); "
                        "fewer --workers, or a smaller run, may fit"
                    ) from None
                finished(pending.pop(future), result)
            if not stopped and stopping():
                stopped = True
                waiting.clear()
                for future in list(pending):  # queued in the pool but not started: they never start
                    if future.cancel():
                        pending.pop(future)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return out, stopped
