"""Local worker processes: a pool whose workers die with the main process and leave Ctrl-C and
SIGTERM to it (the main process decides what stopping means), and the one scheduler that hands them
jobs (:func:`schedule`): the sweep's and the suite's runs and the optimiser's refinements; and the
same runs on a Dask cluster (:func:`run_on_dask`)."""

from __future__ import annotations

import multiprocessing
import os
import re
import signal
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

from threadpoolctl import threadpool_limits

from ikbench.errors import InputError
from ikbench.forking import die_with_parent

_halted: Any = None  # in a worker: its pool's stop flag (a multiprocessing Event), from worker_init


class NotStarted:
    """What a worker gives back for a job it was handed after its pool was stopped: the job never ran."""


def worker_init(halt: Any = None, setup: Callable[..., None] | None = None, *args: Any) -> None:
    """A worker process: dies with the main process (Linux, even on kill -9), ignores SIGINT and
    SIGTERM, runs BLAS on one thread, and starts no job once ``halt`` (its pool's Event) is set; then
    ``setup(*args)`` if given (per-process state)."""
    global _halted
    _halted = halt
    # Each worker is one of the cores: BLAS threads of its own would spin on the others'
    # (measured: 2 workers with 2 OpenBLAS threads each ran the optimiser 5x slower than with 1).
    threadpool_limits(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if not die_with_parent():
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


def process_pool(
    workers: int, halt: Any = None, setup: Callable[..., None] | None = None, *args: Any
) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes started by :func:`worker_init`, which start no job once ``halt`` (a
    ``multiprocessing.Event``) is set (the platform's default start: a fork on Linux, which costs
    milliseconds; elsewhere ``setup`` and ``args`` must pickle)."""
    return ProcessPoolExecutor(max_workers=workers, initializer=worker_init, initargs=(halt, setup, *args))


def halted() -> bool:
    """In a worker: whether its pool was asked to stop (a job in progress may end early); else False."""
    return _halted is not None and _halted.is_set()


def unless_halted(remote: Callable[[Any], Any], job: Any) -> Any:
    """``remote(job)`` in a worker, or :class:`NotStarted` if its pool was stopped before the job began."""
    if _halted is not None and _halted.is_set():
        return NotStarted()
    return remote(job)


# Jobs handed to each worker beyond the one it runs: a worker that finishes starts the next at once,
# without waiting for this process to wake and hand it one (beside a busy process, that wait made the
# optimiser's refinements about 9% slower: 3.39 s against 3.12 s, means of four on 2 cores).
AHEAD = 1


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
    add, numbered on from the last; they run before the jobs still waiting (after the :data:`AHEAD`
    per worker already handed out). Once ``should_stop()`` is true no job starts any more: the
    workers start none of those handed to them (:func:`unless_halted`). Returns the results by job
    number (None for a job not run) and whether ``should_stop`` stopped it.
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
    halt = multiprocessing.Event()
    pool = process_pool(workers, halt, setup, *setup_args)
    try:
        pending: dict[Future, int] = {}
        stopped = False
        while waiting or pending:
            while waiting and len(pending) < (1 + AHEAD) * workers and not stopped:
                j, job = waiting.pop(0)
                pending[pool.submit(unless_halted, remote, job)] = j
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
                j = pending.pop(future)
                if not isinstance(result, NotStarted):
                    finished(j, result)
            if not stopped and stopping():
                stopped = True
                halt.set()  # the jobs handed to the workers do not start
                waiting.clear()
                for future in list(pending):  # queued in the pool but not started: they never start
                    if future.cancel():
                        pending.pop(future)
    finally:
        halt.set()  # an exception here (a second Ctrl-C): the jobs in progress end at their next check
        pool.shutdown(wait=True, cancel_futures=True)
    return out, stopped


_ADDRESS = re.compile(r"(tcp|tls|ucx|ws|wss)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9.-]+):[0-9]{1,5}")


def check_scheduler(scheduler: str) -> str:
    """``scheduler`` when it is a Dask scheduler's address; InputError otherwise (checked before any work)."""
    if not isinstance(scheduler, str) or not _ADDRESS.fullmatch(scheduler):
        raise InputError(
            f"--scheduler {str(scheduler)[:80]!r} is not a Dask scheduler address; expected tcp://HOST:PORT "
            "(e.g. tcp://127.0.0.1:8786)"
        )
    return scheduler


DASK_LOG_NAME = "dask.log"
_DASK_LOGGERS = ("distributed", "tornado", "asyncio")


@contextmanager
def _dask_logs_to(path: Path | None) -> Iterator[None]:
    """Within the block, Dask's own log records (a lost scheduler's tracebacks, a failed task's) go to
    ``path`` (None: nowhere), not to the terminal, where ikbench says what happened in one line."""
    import logging

    saved = []
    handler = logging.FileHandler(path, delay=True) if path is not None else logging.NullHandler()
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    for name in _DASK_LOGGERS:
        logger = logging.getLogger(name)
        saved.append((logger, list(logger.handlers), logger.propagate))
        logger.handlers = [handler]
        logger.propagate = False
    try:
        yield
    finally:
        for logger, handlers, propagate in saved:
            logger.handlers, logger.propagate = handlers, propagate
        handler.close()


def run_on_dask(
    tasks: list[tuple[int, tuple]],
    function: Callable[..., Any],
    scheduler: str,
    should_stop: Callable[[], bool],
    on_result: Callable[[int, Any], Any],
    log: Path | None = None,
) -> None:
    """``function(*args)`` of each task ``(index, args)`` on the Dask cluster at ``scheduler`` (top level
    and picklable, with picklable arguments); ``on_result(index, result)`` sees each as it completes.

    Once ``should_stop()`` is true the futures not done are cancelled. InputError for an address that
    is not one, a scheduler out of reach or lost, and failed tasks (a re-run resumes); Dask's own log
    records (its tracebacks) go to ``log``, not to the terminal.
    """
    with _dask_logs_to(log):
        try:
            from distributed import Client
            from distributed import as_completed as dask_completed
        except ImportError:
            raise InputError("--scheduler needs Dask: pip install 'ikbench[dask]'") from None
        check_scheduler(scheduler)
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, ValueError, TypeError) as exc:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {str(exc)[:300]}") from None
        with client:
            futures = [client.submit(function, *args, pure=False) for _, args in tasks]
            index = {f.key: i for (i, _), f in zip(tasks, futures, strict=True)}
            done_keys = set()
            failed = []
            try:
                for future in dask_completed(futures):
                    done_keys.add(future.key)
                    if future.status == "finished":
                        on_result(index[future.key], future.result())
                    else:
                        failed.append(index[future.key])
                    if should_stop():
                        client.cancel([f for f in futures if f.key not in done_keys])
                        break
            except OSError as exc:  # the scheduler went away: what completed is kept, the rest re-runs on a resume
                raise InputError(
                    f"lost the Dask scheduler at {scheduler} ({str(exc)[:200]}); re-run to resume{_see(log)}"
                ) from None
            if failed:
                detail = ""
                with suppress(Exception):  # a cancelled or lost future has no exception to show
                    first = futures[[i for i, _ in tasks].index(failed[0])].exception(timeout=5)
                    detail = f": {type(first).__name__}: {str(first)[:200]}"
                raise InputError(
                    f"{len(failed)} run(s) failed on the Dask cluster (the first: run {failed[0]}{detail}); "
                    f"re-run to resume{_see(log)}"
                )


def _see(log: Path | None) -> str:
    return f" (Dask's log: {log})" if log is not None and log.exists() else ""
