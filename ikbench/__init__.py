"""ikbench: genetic-algorithm motion planning for a 4-DOF arm, checked by MuJoCo."""

import os

# MuJoCo picks its OpenGL backend when it is first imported: without a display, render
# headless through EGL (used only by `ikbench validate --render`).
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from ikbench.arm import Arm

__version__ = "0.1.0"

__all__ = ["Arm", "__version__"]
