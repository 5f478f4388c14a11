"""A forked child process that runs one task beside this process and dies with it.

:func:`forked` runs a task in a child now and waits for it later (a figure drawn on another
core); :func:`die_with_parent` is what every child of ikbench calls first, so that none outlives
the command that started it.
"""

from __future__ import annotations

import os
import pickle
import signal
import sys
from collections.abc import Callable
from typing import Any


def forked(task: Callable[[], Any]) -> Callable[[], Any]:
    """Start ``task()`` in a forked child now, beside this process's own work; the function returned waits
    for its result. Where there is no fork, or the child fails, that function runs ``task()`` here
    instead (so its own error is the one raised)."""
    if not hasattr(os, "fork"):
        return task
    read, write = os.pipe()
    pid = fork()
    if pid == 0:  # the child: never returns into the caller's code
        code = 1
        try:
            os.close(read)
            if die_with_parent():
                data = pickle.dumps((True, task()))
                with os.fdopen(write, "wb") as out:
                    out.write(data)
                code = 0
        finally:
            os._exit(code)
    os.close(write)

    def result() -> Any:
        try:
            with os.fdopen(read, "rb") as back:
                ok, value = pickle.load(back)
        except (EOFError, OSError, pickle.UnpicklingError):
            ok, value = False, None
        finally:
            os.waitpid(pid, 0)
        return value if ok else task()

    return result


def fork() -> int:
    """``os.fork()``, this process's output flushed first (or the child would write its buffers out again);
    the child leaves Ctrl-C to the parent and ends on SIGTERM."""
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    pid = os.fork()
    if pid == 0:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    return pid


def die_with_parent() -> bool:
    """Have this (child) process killed when its parent dies, even by kill -9 (Linux; elsewhere nothing is
    done); False if the parent has already died."""
    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
        return os.getppid() != 1  # re-parented: the parent died before the call
    return True
