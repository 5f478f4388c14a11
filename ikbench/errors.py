"""The one exception the command line turns into exit code 2 (bad input), and the one-line messages for
the errors the system raises (a full disk, an occupied path, a rendering backend MuJoCo refuses)."""

from __future__ import annotations

import errno
import os


class InputError(ValueError):
    """Bad input from a user: the message names the value and what is allowed."""


def system_error(exc: OSError) -> str:
    """An OSError as one line naming the path: "no space left on the device for runs/x/run.mcap"."""
    where = f" for {exc.filename}" if exc.filename is not None else ""
    if exc.errno == errno.ENOSPC:
        return f"no space left on the device{where} (the files already complete are intact)"
    return f"{exc.strerror or exc}{where}"


def mujoco_gl_error() -> str:
    """Why MuJoCo refused to load: the value of MUJOCO_GL, and the ones it takes."""
    value = os.environ.get("MUJOCO_GL", "")
    return (
        f"MUJOCO_GL={value!r} is not a backend MuJoCo knows; use egl (headless), osmesa, glx or glfw, or leave it unset"
    )


def interrupted_import(exc: BaseException) -> bool:
    """Whether an ImportError is a Ctrl-C during an extension module's initialisation (pybind11
    modules such as mujoco's re-raise it as "initialization failed")."""
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, KeyboardInterrupt):
            return True
        seen = seen.__cause__ or seen.__context__
    return False
