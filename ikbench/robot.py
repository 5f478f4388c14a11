"""Which arm a run is on: the ``model`` setting (a shipped name or an MJCF file) made into an arm.

``arm4dof`` (the default) is the report's arm in closed form (:class:`~ikbench.arm.Arm`, the fast path);
every other model is a :class:`~ikbench.chain.Chain` read from its MJCF, which offers the same methods.
A chain's effector is its site ``effector``, else ``attachment_site`` (MuJoCo Menagerie's name:
:data:`~ikbench.model.EFFECTOR_SITES`); its name
is the shipped one or the file's base name.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ikbench.arm import Arm
from ikbench.model import SHIPPED_ARMS

if TYPE_CHECKING:
    from typing import TypeAlias

    from ikbench.chain import Chain

    AnyArm: TypeAlias = Arm | Chain

DEFAULT_MODEL = "arm4dof"
MODEL_CHOICES = f"{', '.join(SHIPPED_ARMS)}, planar-N (N = 1 to 64) or an MJCF file (.xml)"


def side_headings(arm: AnyArm, q: np.ndarray, target: np.ndarray) -> np.ndarray:
    """For each configuration of ``q`` ``(K, n)``, the heading (rad from x) of the vertical plane a side view
    looks across: the 4-DOF arm's own plane (its base angle theta_1); a chain's, the plane through its target."""
    if arm.closed_form:
        return np.asarray(q[:, 0], dtype=float)
    return np.full(len(q), float(np.arctan2(target[1], target[0])))


def load_arm(model: str = DEFAULT_MODEL) -> AnyArm:
    """The arm of a ``model`` setting: ``arm4dof`` (closed form), ``panda``, ``ur5e``, ``planar-N``, or the
    path of an MJCF file (``.xml``); InputError naming the choices otherwise."""
    from ikbench.chain import Chain
    from ikbench.files import read_text

    if model == DEFAULT_MODEL:
        return Arm.load()
    if not model.endswith(".xml"):
        return Chain.shipped(model)  # InputError naming the shipped arms
    text = read_text(Path(model), "model file")
    return Chain.from_xml(text, None, Path(model).name)


def arm_from_xml(xml: str, model: str = DEFAULT_MODEL) -> AnyArm:
    """The arm of MJCF text (a run log's attached model, a worker's copy) set as ``model`` (a setting or an
    arm's name: the closed form for ``arm4dof``; a file's name is its base name)."""
    from ikbench.chain import Chain

    if model == DEFAULT_MODEL:
        return Arm.from_xml(xml)
    return Chain.from_xml(xml, None, Path(model).name)
