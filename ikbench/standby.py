"""A standby process: forked at once, it imports what a later task needs while this process goes on
with its own work (on another core), then runs that task when asked.

A run's figures need matplotlib, which takes longer to import than the default search runs: a
standby started before the run imports it beside the run, and draws once the log is closed
(:func:`plotting_standby`). This module imports nothing heavy itself (a plain fork and two
pipes), so a command that is refused a moment later has paid almost nothing for it.
"""

from __future__ import annotations

import contextlib
import gc
import os
import pickle
import signal
import time
from collections.abc import Callable, Iterator
from typing import Any

from ikbench.forking import die_with_parent, fork

_EXIT_WAIT_S = 5.0  # how long a standby that was given its task may take to exit before it is killed


class Standby:
    """One forked process that calls ``load()`` at once (which imports the task's module and returns the
    task), then runs ``task(*args)`` when :meth:`run` asks.

    A loader rather than the task itself, so that this process need not import what the standby does. Where
    there is no fork (or the process fails), :meth:`run` does the task here instead, so the
    result, or the task's own error, is the same either way. Use it as a context manager: leaving
    it ends the process (on Linux it also dies with this one)."""

    def __init__(self, load: Callable[[], Callable[..., Any]]) -> None:
        self.load = load
        self.pid: int | None = None
        self._to: int | None = None  # our ends of the two pipes
        self._from: int | None = None
        self._asked = False
        if not hasattr(os, "fork"):
            return
        down, up = os.pipe(), os.pipe()  # (read, write): to the standby, and back
        pid = fork()
        if pid == 0:  # the standby: never returns into the caller's code
            code = 1
            try:
                os.close(down[1])
                os.close(up[0])
                _stand_by(down[0], up[1], load)
                code = 0
            finally:
                os._exit(code)
        os.close(down[0])
        os.close(up[1])
        self.pid, self._to, self._from = pid, down[1], up[0]

    def run(self, *args: Any) -> Any:
        """``task(*args)``: by the standby process if it is there and sound, else in this one."""
        return self.ask(*args)()

    def ask(self, *args: Any) -> Callable[[], Any]:
        """Hand ``task(*args)`` to the standby process now; the function returned waits for its result (or,
        if the standby is not there or fails, runs the task here), so this process can go on meanwhile."""

        def here() -> Any:
            return self.load()(*args)

        if self._to is None or self._from is None:
            return here
        self._asked = True
        try:
            with os.fdopen(self._to, "wb") as out:
                self._to = None
                pickle.dump(args, out)
        except OSError:
            self.close()
            return here

        def answer() -> Any:
            try:
                if self._from is not None:
                    with os.fdopen(self._from, "rb") as back:
                        self._from = None
                        ok, result = pickle.load(back)
                    if ok:
                        return result
            except (EOFError, OSError, pickle.UnpicklingError):
                pass
            finally:
                self.close()
            return here()

        return answer

    def close(self) -> None:
        """End the standby process: at once if it was given no task (a refused or failed run must not wait
        for its imports), else once it has exited."""
        for fd in (self._to, self._from):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._to = self._from = None
        if self.pid is None:
            return
        pid, self.pid = self.pid, None
        if not self._asked:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        deadline = time.monotonic() + _EXIT_WAIT_S
        while True:
            done, _ = os.waitpid(pid, os.WNOHANG)
            if done or time.monotonic() > deadline:
                break
            time.sleep(0.002)
        if not done:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)

    def __enter__(self) -> Standby:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def plotting_standby() -> Standby:
    """A standby that readies the plotting now and draws a run's figures later: ``run(figures, out_dir,
    split)`` is :func:`ikbench.plot.draw_figures` (the figures read from the log by this process,
    :func:`ikbench.figures.run_figures`, so that the standby imports matplotlib alone)."""
    return Standby(_figure_drawer)


def _figure_drawer() -> Callable[..., Any]:
    """:func:`ikbench.plot.draw_figures`, imported (matplotlib with it) by whoever calls this."""
    from ikbench.plot import draw_figures

    return draw_figures


@contextlib.contextmanager
def plotting_beside(figures: bool | Standby) -> Iterator[Standby | None]:
    """The standby to draw a command's figures: ``figures`` itself if it is one (started earlier, so that it
    imported beside more of the work), a new :func:`plotting_standby` if True, None for no figures."""
    if isinstance(figures, Standby):
        with figures:
            yield figures
    elif figures:
        with plotting_standby() as painter:
            yield painter
    else:
        yield None


@contextlib.contextmanager
def importing() -> Iterator[None]:
    """The garbage collector off while modules are imported (as it was, after): an import makes hundreds of
    thousands of objects and no garbage, and the collections they set off cost 5-10% of its time here."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _stand_by(down: int, up: int, load: Callable[[], Callable[..., Any]]) -> None:
    """The standby process (forked by :func:`~ikbench.forking.fork`): die with the parent, import, then read one task's
    arguments and reply (ok, result); (False, None) if the task failed, so the parent runs it for its
    own error."""
    if not die_with_parent():
        return
    reply: tuple[bool, Any] = (False, None)
    try:
        with importing():
            run = load()
        with os.fdopen(down, "rb") as asked:
            args = pickle.load(asked)
        reply = (True, run(*args))
    except BaseException:  # whatever failed, the parent does the task itself
        reply = (False, None)
    try:
        data = pickle.dumps(reply)
    except Exception:  # a result that does not pickle: the parent does the task itself
        data = pickle.dumps((False, None))
    with contextlib.suppress(OSError), os.fdopen(up, "wb") as out:
        out.write(data)
