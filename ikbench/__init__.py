"""ikbench: genetic-algorithm motion planning for a 4-DOF arm, checked by MuJoCo."""

import os

# MuJoCo picks its OpenGL backend when it is first imported: without a display, render
# headless through EGL (used only by `ikbench validate --render`).
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from importlib import metadata as _metadata

from ikbench.arm import Arm

try:
    __version__ = _metadata.version("ikbench")  # the one place it is set: pyproject.toml
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["Arm", "__version__"]
