"""The arm's physical parameters, read from the compiled MuJoCo model (the single source of them).

:func:`read_parameters` checks that the model has the structure the closed-form dynamics of
:mod:`ikbench.arm` assume (four hinge joints: the first about z, the others parallel; inertias
diagonal in the link frames; centres of mass on the link axes) and returns the lengths, masses,
centres of mass, inertias, joint limits and gravity, SI units.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ikbench.model import body_inertia

if TYPE_CHECKING:
    import mujoco

LINK_BODIES = ("link1", "link2", "link3", "link4")
JOINTS = ("joint1", "joint2", "joint3", "joint4")
POINT_SITES = ("foot", "shoulder", "elbow", "wrist", "effector")
_STRUCTURE_TOL = 1e-9


@dataclass(frozen=True)
class ArmParameters:
    """Physical parameters of the arm, SI units, as read from a MuJoCo model."""

    lengths: np.ndarray  # (4,) m: L1 (base, foot to shoulder), L2, L3, L4
    masses: np.ndarray  # (4,) kg per link
    com: np.ndarray  # (4,) m: centre of mass along links 2-4 from their proximal joint
    # (link 1: distance below the shoulder)
    inertia_axial: np.ndarray  # (4,) kg m^2 about each link's own axis, through its COM
    inertia_joint: np.ndarray  # (4,) kg m^2 about an axis through the COM parallel to the
    # link's joint axis (link 1: the vertical axis itself)
    inertia_other: np.ndarray  # (4,) kg m^2 about the third principal axis
    lower: np.ndarray  # (4,) rad joint limits
    upper: np.ndarray  # (4,) rad
    gravity: float  # m/s^2 along -z


def read_parameters(model: mujoco.MjModel) -> ArmParameters:
    """Read lengths, masses, inertias, limits and gravity from a compiled model.

    Checks that the model has the structure the analytic model assumes (joint axes,
    centres of mass on the link axes, principal axes along the link frames); raises
    ValueError saying what differs.
    """
    import mujoco

    def named(kind: mujoco.mjtObj, name: str) -> int:
        i = mujoco.mj_name2id(model, kind, name)
        if i < 0:
            raise ValueError(f"model: no {kind.name.removeprefix('mjOBJ_').lower()} named {name!r}")
        return i

    bodies = [named(mujoco.mjtObj.mjOBJ_BODY, b) for b in LINK_BODIES]
    joints = [named(mujoco.mjtObj.mjOBJ_JOINT, j) for j in JOINTS]
    sites = [named(mujoco.mjtObj.mjOBJ_SITE, s) for s in POINT_SITES]
    if model.nq != 4 or model.nv != 4:
        raise ValueError(f"model: expected 4 hinge joints, got nq={model.nq}, nv={model.nv}")
    axes = [(0, 0, 1), (0, -1, 0), (0, -1, 0), (0, -1, 0)]
    for j, axis in zip(joints, axes, strict=True):
        if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE or not np.allclose(model.jnt_axis[j], axis):
            raise ValueError(f"model: joint {JOINTS[joints.index(j)]} must be a hinge about {axis}")
    if not np.allclose(model.opt.gravity[:2], 0.0) or model.opt.gravity[2] >= 0:
        raise ValueError(f"model: gravity must point along -z, got {model.opt.gravity.tolist()}")

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    points = data.site_xpos[sites]
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)

    masses, com, axial, joint_axis, other = [], [], [], [], []
    for k, b in enumerate(bodies):
        inertia = body_inertia(model, b)
        ipos = model.body_ipos[b]
        off_diagonal = inertia - np.diag(np.diag(inertia))
        if np.abs(off_diagonal).max() > _STRUCTURE_TOL:
            raise ValueError(f"model: {LINK_BODIES[k]} inertia must be diagonal in the link frame")
        if k == 0:
            if np.abs(ipos[:2]).max() > _STRUCTURE_TOL:
                raise ValueError("model: link1 centre of mass must lie on the vertical axis")
            com.append(-ipos[2])
            axial.append(inertia[2, 2])
            joint_axis.append(inertia[2, 2])
            other.append(inertia[0, 0])
        else:
            if np.abs(ipos[1:]).max() > _STRUCTURE_TOL:
                raise ValueError(f"model: {LINK_BODIES[k]} centre of mass must lie on the link axis (x)")
            com.append(ipos[0])
            axial.append(inertia[0, 0])
            joint_axis.append(inertia[1, 1])
            other.append(inertia[2, 2])
        masses.append(model.body_mass[b])

    return ArmParameters(
        lengths=lengths,
        masses=np.array(masses),
        com=np.array(com),
        inertia_axial=np.array(axial),
        inertia_joint=np.array(joint_axis),
        inertia_other=np.array(other),
        lower=model.jnt_range[joints, 0].copy(),
        upper=model.jnt_range[joints, 1].copy(),
        gravity=float(-model.opt.gravity[2]),
    )
