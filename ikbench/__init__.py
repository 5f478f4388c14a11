"""ikbench: genetic-algorithm motion planning for a 4-DOF arm, checked by MuJoCo."""

import os
from typing import TYPE_CHECKING, Any

# MuJoCo picks its OpenGL backend when it is first imported: without a display, render
# headless through EGL (used only by `ikbench validate --render`).
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

if TYPE_CHECKING:
    from ikbench.arm import Arm

    __version__: str


def __getattr__(name: str) -> Any:
    # ``ikbench.Arm`` and ``ikbench.__version__`` on first use: importing the package (the
    # command line does) stays instant, so a Ctrl-C in the first moments reaches the command
    # line's own handler instead of interrupting an import.
    if name == "Arm":
        from ikbench.arm import Arm

        return Arm
    if name == "__version__":
        from importlib import metadata

        try:
            version = metadata.version("ikbench")  # the one place it is set: pyproject.toml
        except metadata.PackageNotFoundError:  # a source tree that was never installed
            version = "0+unknown"
        globals()["__version__"] = version
        return version
    raise AttributeError(f"module 'ikbench' has no attribute {name!r}")


__all__ = ["Arm", "__version__"]
