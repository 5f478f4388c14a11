"""A chain of hinge joints read from any MJCF model: batched kinematics, the effector site and its Jacobian,
and batched inverse dynamics by the recursive Newton-Euler algorithm (a first step of issue 34).

Every parameter comes from the compiled ``MjModel`` (body poses, hinge axes and anchors, masses, centres of
mass, inertias, gravity), as :mod:`ikbench.parameters` does for the 4-DOF arm. The dynamics are the rigid
bodies' alone: tau = M(q) qdd + C(q, qd) qd + g(q), with no armature, damping, springs, contacts or limit
forces (:func:`rigid_model` makes MuJoCo's model of the same dynamics, for :func:`mujoco.mj_inverse` to
check it). A model with a free, ball or slide joint, a body with more than one joint, tendons or equality
constraints is refused in one line. Bodies without a joint are welded to their parent (their mass and
inertia join it).

Arrays: configurations are the last axis, ``n`` joints in the model's order; a batch is any leading shape.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ikbench.errors import InputError

MAX_JOINTS = 64  # a chain's joints (the suite's family goes to 40)


def _rotation(quat: np.ndarray) -> np.ndarray:
    """The 3 x 3 rotation of a unit quaternion (w, x, y, z)."""
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=float))
    return out.reshape(3, 3)


def _axis_rotations(axis: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` by angles ``q`` ``(...)`` about the unit ``axis`` (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(q)[..., None, None], np.cos(q)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


@dataclass(frozen=True)
class Link:
    """One moving body of the chain: where it hangs from its parent and what it carries (its frame)."""

    parent: int  # index of the parent link, -1: the world
    offset: np.ndarray  # (3,) its frame's origin in the parent's frame at q = 0, m
    rotation: np.ndarray  # (3, 3) its frame's orientation in the parent's frame at q = 0
    anchor: np.ndarray  # (3,) the hinge's anchor in its own frame, m
    axis: np.ndarray  # (3,) the hinge's unit axis in its own frame
    mass: float  # kg, welded children included
    com: np.ndarray  # (3,) centre of mass in its own frame, m
    inertia: np.ndarray  # (3, 3) about the centre of mass, in its own frame, kg m^2


class Chain:
    """A tree of hinge joints from an MJCF model, with its effector site."""

    def __init__(self, model: mujoco.MjModel, effector: str = "effector") -> None:
        _refuse_unsupported(model)
        self.model = model
        self.gravity = np.array(model.opt.gravity, dtype=float)
        bodies = [b for b in range(1, model.nbody) if model.body_jntnum[b] == 1]
        self.names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.body_jntadr[b])) for b in bodies]
        self.lower = np.array([model.jnt_range[model.body_jntadr[b]][0] for b in bodies])
        self.upper = np.array([model.jnt_range[model.body_jntadr[b]][1] for b in bodies])
        index = {b: k for k, b in enumerate(bodies)}
        # each body's pose relative to the moving body (or the world) it is welded to
        mover, pose = {0: -1}, {0: (np.zeros(3), np.eye(3))}
        hung: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}  # a moving body: its parent link, its pose there
        for b in range(1, model.nbody):
            parent = int(model.body_parentid[b])
            p_off, p_rot = pose[parent] if parent not in index else (np.zeros(3), np.eye(3))
            offset = p_off + p_rot @ model.body_pos[b]
            rotation = p_rot @ _rotation(model.body_quat[b])
            if b in index:
                mover[b], pose[b] = index[b], (np.zeros(3), np.eye(3))
                hung[b] = (index[parent] if parent in index else mover[parent], offset, rotation)
            else:
                mover[b], pose[b] = (index[parent] if parent in index else mover[parent]), (offset, rotation)
        mass = np.zeros(len(bodies))
        first_moment = np.zeros((len(bodies), 3))
        second = np.zeros((len(bodies), 3, 3))  # inertia about each link frame's origin
        for b in range(1, model.nbody):
            k = mover[b]
            if k < 0:
                continue  # welded to the world: carried by nothing that moves
            off, rot = pose[b]
            c = off + rot @ model.body_ipos[b]
            principal = rot @ _rotation(model.body_iquat[b])
            inertia = principal @ np.diag(model.body_inertia[b]) @ principal.T
            m = float(model.body_mass[b])
            mass[k] += m
            first_moment[k] += m * c
            second[k] += inertia + m * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
        links = []
        for b in bodies:
            k = index[b]
            parent, offset, rotation = hung[b]
            j = int(model.body_jntadr[b])
            com = first_moment[k] / mass[k] if mass[k] > 0 else np.zeros(3)
            inertia_com = second[k] - mass[k] * (np.dot(com, com) * np.eye(3) - np.outer(com, com))
            axis = np.array(model.jnt_axis[j], dtype=float)
            links.append(
                Link(
                    parent,
                    offset,
                    rotation,
                    np.array(model.jnt_pos[j]),
                    axis / np.linalg.norm(axis),
                    mass[k],
                    com,
                    inertia_com,
                )
            )
        self.links = links
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, effector)
        if site < 0:
            raise InputError(f"the model has no site {effector!r} to be the effector")
        body = int(model.site_bodyid[site])
        self.effector_link = mover[body]
        off, rot = pose[body]
        self.effector_point = off + rot @ model.site_pos[site]  # in its link's frame, m

    @property
    def joints(self) -> int:
        """n, the number of hinge joints."""
        return len(self.links)

    @classmethod
    def from_xml(cls, xml: str, effector: str = "effector") -> Chain:
        """The chain of an MJCF document (InputError if MuJoCo refuses it)."""
        try:
            model = mujoco.MjModel.from_xml_string(xml)
        except ValueError as exc:
            raise InputError(f"MuJoCo refuses the model: {str(exc)[:300]}") from None
        return cls(model, effector)

    def frames(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each link frame's world rotation ``(..., n, 3, 3)`` and origin ``(..., n, 3)`` m at ``q`` ``(..., n)``."""
        q = np.asarray(q, dtype=float)
        rotations = np.empty((*q.shape, 3, 3))
        origins = np.empty((*q.shape, 3))
        for k, link in enumerate(self.links):
            turn = _axis_rotations(link.axis, q[..., k])  # about the anchor, in the link's own frame
            if link.parent < 0:
                r_parent, o_parent = np.eye(3), np.zeros(3)
            else:
                r_parent, o_parent = rotations[..., link.parent, :, :], origins[..., link.parent, :]
            r_fixed = r_parent @ link.rotation
            rotations[..., k, :, :] = r_fixed @ turn
            # the anchor is fixed under the turn: origin = o_p + R_p offset + R_f (anchor - turn anchor)
            shift = link.anchor - np.einsum("...ij,j->...i", turn, link.anchor)
            origins[..., k, :] = (
                o_parent
                + np.einsum("...ij,j->...i", r_parent, link.offset)
                + np.einsum("...ij,...j->...i", r_fixed, shift)
            )
        return rotations, origins

    def effector(self, q: np.ndarray) -> np.ndarray:
        """The effector site's world position ``(..., 3)`` m."""
        rotations, origins = self.frames(q)
        k = self.effector_link
        return origins[..., k, :] + np.einsum("...ij,j->...i", rotations[..., k, :, :], self.effector_point)

    def _ancestors(self, k: int) -> list[int]:
        out = []
        while k >= 0:
            out.append(k)
            k = self.links[k].parent
        return out[::-1]

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """d effector / dq ``(..., 3, n)``: a_k x (effector - anchor_k) for each joint the effector hangs from."""
        rotations, origins = self.frames(q)
        x = self.effector(q)
        out = np.zeros((*np.shape(q)[:-1], 3, self.joints))
        for k in self._ancestors(self.effector_link):
            axis = np.einsum("...ij,j->...i", rotations[..., k, :, :], self.links[k].axis)
            anchor = origins[..., k, :] + np.einsum("...ij,j->...i", rotations[..., k, :, :], self.links[k].anchor)
            out[..., :, k] = np.cross(axis, x - anchor)
        return out

    def torques(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Joint torques ``(..., n)`` N m of motions ``q, qd, qdd`` ``(..., n)`` (rad, rad/s, rad/s^2): recursive
        Newton-Euler in world coordinates, every sample of the batch at once."""
        q, qd, qdd = (np.asarray(a, dtype=float) for a in (q, qd, qdd))
        rotations, origins = self.frames(q)
        shape = q.shape[:-1]
        n = self.joints
        w = np.zeros((*shape, n, 3))
        wd = np.zeros((*shape, n, 3))
        acc = np.zeros((*shape, n, 3))  # linear acceleration of each link's anchor point
        anchors = np.zeros((*shape, n, 3))
        axes = np.zeros((*shape, n, 3))
        force = np.zeros((*shape, n, 3))
        moment = np.zeros((*shape, n, 3))  # about each link's centre of mass
        coms = np.zeros((*shape, n, 3))
        base = -self.gravity  # gravity as an upward acceleration of the world
        for k, link in enumerate(self.links):
            r = rotations[..., k, :, :]
            axes[..., k, :] = a = np.einsum("...ij,j->...i", r, link.axis)
            anchors[..., k, :] = anchor = origins[..., k, :] + np.einsum("...ij,j->...i", r, link.anchor)
            if link.parent < 0:
                w_p, wd_p, acc_p, anchor_p = np.zeros(3), np.zeros(3), base, anchor
            else:
                p = link.parent
                w_p, wd_p, acc_p, anchor_p = w[..., p, :], wd[..., p, :], acc[..., p, :], anchors[..., p, :]
            spin = a * qd[..., k, None]
            w[..., k, :] = w_p + spin
            wd[..., k, :] = wd_p + a * qdd[..., k, None] + np.cross(w_p, spin)
            lever = anchor - anchor_p
            acc[..., k, :] = acc_p + np.cross(wd_p, lever) + np.cross(w_p, np.cross(w_p, lever))
            coms[..., k, :] = c = origins[..., k, :] + np.einsum("...ij,j->...i", r, link.com)
            arm = c - anchor
            a_com = acc[..., k, :] + np.cross(wd[..., k, :], arm) + np.cross(w[..., k, :], np.cross(w[..., k, :], arm))
            force[..., k, :] = link.mass * a_com
            inertia = r @ link.inertia @ np.swapaxes(r, -1, -2)
            iw = np.einsum("...ij,...j->...i", inertia, w[..., k, :])
            moment[..., k, :] = np.einsum("...ij,...j->...i", inertia, wd[..., k, :]) + np.cross(w[..., k, :], iw)
        total_force = force.copy()
        total_moment = np.zeros_like(moment)  # about each link's anchor
        tau = np.zeros((*shape, n))
        for k in range(n - 1, -1, -1):
            total_moment[..., k, :] += moment[..., k, :] + np.cross(
                coms[..., k, :] - anchors[..., k, :], force[..., k, :]
            )
            tau[..., k] = np.einsum("...i,...i->...", axes[..., k, :], total_moment[..., k, :])
            p = self.links[k].parent
            if p >= 0:
                total_force[..., p, :] += total_force[..., k, :]
                total_moment[..., p, :] += total_moment[..., k, :] + np.cross(
                    anchors[..., k, :] - anchors[..., p, :], total_force[..., k, :]
                )
        return tau


def _refuse_unsupported(model: mujoco.MjModel) -> None:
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
    in the vertical x-z plane under gravity, hinges about y, limits +-170 degrees, an effector site at the tip."""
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
    return (
        f'<mujoco model="planar-{joints}"><compiler angle="degree" autolimits="true"/>'
        '<option gravity="0 0 -9.81"><flag contact="disable"/></option>'
        f"<worldbody>{body}</worldbody></mujoco>"
    )
