"""A chain of hinge joints read from any MJCF model: batched kinematics, the effector site and its Jacobian,
and batched inverse dynamics by the recursive Newton-Euler algorithm (a first step of issue 34).

Every parameter comes from the compiled ``MjModel`` (body poses, hinge axes and anchors, masses, centres of
mass, inertias, gravity), as :mod:`ikbench.parameters` does for the 4-DOF arm. The dynamics are the rigid
bodies' alone: tau = M(q) qdd + C(q, qd) qd + g(q), with no armature, damping, springs, contacts or limit
forces (:func:`ikbench.mjcf.rigid_model` makes MuJoCo's model of the same dynamics, for :func:`mujoco.mj_inverse` to
check it). A model with a free, ball or slide joint, a body with more than one joint, tendons or equality
constraints is refused in one line. Bodies without a joint are welded to their parent (their mass and
inertia join it).

Arrays: configurations are the last axis, ``n`` joints in the model's order; a batch is any leading shape.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np

from ikbench.errors import InputError
from ikbench.mjcf import planar_chain_xml, refuse_unsupported
from ikbench.model import body_inertia, effector_site, rotation_of


def _cross_matrix(axis: np.ndarray) -> np.ndarray:
    """K with K v = axis x v."""
    return np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])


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

    closed_form = False  # the 4-DOF arm's :class:`~ikbench.arm.Arm` is the closed-form one

    def __init__(self, model: mujoco.MjModel, effector: str | None = "effector", xml: str = "", name: str = "") -> None:
        refuse_unsupported(model)
        self.model = model
        self.xml = xml  # the MJCF text it was compiled from (a run log attaches it)
        self.name = name or "chain"  # the shipped name or the file's, for messages and logs
        self.gravity = np.array(model.opt.gravity, dtype=float)
        bodies = [b for b in range(1, model.nbody) if model.body_jntnum[b] == 1]
        # a hinge without limits turns over one revolution, [-pi, pi] (MuJoCo ignores its range)
        ranges = [model.jnt_range[j] if model.jnt_limited[j] else (-np.pi, np.pi) for j in model.body_jntadr[bodies]]
        self.lower = np.array([float(r[0]) for r in ranges])
        self.upper = np.array([float(r[1]) for r in ranges])
        index = {b: k for k, b in enumerate(bodies)}
        # each body's link (-1: the world) and its pose in that link's frame (a moving body's own: identity)
        mover, pose = {0: -1}, {0: (np.zeros(3), np.eye(3))}
        hung: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}  # a moving body: its parent link, its pose there
        for b in range(1, model.nbody):
            parent = int(model.body_parentid[b])
            p_off, p_rot = pose[parent]
            offset = p_off + p_rot @ model.body_pos[b]
            rotation = p_rot @ rotation_of(model.body_quat[b])
            if b in index:
                mover[b], pose[b] = index[b], (np.zeros(3), np.eye(3))
                hung[b] = (mover[parent], offset, rotation)
            else:
                mover[b], pose[b] = mover[parent], (offset, rotation)
        mass = np.zeros(len(bodies))
        first_moment = np.zeros((len(bodies), 3))
        second = np.zeros((len(bodies), 3, 3))  # inertia about each link frame's origin
        for b in range(1, model.nbody):
            k = mover[b]
            if k < 0:
                continue  # welded to the world: carried by nothing that moves
            off, rot = pose[b]
            c = off + rot @ model.body_ipos[b]
            inertia = rot @ body_inertia(model, b) @ rot.T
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
        # the constants of the dynamics (each link's frame, about its anchor): the lever from the parent's
        # anchor to this one's (fixed in the parent's frame) and the centre of mass from the anchor
        self._lever = [
            (link.offset + link.rotation @ link.anchor - (links[link.parent].anchor if link.parent >= 0 else 0.0))[
                :, None
            ]
            for link in links
        ]
        self._rho = [(link.com - link.anchor)[:, None] for link in links]
        # each hinge's rotation in its parent's frame is fixed + S sin q + C (1 - cos q): S and C; and as the
        # anchor stays where it is, the link's origin moves in the parent's frame by -(S a) sin q - (C a) (1 - cos q)
        crosses = [_cross_matrix(link.axis) for link in links]
        # a cross product by a link's constant (its lever, its centre of mass, its axis) as one 3 x 3 product:
        # c x v = C v and v x c = C^T v (a few times fewer numpy calls than a general cross product)
        self._lever_x = [_cross_matrix(lever[:, 0]) for lever in self._lever]
        self._rho_x = [_cross_matrix(rho[:, 0]) for rho in self._rho]
        self._axis_x = crosses
        self._turns = [(link.rotation @ k, link.rotation @ k @ k) for link, k in zip(links, crosses, strict=True)]
        self._shifts = [
            (-(s @ link.anchor)[:, None], -(c @ link.anchor)[:, None])
            for link, (s, c) in zip(links, self._turns, strict=True)
        ]
        if effector is None:  # the first of the usual names
            try:
                site = effector_site(model)
            except ValueError as exc:
                raise InputError(f"{self.name}: {exc}") from None
            effector = str(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, site))
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, effector)
        if site < 0:
            raise InputError(f"the model has no site {effector!r} to be the effector")
        body = int(model.site_bodyid[site])
        self.effector_link = mover[body]
        off, rot = pose[body]
        self.effector_point = off + rot @ model.site_pos[site]  # in its link's frame, m
        # where each link's "end" is, for the simple energy (20): its first child's anchor, the effector on the
        # effector's link, a leaf's centre of mass (in the link's frame)
        ends = [link.com for link in links]
        for k in range(len(links) - 1, -1, -1):
            p = links[k].parent
            if p >= 0:
                ends[p] = links[k].offset + links[k].rotation @ links[k].anchor
        ends[self.effector_link] = self.effector_point
        self._ends = [e[:, None] for e in ends]
        self.masses = np.array([link.mass for link in links])
        root = [k for k, link in enumerate(links) if link.parent < 0]
        self.base = links[root[0]].offset + links[root[0]].rotation @ links[root[0]].anchor  # first anchor, world m
        path = self._ancestors(self.effector_link)
        self.reach = float(
            sum(np.linalg.norm(self._lever[k]) for k in path[1:])
            + np.linalg.norm(self.effector_point - links[path[-1]].anchor)
        )  # m from the first anchor: no configuration puts the effector farther

    @property
    def joints(self) -> int:
        """n, the number of hinge joints."""
        return len(self.links)

    @classmethod
    def shipped(cls, name: str) -> Chain:
        """A shipped arm by name: ``arm4dof``, ``panda``, ``ur5e`` (MuJoCo Menagerie's), or ``planar-N``
        (N = 1 .. 64 rods in the vertical plane); InputError naming the choices otherwise."""
        from ikbench.model import SHIPPED_ARMS, default_model_path

        if name in SHIPPED_ARMS:
            return cls.from_xml(default_model_path(f"{name}.xml").read_text(), None, name)
        joints = name.removeprefix("planar-")
        if name.startswith("planar-") and joints.isascii() and joints.isdigit() and len(joints) <= 2:
            return cls.from_xml(planar_chain_xml(int(joints)), name=name)
        raise InputError(
            f"no shipped arm {name[:40]!r}; the shipped: {', '.join(SHIPPED_ARMS)}, planar-N (N = 1 to 64)"
        )

    @classmethod
    def from_xml(cls, xml: str, effector: str | None = "effector", name: str = "") -> Chain:
        """The chain of an MJCF document (InputError if MuJoCo refuses it)."""
        try:
            model = mujoco.MjModel.from_xml_string(xml)
        except ValueError as exc:
            raise InputError(f"MuJoCo refuses the model: {str(exc)[:300]}") from None
        return cls(model, effector, xml, name)

    # The batch is the last axis inside (vectors (3, B), rotations (3, 3, B)): each product below is a few
    # whole-batch operations on contiguous rows, where (B, 3, 3) arrays would spend the time on their tiny
    # last axes (measured on 60,000 samples of the Panda: 9.4 us a sample that way).
    def _frames(self, q: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Each link's world rotation ``(3, 3, B)`` and origin ``(3, B)`` for ``q`` ``(n, B)``."""
        rotations: list[np.ndarray] = []
        origins: list[np.ndarray] = []
        sines, versines = np.sin(q), 1.0 - np.cos(q)
        for k, link in enumerate(self.links):
            s, c1 = sines[k], versines[k]
            local = self._local(k, s, c1)
            shift_s, shift_c = self._shifts[k]
            hinge = shift_s * s + shift_c * c1  # (3, B)
            if link.parent < 0:
                rotations.append(local)
                origins.append(link.offset[:, None] + hinge)
            else:
                r_p, o_p = rotations[link.parent], origins[link.parent]
                rotations.append(np.einsum("ikb,kjb->ijb", r_p, local))
                origins.append(o_p + _apply(r_p, link.offset[:, None] + hinge))
        return rotations, origins

    def effector(self, q: np.ndarray) -> np.ndarray:
        """The effector site's world position ``(..., 3)`` m."""
        q = np.asarray(q, dtype=float)
        rotations, origins = self._frames(q.reshape(-1, q.shape[-1]).T)
        k = self.effector_link
        x = origins[k] + _apply(rotations[k], self.effector_point[:, None])
        return x.T.reshape(*q.shape[:-1], 3)

    def _ancestors(self, k: int) -> list[int]:
        out = []
        while k >= 0:
            out.append(k)
            k = self.links[k].parent
        return out[::-1]

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """d effector / dq ``(..., 3, n)``: a_k x (effector - anchor_k) for each joint the effector hangs from."""
        return self.effector_and_jacobian(q)[1]

    def effector_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The effector ``(..., 3)`` m and its Jacobian ``(..., 3, n)``, from one pass over the frames."""
        q = np.asarray(q, dtype=float)
        flat = q.reshape(-1, q.shape[-1]).T
        rotations, origins = self._frames(flat)
        k_eff = self.effector_link
        x = origins[k_eff] + _apply(rotations[k_eff], self.effector_point[:, None])
        out = np.zeros((3, self.joints, flat.shape[1]))
        for k in self._ancestors(k_eff):
            axis = _apply(rotations[k], self.links[k].axis[:, None])
            anchor = origins[k] + _apply(rotations[k], self.links[k].anchor[:, None])
            out[:, k] = _cross(axis, x - anchor)
        return x.T.reshape(*q.shape[:-1], 3), out.transpose(2, 0, 1).reshape(*q.shape[:-1], 3, self.joints)

    # -- what every arm offers (as :class:`~ikbench.arm.Arm` does): the runs' inner loops call these ----------
    def effector_unchecked(self, q: np.ndarray) -> np.ndarray:
        """:meth:`effector` (the name the runs' inner loops call on any arm)."""
        return self.effector(q)

    def effector_jacobian(self, q: np.ndarray) -> np.ndarray:
        """:meth:`jacobian` (the name the runs' inner loops call on any arm)."""
        return self.jacobian(q)

    def torques_unchecked(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """:meth:`torques` (the name the runs' inner loops call on any arm)."""
        return self.torques(q, qd, qdd)

    def _anchors(self, rotations: list[np.ndarray], origins: list[np.ndarray]) -> list[np.ndarray]:
        return [o + _apply(r, link.anchor[:, None]) for link, r, o in zip(self.links, rotations, origins, strict=True)]

    def joint_positions(self, q: object) -> np.ndarray:
        """Each hinge's anchor, then the effector, in the world (m): ``(..., n)`` -> ``(..., n + 1, 3)``."""
        q = np.asarray(q, dtype=float)
        rotations, origins = self._frames(q.reshape(-1, q.shape[-1]).T)
        k = self.effector_link
        points = [*self._anchors(rotations, origins), origins[k] + _apply(rotations[k], self.effector_point[:, None])]
        return np.stack(points).transpose(2, 0, 1).reshape(*q.shape[:-1], len(points), 3)

    def speeds_squared(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The squared speed (m^2/s^2) of each link's end (its child's anchor, the effector, a leaf's centre of
        mass): ``(..., n)`` -> ``(..., n)``, the world's velocities carried out from the base."""
        shape = np.shape(q)
        q2, qd2 = (np.asarray(a, dtype=float).reshape(-1, shape[-1]).T for a in (q, qd))
        rotations, origins = self._frames(q2)
        anchors = self._anchors(rotations, origins)
        spin: list[np.ndarray] = []
        speed: list[np.ndarray] = []  # of each anchor
        out = np.empty_like(q2)
        for k, link in enumerate(self.links):
            axis = _apply(rotations[k], link.axis[:, None])
            if link.parent < 0:
                v = np.zeros_like(axis)
                w = axis * qd2[k]
            else:
                p = link.parent
                v = speed[p] + _cross(spin[p], anchors[k] - anchors[p])
                w = spin[p] + axis * qd2[k]
            spin.append(w)
            speed.append(v)
            end = origins[k] + _apply(rotations[k], self._ends[k])
            v_end = v + _cross(w, end - anchors[k])
            out[k] = (v_end * v_end).sum(axis=0)
        return out.T.reshape(shape)

    def simple_energy_unchecked(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The simple energy (20) of trajectories ``(..., N, n)``: sum over samples and links of
        m_k |v_k(t_j+1)^2 - v_k(t_j)^2|, v_k the speed of link k's end (on the 4-DOF arm: the elbow, wrist and
        effector, as :meth:`ikbench.arm.Arm.simple_energy`; the first link's end, the shoulder, stays put)."""
        v2 = self.speeds_squared(q, qd)
        return (np.abs(np.diff(v2, axis=-2)) @ self.masses).sum(-1)

    def home_target(self) -> np.ndarray:
        """A default target (m) the arm reaches: the effector at the keyframe ``target`` if the model has one,
        else at the middle of the joint ranges."""
        key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, "target")
        q = self.model.key_qpos[key] if key >= 0 else 0.5 * (self.lower + self.upper)
        return self.effector(np.clip(np.asarray(q, dtype=float), self.lower, self.upper))

    @cached_property
    def moving_directions(self) -> np.ndarray:
        """The world axes (0: x, 1: y, 2: z) the effector moves along: all three, or a planar chain's two (the
        Jacobian's rows not zero at some of 16 seeded configurations within the limits)."""
        probe = np.random.default_rng(0).uniform(
            np.maximum(self.lower, -np.pi), np.minimum(self.upper, np.pi), (16, self.joints)
        )
        return np.flatnonzero(np.abs(self.jacobian(probe)).max(axis=(0, 2)) > 1e-12)

    def final_fixed(self, target: np.ndarray, start: np.ndarray) -> dict[int, float]:
        """Joints whose final angle a target fixes (the 4-DOF arm's base points at it): none on a chain."""
        return {}

    def refuse_target(self, target: np.ndarray) -> None:
        """InputError if ``target`` (m) is beyond the chain's reach from its first anchor."""
        distance = float(np.linalg.norm(np.asarray(target, dtype=float) - self.base))
        if not distance <= self.reach + 1e-12:
            raise InputError(
                f"target {np.asarray(target).tolist()} is {distance:.4g} m from the first joint of {self.name}; "
                f"it reaches {self.reach:.4g} m"
            )

    def _local(self, k: int, sine: np.ndarray, versine: np.ndarray) -> np.ndarray:
        """Link ``k``'s rotation in its parent's frame ``(3, 3, B)``: fixed @ (I + s K + (1 - c) K^2)."""
        turn_s, turn_c = self._turns[k]
        return self.links[k].rotation[:, :, None] + turn_s[:, :, None] * sine + turn_c[:, :, None] * versine

    def home(self) -> np.ndarray:
        """A start configuration ``(n,)`` rad within the limits: the model's keyframe ``home`` if it has one,
        else its ``qpos0`` clipped into the limits (InputError if the keyframe is outside them)."""
        model = self.model
        key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
        if key < 0:
            return np.clip(np.array(model.qpos0, dtype=float), self.lower, self.upper)
        q = np.array(model.key_qpos[key], dtype=float)
        if ((q < self.lower - 1e-9) | (q > self.upper + 1e-9)).any():
            raise InputError(f"the model's keyframe 'home' {np.round(q, 4).tolist()} is outside its joint limits")
        return q

    def inverse(
        self, target: np.ndarray, starts: np.ndarray, iterations: int = 300, tolerance_m: float = 1e-10
    ) -> tuple[np.ndarray, np.ndarray]:
        """Configurations ``(S, n)`` within the limits that put the effector at ``target`` (m), one from each
        start ``(S, n)``, by damped least squares on the Jacobian (a numerical IK where no closed form
        exists), and whether each reached within ``tolerance_m``. All starts step at once."""
        target = np.asarray(target, dtype=float)
        q = np.clip(np.asarray(starts, dtype=float), self.lower, self.upper)
        damping = 1e-6  # m^2: keeps a step finite at a singular configuration
        for _ in range(iterations):
            x, jac = self.effector_and_jacobian(q)
            error = target - x
            if (np.linalg.norm(error, axis=-1) <= tolerance_m).all():
                break
            square = jac @ np.swapaxes(jac, -1, -2) + damping * np.eye(3)
            step = np.einsum("sji,sj->si", jac, np.linalg.solve(square, error[..., None])[..., 0])
            q = np.clip(q + step, self.lower, self.upper)
        reached = np.linalg.norm(target - self.effector(q), axis=-1) <= tolerance_m
        return q, reached

    def torques(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Joint torques ``(..., n)`` N m of motions ``q, qd, qdd`` ``(..., n)`` (rad, rad/s, rad/s^2): recursive
        Newton-Euler, every sample of the batch at once (the value of :meth:`torques_vjp`)."""
        return self.torques_vjp(q, qd, qdd, pullback=False)[0]

    def torques_vjp(
        self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, pullback: bool = True
    ) -> tuple[np.ndarray, Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]]:
        """Torques ``(..., n)`` N m and their pullback: ``pull(g)`` gives the gradients in q, qd, qdd of
        sum(g * tau), each ``(..., n)`` (reverse mode, written by hand; the value is complex-safe).

        Each link's quantities are in its own frame and about its hinge's anchor, which is fixed in the
        parent's frame: the lever from the parent's anchor, the centre of mass, the axis and the inertia are
        then constants, and only the hinge rotations vary with the batch."""
        dtype = np.result_type(q, qd, qdd, float)
        shape = np.shape(q)
        q2, qd2, qdd2 = (
            np.ascontiguousarray(np.asarray(a, dtype=dtype).reshape(-1, shape[-1]).T) for a in (q, qd, qdd)
        )
        n, batch = len(self.links), q2.shape[1]
        sines, versines = np.sin(q2), 1.0 - np.cos(q2)
        local = [self._local(k, sines[k], versines[k]) for k in range(n)]
        w: list[np.ndarray] = []
        wd: list[np.ndarray] = []
        acc: list[np.ndarray] = []  # each anchor's linear acceleration, in its link's frame
        moved: list[np.ndarray] = []  # the parent's anchor acceleration carried to this anchor (parent frame)
        force: list[np.ndarray] = []
        moment: list[np.ndarray] = []  # about each anchor
        up = np.broadcast_to(-self.gravity[:, None], (3, batch))  # gravity as an upward acceleration of the world
        zero = np.zeros((3, batch))
        for k, link in enumerate(self.links):
            lx, rx, ax, axis = self._lever_x[k], self._rho_x[k], self._axis_x[k], link.axis[:, None]
            r = local[k]
            if link.parent < 0:
                w_k, wd_k, m_k = axis * qd2[k], axis * qdd2[k], up
            else:
                w_p, wd_p = w[link.parent], wd[link.parent]
                w_k = _apply_t(r, w_p) + axis * qd2[k]
                wd_k = _apply_t(r, wd_p) + axis * qdd2[k] + (ax.T @ w_k) * qd2[k]  # + w x (axis qd)
                m_k = acc[link.parent] + lx.T @ wd_p + _cross(w_p, lx.T @ w_p)  # + wd x lever + w x (w x lever)
            acc_k = _apply_t(r, m_k)
            a_com = acc_k + rx.T @ wd_k + _cross(w_k, rx.T @ w_k)
            f = link.mass * a_com
            w.append(w_k)
            wd.append(wd_k)
            acc.append(acc_k)
            moved.append(m_k)
            force.append(f)
            moment.append(link.inertia @ wd_k + _cross(w_k, link.inertia @ w_k) + rx @ f)
        total_f, total_n = list(force), list(moment)
        tau = np.empty((n, batch), dtype=dtype)
        for k in range(n - 1, -1, -1):
            tau[k] = (self.links[k].axis[:, None] * total_n[k]).sum(axis=0)
            p = self.links[k].parent
            if p >= 0:
                f_up = _apply(local[k], total_f[k])  # in the parent's frame
                total_f[p] = total_f[p] + f_up
                total_n[p] = total_n[p] + _apply(local[k], total_n[k]) + self._lever_x[k] @ f_up
        value = tau.T.reshape(shape)
        if not pullback:
            return value, _no_pullback

        def pull(g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            g2 = np.ascontiguousarray(np.asarray(g).reshape(-1, n).T)
            bar_l = [np.zeros((3, 3, batch), dtype=dtype) for _ in range(n)]  # d/d local[k]
            bar_nt, bar_ft = [zero] * n, [zero] * n
            # the backward recursion's adjoint, root first (a parent's adjoint is whole before its children's)
            for k, link in enumerate(self.links):
                p = link.parent
                bar_nt[k] = link.axis[:, None] * g2[k]
                if p >= 0:
                    bar_y = bar_ft[p] + self._lever_x[k].T @ bar_nt[p]  # of f_up = local[k] total_f[k]
                    bar_nt[k] = bar_nt[k] + _apply_t(local[k], bar_nt[p])
                    bar_ft[k] = _apply_t(local[k], bar_y)
                    bar_l[k] += bar_nt[p][:, None] * total_n[k][None] + bar_y[:, None] * total_f[k][None]
            bar_w = [np.zeros((3, batch), dtype=dtype) for _ in range(n)]
            bar_wd = [np.zeros((3, batch), dtype=dtype) for _ in range(n)]
            bar_acc = [np.zeros((3, batch), dtype=dtype) for _ in range(n)]
            bar_q, bar_qd, bar_qdd = (np.zeros((n, batch), dtype=dtype) for _ in range(3))
            # the forward recursion's adjoint, leaves first
            for k in range(n - 1, -1, -1):
                link = self.links[k]
                lx, rx, ax, axis, inertia = (
                    self._lever_x[k],
                    self._rho_x[k],
                    self._axis_x[k],
                    link.axis[:, None],
                    link.inertia,
                )
                w_k, r = w[k], local[k]
                bar_n, bar_f = bar_nt[k], bar_ft[k] + rx.T @ bar_nt[k]  # n = ... + rho x f
                iw = inertia @ w_k
                bar_wd[k] += inertia @ bar_n
                bar_w[k] += _cross(iw, bar_n) + inertia @ _cross(bar_n, w_k)
                bar_ac = link.mass * bar_f
                bar_acc[k] += bar_ac
                bar_wd[k] += rx @ bar_ac
                t = rx.T @ w_k  # w x rho
                bar_w[k] += _cross(t, bar_ac) + rx @ _cross(bar_ac, w_k)
                bar_m = _apply(r, bar_acc[k])  # acc = local^T m
                bar_l[k] += moved[k][:, None] * bar_acc[k][None]
                bar_qdd[k] += (axis * bar_wd[k]).sum(axis=0)
                bar_w[k] += (ax @ bar_wd[k]) * qd2[k]  # of w x (axis qd), in w
                bar_qd[k] += (bar_wd[k] * (ax.T @ w_k)).sum(axis=0) + (axis * bar_w[k]).sum(axis=0)
                p = link.parent
                if p >= 0:
                    w_p, wd_p = w[p], wd[p]
                    bar_acc[p] += bar_m
                    bar_wd[p] += lx @ bar_m + _apply(r, bar_wd[k])
                    t = lx.T @ w_p  # w x lever
                    bar_w[p] += _cross(t, bar_m) + lx @ _cross(bar_m, w_p) + _apply(r, bar_w[k])
                    bar_l[k] += wd_p[:, None] * bar_wd[k][None] + w_p[:, None] * bar_w[k][None]
                s_mat, c_mat = self._turns[k]
                dl = s_mat[:, :, None] * (1.0 - versines[k]) + c_mat[:, :, None] * sines[k]  # d local / dq
                bar_q[k] = (bar_l[k] * dl).sum(axis=(0, 1))
            return tuple(a.T.reshape(shape) for a in (bar_q, bar_qd, bar_qdd))  # type: ignore[return-value]

        return value, pull


def _no_pullback(g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    raise RuntimeError("the torques were computed without their pullback")


def _apply(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotations ``(3, 3, B)`` times vectors ``(3, B)`` (or a constant ``(3, 1)``)."""
    return r[:, 0] * v[0] + r[:, 1] * v[1] + r[:, 2] * v[2]


def _apply_t(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The transposed rotations ``(3, 3, B)`` times vectors ``(3, B)``."""
    return r[0] * v[0] + r[1] * v[1] + r[2] * v[2]


_NEXT, _AFTER = np.array([1, 2, 0]), np.array([2, 0, 1])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of vectors ``(3, B)``, row by row: (a_y b_z - a_z b_y, ...) as two products of rolled
    copies (2-3x faster than stacking three rows on a few dozen samples; the same numbers)."""
    return a.take(_NEXT, 0) * b.take(_AFTER, 0) - a.take(_AFTER, 0) * b.take(_NEXT, 0)
