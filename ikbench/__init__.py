"""ikbench: genetic-algorithm motion planning for a 4-DOF arm, checked by MuJoCo."""

from ikbench.arm import Arm

__version__ = "0.1.0"

__all__ = ["Arm", "__version__"]
