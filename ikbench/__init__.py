"""ikbench: genetic-algorithm motion planning for a 4-DOF arm, checked by MuJoCo."""

import os

# MuJoCo picks its OpenGL backend when it is first imported: without a display, render
# headless through EGL (used only by `ikbench validate --render`).
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from importlib import metadata as _metadata
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ikbench.arm import Arm


def __getattr__(name: str) -> Any:
    # ``ikbench.Arm`` on first use: importing the package (e.g. the command line) stays fast,
    # so Ctrl-C in the first moments reaches the command line's own handler.
    if name == "Arm":
        from ikbench.arm import Arm

        return Arm
    raise AttributeError(f"module 'ikbench' has no attribute {name!r}")


try:
    __version__ = _metadata.version("ikbench")  # the one place it is set: pyproject.toml
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["Arm", "__version__"]
