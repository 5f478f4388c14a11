"""The MJCF side of a chain (:mod:`ikbench.chain`): what a chain can hold, MuJoCo's model of the same
rigid-body dynamics for its check, and the planar chains' generator."""

from __future__ import annotations

import mujoco
import numpy as np

from ikbench.errors import InputError
from ikbench.model import MAX_JOINTS


def refuse_unsupported(model: mujoco.MjModel) -> None:
    """InputError naming what a chain cannot hold: other joints than hinges, a body with several joints,
    tendons, equality constraints, too many joints."""
    names = {0: "free", 1: "ball", 2: "slide", 3: "hinge"}
    for j in range(model.njnt):
        kind = int(model.jnt_type[j])
        if kind != mujoco.mjtJoint.mjJNT_HINGE:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"#{j}"
            raise InputError(f"joint {name} is a {names.get(kind, kind)} joint; a chain has hinge joints only")
    several = [b for b in range(model.nbody) if model.body_jntnum[b] > 1]
    if several:
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, several[0])
        raise InputError(f"body {name} has {model.body_jntnum[several[0]]} joints; a chain has one joint a body")
    if model.ntendon:
        raise InputError(f"the model has {model.ntendon} tendon(s); a chain has none")
    if model.neq:
        raise InputError(f"the model has {model.neq} equality constraint(s); a chain has none")
    if not 1 <= model.njnt <= MAX_JOINTS:
        raise InputError(f"a chain has 1 to {MAX_JOINTS} joints, the model has {model.njnt}")


def rigid_model(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of ``model`` whose inverse dynamics are the chain's: armature, damping, springs, friction loss,
    contacts and every constraint off (what :meth:`Chain.torques` computes, for mj_inverse to check)."""
    out = model.__copy__()
    out.dof_armature[:] = 0.0
    out.dof_damping[:] = 0.0
    out.dof_frictionloss[:] = 0.0
    out.jnt_stiffness[:] = 0.0
    bits = mujoco.mjtDisableBit
    for bit in (bits.mjDSBL_CONSTRAINT, bits.mjDSBL_SPRING, bits.mjDSBL_DAMPER, bits.mjDSBL_ACTUATION):
        out.opt.disableflags |= int(bit)
    return out


def planar_chain_xml(joints: int, length: float = 1.0, mass: float = 1.0) -> str:
    """An MJCF chain of ``joints`` uniform rods (total length ``length`` m, each of mass ``mass`` / joints kg)
    in the vertical x-z plane under gravity, hinges about -y, limits +-170 degrees, an effector site at the tip,
    a ``foot`` site (the floor drawn) below its reach; keyframes ``home`` (hanging straight down, at rest under
    gravity) and ``target`` (the first joint at -30 degrees, the others sharing a 120 degree curl upwards)."""
    if not 1 <= joints <= MAX_JOINTS:
        raise InputError(f"a planar chain has 1 to {MAX_JOINTS} joints, got {joints}")
    piece, m = length / joints, mass / joints
    body = f'<site name="effector" pos="{piece:.12g} 0 0"/>'
    for k in range(joints - 1, -1, -1):
        pos = "0 0 0" if k == 0 else f"{piece:.12g} 0 0"
        body = (
            f'<body name="link{k + 1}" pos="{pos}"><joint name="joint{k + 1}" axis="0 -1 0" range="-170 170"/>'
            f'<geom type="capsule" fromto="0 0 0 {piece:.12g} 0 0" size="0.01" mass="{m:.12g}"/>{body}</body>'
        )
    home = " ".join(["-90"] + ["0"] * (joints - 1))
    curl = " ".join(["-30"] + [f"{120.0 / (joints - 1):.12g}"] * (joints - 1)) if joints > 1 else "0"
    return (
        f'<mujoco model="planar-{joints}"><compiler angle="degree" autolimits="true"/>'
        '<option gravity="0 0 -9.81"><flag contact="disable"/></option>'
        f'<worldbody><site name="foot" pos="0 0 {-1.05 * length:.12g}"/>{body}</worldbody>'
        f'<keyframe><key name="home" qpos="{_radians(home)}"/><key name="target" qpos="{_radians(curl)}"/></keyframe>'
        "</mujoco>"
    )


def _radians(degrees: str) -> str:
    """A keyframe's qpos (MuJoCo reads a key's angles in radians, whatever the compiler's angle unit)."""
    return " ".join(f"{np.radians(float(d)):.17g}" for d in degrees.split())
