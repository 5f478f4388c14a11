"""A chain (any tree) of hinge joints read from any MJCF model: batched kinematics, the effector site and its
Jacobian, batched inverse dynamics by the recursive Newton-Euler algorithm, the links' speeds (the simple
energy), and the reverse passes of the torques and of the speeds, written by hand.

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
from ikbench.model import body_inertia, effector_site, planar_joints, rotation_of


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
        # the constants of the dynamics, each in its link's frame and about its hinge's anchor (fixed in the
        # parent's frame): the lever from the parent's anchor to this one's (in the parent's frame), the centre of
        # mass from the anchor, the axis, the inertia about the centre of mass, the mass
        self._lever = np.array(
            [
                link.offset + link.rotation @ link.anchor - (links[link.parent].anchor if link.parent >= 0 else 0.0)
                for link in links
            ]
        )
        self._rho = np.array([link.com - link.anchor for link in links])
        self._axis = np.array([link.axis for link in links])
        self._inertia = np.array([link.inertia for link in links])
        self._mass = np.array([link.mass for link in links])[:, None, None]
        # each hinge's rotation in its parent's frame is fixed @ (I + K sin q + K^2 (1 - cos q)), K = [axis]x
        crosses = [_cross_matrix(link.axis) for link in links]
        # a cross product by a link's constant (its lever, its centre of mass, its axis) as one 3 x 3 product:
        # c x v = C v and v x c = C^T v (for :meth:`torques`, link by link)
        self._lever_x = [_cross_matrix(lever) for lever in self._lever]
        self._rho_x = [_cross_matrix(rho) for rho in self._rho]
        self._axis_x = crosses
        self._fixed = np.array([link.rotation for link in links])[..., None]
        self._turn_s = np.array([link.rotation @ k for link, k in zip(links, crosses, strict=True)])[..., None]
        self._turn_c = np.array([link.rotation @ k @ k for link, k in zip(links, crosses, strict=True)])[..., None]
        # the tree as matrices over the links: a sum over each link's path from the root (ancestry[k, j] = 1 for j
        # on it, k included) and its parent (parent_of[k, parent] = 1; roots' rows zero). With them the
        # recursions of Newton-Euler become a few whole-batch products, and only the rotations stay a loop.
        n = len(links)
        self._ancestry = np.zeros((n, n))
        self._parent_of = np.zeros((n, n))
        for k in range(n):
            j = k
            while j >= 0:
                self._ancestry[k, j] = 1.0
                j = links[j].parent
            if links[k].parent >= 0:
                self._parent_of[k, links[k].parent] = 1.0
        self._descendants = np.ascontiguousarray(self._ancestry.T)
        self._children = np.ascontiguousarray(self._parent_of.T)
        self._parents = np.array([link.parent + 1 for link in links])  # in a list with the world first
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
        self._ends = np.array(ends) - np.array([link.anchor for link in links])  # from each anchor
        self.masses = np.array([link.mass for link in links])
        self.end_masses = self.masses  # weighing :meth:`speeds_squared`'s columns in the simple energy, kg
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
        joints = planar_joints(name)
        if joints is not None:
            return cls.from_xml(planar_chain_xml(joints), name=name)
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

    # Inside, the links are the first axis and the batch the last: vectors (n, 3, B), rotations (n, 3, 3, B).
    # A step is then one operation over every link and sample at once, and a recursion along the tree one
    # product by an (n, n) matrix of it; only the rotations' product is a loop over the links. (Measured on the
    # Panda: (B, 3, 3) arrays spend the time on their tiny last axes, 9.4 us a sample; a loop over the links
    # on numpy's cost per call, 1.7 ms for the 20-sample value and gradient against 0.83 this way. Only
    # :meth:`torques`, the value alone on big batches, keeps that loop: there it is the faster.)
    def _frames(self, q2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For ``q2`` ``(n, B)``: each hinge's rotation in its parent's frame and each link's in the world
        ``(n, 3, 3, B)``; each lever from the parent's anchor to the link's in the world and each anchor's world
        position ``(n, 3, B)`` m."""
        local = (
            self._fixed + self._turn_s * np.sin(q2)[:, None, None] + self._turn_c * (1.0 - np.cos(q2))[:, None, None]
        )
        frames = np.empty((len(local) + 1, *local.shape[1:]), dtype=local.dtype)  # the world's first, then each link's
        frames[0] = np.eye(3)[..., None]
        for k, p in enumerate(self._parents):
            np.einsum("ikb,kjb->ijb", frames[p], local[k], out=frames[k + 1])
        lever = _turn(frames.take(self._parents, axis=0), self._lever)
        return local, frames[1:], lever, _along(self._ancestry, lever)

    def _frames_pull(
        self,
        q2: np.ndarray,
        local: np.ndarray,
        world: np.ndarray,
        bar_world: np.ndarray,
        bar_lever: np.ndarray,
        bar_anchor: np.ndarray | None,
    ) -> np.ndarray:
        """The gradient in ``q2`` ``(n, B)`` of a function of :meth:`_frames`' world rotations, levers and
        anchors, given its gradients in them (``bar_world`` is consumed); the reverse of :meth:`_frames`."""
        if bar_anchor is not None:
            bar_lever = bar_lever + _along(self._descendants, bar_anchor)
        bar_world += _along(self._children, bar_lever[:, :, None] * self._lever[:, None, :, None])
        bar_local = np.empty_like(local)  # the rotations' product, leaves first
        for k in range(len(self.links) - 1, -1, -1):
            p = self.links[k].parent
            if p < 0:
                bar_local[k] = bar_world[k]
            else:
                bar_local[k] = np.einsum("kib,kjb->ijb", world[p], bar_world[k])
                bar_world[p] += np.einsum("ikb,jkb->ijb", bar_world[k], local[k])
        bar_s, bar_c = (bar_local * self._turn_s).sum(axis=(1, 2)), (bar_local * self._turn_c).sum(axis=(1, 2))
        return bar_s * np.cos(q2) + bar_c * np.sin(q2)  # through sin q and 1 - cos q

    def _effector_at(self, world: np.ndarray, anchors: np.ndarray) -> np.ndarray:
        k = self.effector_link
        return anchors[k] + np.einsum("ijb,j->ib", world[k], self.effector_point - self.links[k].anchor)

    def effector(self, q: np.ndarray) -> np.ndarray:
        """The effector site's world position ``(..., 3)`` m."""
        q = np.asarray(q, dtype=float)
        _, world, _, anchors = self._frames(q.reshape(-1, q.shape[-1]).T)
        return self._effector_at(world, anchors).T.reshape(*q.shape[:-1], 3)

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
        _, world, _, anchors = self._frames(q.reshape(-1, q.shape[-1]).T)
        x = self._effector_at(world, anchors)
        hangs_from = self._ancestry[self.effector_link][:, None, None]
        columns = _cross(_turn(world, self._axis), x - anchors) * hangs_from  # (n, 3, B)
        return x.T.reshape(*q.shape[:-1], 3), columns.transpose(2, 1, 0).reshape(*q.shape[:-1], 3, self.joints)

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

    def joint_positions(self, q: object) -> np.ndarray:
        """Each hinge's anchor, then the effector, in the world (m): ``(..., n)`` -> ``(..., n + 1, 3)``."""
        q = np.asarray(q, dtype=float)
        _, world, _, anchors = self._frames(q.reshape(-1, q.shape[-1]).T)
        points = np.concatenate([anchors, self._effector_at(world, anchors)[None]])
        return points.transpose(2, 0, 1).reshape(*q.shape[:-1], self.joints + 1, 3)

    def speeds_squared(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The squared speed (m^2/s^2) of each link's end (its child's anchor, the effector, a leaf's centre of
        mass): ``(..., n)`` -> ``(..., n)``, the world's velocities carried out from the base."""
        return self.speeds_squared_vjp(q, qd)[0]

    def speeds_squared_vjp(
        self, q: np.ndarray, qd: np.ndarray
    ) -> tuple[np.ndarray, Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]]:
        """:meth:`speeds_squared` and its pullback: ``pull(g)`` gives the gradients in q and qd of
        sum(g * v^2), each ``(..., n)`` (reverse mode, by hand; the value is complex-safe)."""
        dtype = np.result_type(q, qd, float)
        shape = np.shape(q)
        q2, qd2 = (np.ascontiguousarray(np.asarray(a, dtype=dtype).reshape(-1, shape[-1]).T) for a in (q, qd))
        local, world, lever, _ = self._frames(q2)
        axis = _turn(world, self._axis)
        spin = _along(self._ancestry, axis * qd2[:, None])
        spin_p = _along(self._parent_of, spin)
        end = _turn(world, self._ends)  # from each anchor
        end_speed = _along(self._ancestry, _cross(spin_p, lever)) + _cross(spin, end)
        value = (end_speed * end_speed).sum(axis=1).T.reshape(shape)

        def pull(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            bar_speed = 2.0 * np.ascontiguousarray(np.asarray(g).reshape(-1, q2.shape[0]).T)[:, None] * end_speed
            bar_carried = _along(self._descendants, bar_speed)  # of each spin_p x lever
            bar_spin = _cross(end, bar_speed) + _along(self._children, _cross(lever, bar_carried))
            bar_turn = _along(self._descendants, bar_spin)  # of each axis * qd
            bar_world = bar_turn[:, :, None] * qd2[:, None, None] * self._axis[:, None, :, None]
            bar_world += _cross(bar_speed, spin)[:, :, None] * self._ends[:, None, :, None]
            bar_q = self._frames_pull(q2, local, world, bar_world, _cross(bar_carried, spin_p), None)
            return bar_q.T.reshape(shape), (bar_turn * axis).sum(axis=1).T.reshape(shape)

        return value, pull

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
        Newton-Euler, every sample of the batch at once, link by link in each link's frame.

        This is the value alone, for big batches (a population's fitness): each step is one link's ``(3, B)``
        rows, which stay in the cache, and a cross product by a link's constant (its lever, its centre of
        mass, its axis) is one 3 x 3 product. :meth:`torques_vjp`, the value with its gradient, does the same
        sums over all links at once in the world frame: fewer, bigger numpy calls, faster on the few dozen
        samples of an optimiser's step and slower on thousands (the Panda: 0.75 against 1.7 ms for the value
        and gradient of 76 samples; 2.1 against 1.0 us a sample for the value of 4,096). They agree to
        round-off (``tests/test_chain.py``)."""
        dtype = np.result_type(q, qd, qdd, float)
        shape = np.shape(q)
        q2, qd2, qdd2 = (  # contiguous rows: sin and cos of a strided view take several times as long
            np.ascontiguousarray(np.asarray(a, dtype=dtype).reshape(-1, shape[-1]).T) for a in (q, qd, qdd)
        )
        sines, versines = np.sin(q2), 1.0 - np.cos(q2)
        n, batch = len(self.links), q2.shape[1]
        local: list[np.ndarray] = []
        w: list[np.ndarray] = []
        wd: list[np.ndarray] = []
        acc: list[np.ndarray] = []  # each anchor's acceleration, in its link's frame
        force: list[np.ndarray] = []
        moment: list[np.ndarray] = []
        up = np.broadcast_to(-self.gravity[:, None], (3, batch))  # gravity as an upward acceleration of the world
        for k, link in enumerate(self.links):
            lx, rx, ax, axis = self._lever_x[k], self._rho_x[k], self._axis_x[k], link.axis[:, None]
            r = self._fixed[k] + self._turn_s[k] * sines[k] + self._turn_c[k] * versines[k]
            if link.parent < 0:
                w_k, wd_k, m_k = axis * qd2[k], axis * qdd2[k], up
            else:
                w_p, wd_p = w[link.parent], wd[link.parent]
                w_k = _apply_t(r, w_p) + axis * qd2[k]
                wd_k = _apply_t(r, wd_p) + axis * qdd2[k] + (ax.T @ w_k) * qd2[k]  # + w x (axis qd)
                m_k = acc[link.parent] + lx.T @ wd_p + _cross(w_p, lx.T @ w_p)  # + wd x lever + w x (w x lever)
            acc_k = _apply_t(r, m_k)
            f = link.mass * (acc_k + rx.T @ wd_k + _cross(w_k, rx.T @ w_k))
            local.append(r)
            w.append(w_k)
            wd.append(wd_k)
            acc.append(acc_k)
            force.append(f)
            moment.append(link.inertia @ wd_k + _cross(w_k, link.inertia @ w_k) + rx @ f)  # about the anchor
        tau = np.empty((n, batch), dtype=dtype)
        for k in range(n - 1, -1, -1):
            tau[k] = (self.links[k].axis[:, None] * moment[k]).sum(axis=0)
            p = self.links[k].parent
            if p >= 0:
                f_up = _apply(local[k], force[k])  # in the parent's frame
                force[p] = force[p] + f_up
                moment[p] = moment[p] + _apply(local[k], moment[k]) + self._lever_x[k] @ f_up
        return tau.T.reshape(shape)

    def torques_vjp(
        self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, pullback: bool = True
    ) -> tuple[np.ndarray, Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]]:
        """Torques ``(..., n)`` N m and their pullback: ``pull(g)`` gives the gradients in q, qd, qdd of
        sum(g * tau), each ``(..., n)`` (reverse mode, written by hand; the value is complex-safe).

        Newton-Euler in the world frame, each link about its hinge's anchor: the spins, accelerations and
        anchor accelerations are sums along each link's path from the root, the forces and moments a link
        carries sums over its descendants, each one product by the tree's ancestry matrix."""
        dtype = np.result_type(q, qd, qdd, float)
        shape = np.shape(q)
        q2, qd2, qdd2 = (
            np.ascontiguousarray(np.asarray(a, dtype=dtype).reshape(-1, shape[-1]).T) for a in (q, qd, qdd)
        )
        up, down = self._ancestry, self._descendants  # sums along the path from the root; over the subtree
        local, world, lever, anchor = self._frames(q2)
        axis = _turn(world, self._axis)  # (n, 3, B), world
        rho = _turn(world, self._rho)  # anchor to centre of mass
        com = anchor + rho
        turn = axis * qd2[:, None]
        spin = _along(up, turn)
        spun = axis * qdd2[:, None] + _cross(spin, turn)  # each joint's own part of the angular acceleration
        spin_d = _along(up, spun)
        spin_p, spin_dp = _along(self._parent_of, spin), _along(self._parent_of, spin_d)  # the parents' (a root: 0)
        whirl_p = _cross(spin_p, lever)
        carried = _cross(spin_dp, lever) + _cross(spin_p, whirl_p)  # each anchor's acceleration from its parent's
        accel = _along(up, carried) - self.gravity[:, None]  # of each anchor, gravity as the world rising
        whirl = _cross(spin, rho)
        force = self._mass * (accel + _cross(spin_d, rho) + _cross(spin, whirl))
        body_w, body_wd = _rotate_back(world, spin), _rotate_back(world, spin_d)  # in each link's frame
        inertia_w, inertia_wd = self._inertia @ body_w, self._inertia @ body_wd
        moment_w, moment_wd = _rotate(world, inertia_w), _rotate(world, inertia_wd)  # I w, I wd in the world
        moment = moment_wd + _cross(spin, moment_w) + _cross(com, force)  # about the world's origin
        total_f = _along(down, force)
        total_n = _along(down, moment) - _cross(anchor, total_f)  # about each anchor
        value = (axis * total_n).sum(axis=1).T.reshape(shape)
        if not pullback:
            return value, _no_pullback

        def pull(g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            g2 = np.ascontiguousarray(np.asarray(g).reshape(-1, q2.shape[0]).T)[:, None]
            bar_axis = g2 * total_n
            bar_total_n = g2 * axis
            bar_anchor = _cross(bar_total_n, total_f)
            bar_moment = _along(up, bar_total_n)
            bar_force = _along(up, _cross(anchor, bar_total_n)) + _cross(bar_moment, com)
            bar_com = _cross(force, bar_moment)
            bar_spin = _cross(moment_w, bar_moment)
            bar_moment_w = _cross(bar_moment, spin)
            # through I w = R (I (R^T w)), and the same for wd
            bar_inertia_w, bar_inertia_wd = _rotate_back(world, bar_moment_w), _rotate_back(world, bar_moment)
            bar_body_w, bar_body_wd = self._inertia @ bar_inertia_w, self._inertia @ bar_inertia_wd
            bar_spin += _rotate(world, bar_body_w)
            bar_spin_d = _rotate(world, bar_body_wd)
            bar_world = (
                bar_moment_w[:, :, None] * inertia_w[:, None]
                + bar_moment[:, :, None] * inertia_wd[:, None]
                + spin[:, :, None] * bar_body_w[:, None]
                + spin_d[:, :, None] * bar_body_wd[:, None]
            )
            bar_accel = self._mass * bar_force
            bar_spin_d += _cross(rho, bar_accel)
            bar_rho = _cross(bar_accel, spin_d) + bar_com
            bar_spin += _cross(whirl, bar_accel)
            bar_whirl = _cross(bar_accel, spin)
            bar_spin += _cross(rho, bar_whirl)
            bar_rho += _cross(bar_whirl, spin)
            bar_carried = _along(down, bar_accel)
            bar_spin_dp = _cross(lever, bar_carried)
            bar_lever = _cross(bar_carried, spin_dp)
            bar_spin_p = _cross(whirl_p, bar_carried)
            bar_whirl_p = _cross(bar_carried, spin_p)
            bar_spin_p += _cross(lever, bar_whirl_p)
            bar_lever += _cross(bar_whirl_p, spin_p)
            bar_spin += _along(self._children, bar_spin_p)
            bar_spin_d += _along(self._children, bar_spin_dp)
            bar_spun = _along(down, bar_spin_d)
            bar_axis += bar_spun * qdd2[:, None]
            bar_spin += _cross(turn, bar_spun)
            bar_turn = _cross(bar_spun, spin) + _along(down, bar_spin)
            bar_axis += bar_turn * qd2[:, None]
            bar_anchor += bar_com
            bar_world = bar_world + bar_axis[:, :, None] * self._axis[:, None, :, None]
            bar_world += bar_rho[:, :, None] * self._rho[:, None, :, None]
            bar_q = self._frames_pull(q2, local, world, bar_world, bar_lever, bar_anchor)
            bar_qd = (bar_turn * axis).sum(axis=1)
            bar_qdd = (bar_spun * axis).sum(axis=1)
            return bar_q.T.reshape(shape), bar_qd.T.reshape(shape), bar_qdd.T.reshape(shape)

        return value, pull


def _no_pullback(g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    raise RuntimeError("the torques were computed without their pullback")


def _apply(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotations ``(3, 3, B)`` times vectors ``(3, B)``."""
    return r[:, 0] * v[0] + r[:, 1] * v[1] + r[:, 2] * v[2]


def _apply_t(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The transposed rotations ``(3, 3, B)`` times vectors ``(3, B)``."""
    return r[0] * v[0] + r[1] * v[1] + r[2] * v[2]


def _along(m: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Links' quantities ``(n, ...)`` combined by a matrix over the links ``(n, n)``: m x, as one product."""
    return (m @ x.reshape(len(x), -1)).reshape(x.shape)


def _rotate(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Each link's rotation ``(n, 3, 3, B)`` times its vector ``(n, 3, B)``."""
    return np.einsum("kijb,kjb->kib", r, v)


def _rotate_back(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Each link's rotation ``(n, 3, 3, B)`` transposed, times its vector ``(n, 3, B)``."""
    return np.einsum("kjib,kjb->kib", r, v)


def _turn(r: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Each link's rotation ``(n, 3, 3, B)`` times its constant vector ``(n, 3)``."""
    return np.einsum("kijb,kj->kib", r, c)


_NEXT, _AFTER = np.array([1, 2, 0]), np.array([2, 0, 1])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products along the second last axis (``(..., 3, B)``): (a_y b_z - a_z b_y, ...) as two
    products of rolled copies (2-3x faster than stacking three rows on a few dozen samples; the same numbers)."""
    return a.take(_NEXT, -2) * b.take(_AFTER, -2) - a.take(_AFTER, -2) * b.take(_NEXT, -2)
