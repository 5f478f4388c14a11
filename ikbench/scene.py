"""Foxglove messages for the arm: its frames, scene, joint states, and the ``/log`` events.

Messages are Foxglove's own protobuf schemas from ``foxglove-schemas-protobuf``
(published by Foxglove; ``mcap-protobuf-support`` registers their file descriptors in
an MCAP file). That package carries exactly the ``foxglove.*`` message classes and
nothing else, so the run log keeps its own writer (one MCAP file holding these
protobuf channels beside ikbench's JSON channels); ``foxglove-sdk`` would bring a
second writer, a server and a native extension for the same schemas.

Frames and shapes come from the MuJoCo model (body offsets, joint axes, link geoms), so
the scene is the arm that was simulated. A ``prefix`` (``"sim/"`` for the validation log)
renames the arm's frames, on the same base in the world frame, so two logs opened together
show the simulated arm over the planned one (drawn translucent: a ghost).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointState_pb2 import JointState
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.duration_pb2 import Duration
from google.protobuf.timestamp_pb2 import Timestamp

from ikbench.model import body_frames, effector_site, floor_height, link_capsules, rotation_of

WORLD_FRAME = "world"
EFFECTOR_FRAME = "effector"
GHOST_SCALE = 1.5  # a ghost link's thickness, in visual capsules: it shows around the arm it overlays
FLOOR_SIZE_M = 6.0
LOG_LEVELS = {"info": Log.Level.INFO, "warning": Log.Level.WARNING, "error": Log.Level.ERROR}


def stamp(ns: int) -> Timestamp:
    """A protobuf time from nanoseconds since the epoch."""
    return Timestamp(seconds=int(ns // 1_000_000_000), nanos=int(ns % 1_000_000_000))


# The messages are built from Python floats (``tolist``): indexing a numpy array one element at a time
# costs more than the message, and a run builds one for each new best.


def _vec(v: np.ndarray) -> Vector3:
    x, y, z = np.asarray(v, dtype=float).tolist()
    return Vector3(x=x, y=y, z=z)


def _quat(wxyz: np.ndarray) -> Quaternion:
    w, x, y, z = np.asarray(wxyz, dtype=float).tolist()
    return Quaternion(x=x, y=y, z=z, w=w)


def _pose(position: np.ndarray, wxyz: np.ndarray | None = None) -> Pose:
    """A pose at ``position`` (m), turned by the quaternion ``wxyz`` (none: not turned)."""
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = np.asarray(position, dtype=float).tolist()
    w, x, y, z = (1.0, 0.0, 0.0, 0.0) if wxyz is None else np.asarray(wxyz, dtype=float).tolist()
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = x, y, z, w
    return pose


def _color(rgba: tuple[float, float, float, float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _line(points: np.ndarray, thickness: float, scale_invariant: bool, color: Color) -> LinePrimitive:
    """A line strip through ``points`` ``(K, 3)`` m in its entity's frame (thickness in m, or in pixels
    if ``scale_invariant``)."""
    line = LinePrimitive(
        type=LinePrimitive.Type.LINE_STRIP,
        pose=_pose(np.zeros(3)),
        thickness=thickness,
        scale_invariant=scale_invariant,
        color=color,
    )
    add = line.points.add  # in place: a third of the cost of Point3 objects copied in
    for x, y, z in np.asarray(points, dtype=float).tolist():
        add(x=x, y=y, z=z)
    return line


def _quat_product(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    """The Hamilton product a b of quaternions (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def log_message(ns: int, level: str, text: str, name: str = "ikbench") -> Log:
    """A ``foxglove.Log`` event; ``level`` one of info, warning, error."""
    return Log(timestamp=stamp(ns), level=LOG_LEVELS[level], message=text, name=name)


MISS_SHOWN_M = 5e-4  # the effector's miss is drawn (a line and its length) when it is farther than this


class ArmScene:
    """Builds the Foxglove messages for one MuJoCo arm model, its frames named with ``prefix``."""

    def __init__(self, model: mujoco.MjModel, prefix: str = "") -> None:
        self.model = model
        self.prefix = prefix
        self.root = WORLD_FRAME  # every arm stands on the one base

        def frame_name(body: str) -> str:
            return self.root if body == WORLD_FRAME else f"{prefix}{body}"

        bodies = body_frames(model)
        self._moving = [b for b in bodies if b.joint >= 0]  # a frame a hinge turns (the 4-DOF arm's four links)
        self._welded = [b for b in bodies if b.joint < 0]
        self.bodies = [b.body for b in bodies]
        self.frames = [frame_name(b.name) for b in self._moving]
        self.parents = [frame_name(b.parent) for b in self._moving]
        self._frame_of = {b.body: frame_name(b.name) for b in bodies}
        self.effector_frame = f"{prefix}{EFFECTOR_FRAME}"
        self.joints = [b.joint for b in self._moving]
        self.joint_names = [
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{i + 1}" for i, j in enumerate(self.joints)
        ]
        # Each link's body rotation (w, x, y, z) and its joint's axis in the link's frame, as floats.
        self._turning = [(b.quaternion.tolist(), b.axis.tolist()) for b in self._moving]
        self._anchored = [(k, b) for k, b in enumerate(self._moving) if np.any(b.anchor != 0.0)]  # hinge off origin
        self.offsets = [_vec(b.position) for b in self._moving]
        site = effector_site(model)
        self.effector_body = int(model.site_bodyid[site])
        self.effector_offset = model.site_pos[site].copy()
        self.effector_quat = model.site_quat[site].copy()
        self.floor_z = floor_height(model)
        self._fixed: tuple[bytes, list[SceneEntity]] | None = None  # (target, its fixed entities)
        # What every pose's messages share (names, the links' offsets, the path's style): copied, then
        # stamped and turned or filled.
        self._frames = FrameTransforms()
        for name, parent, offset in zip(self.frames, self.parents, self.offsets, strict=True):
            self._frames.transforms.add(parent_frame_id=parent, child_frame_id=name).translation.CopyFrom(offset)
        self._joint_names = JointStates(joints=[JointState(name=n) for n in self.joint_names])
        self._trail = self._entity(0, self.root, "effector_path", "effector path", frame_locked=False)
        self._trail.lines.append(_line(np.empty((0, 3)), 0.01, False, _color((0.2, 0.5, 0.9, 1.0))))
        self._miss = self._miss_entity()

    def transforms(self, q: np.ndarray, ns: int) -> FrameTransforms:
        """``foxglove.FrameTransforms`` of the moving frames (the links) at configuration ``q`` ``(4,)`` rad,
        time ``ns``."""
        return self.motion(np.asarray(q, dtype=float)[None], [ns])[0]

    def motion(self, q: np.ndarray, ns: Sequence[int]) -> list[FrameTransforms]:
        """:meth:`transforms` at each configuration of ``q`` ``(K, 4)`` rad and its time in ``ns`` ``(K,)``:
        each link's rotation, the body's own times the joint's turn."""
        # In Python floats: a pose's four rotations are a few dozen products, fewer than the numpy calls they
        # took on (K, 4, 4) arrays, and the same numbers (IEEE operations in the same order, libm's cos and sin).
        out = []
        for half, t in zip((0.5 * np.asarray(q, dtype=float)).tolist(), ns, strict=True):
            when = stamp(t)
            message = FrameTransforms()
            message.CopyFrom(self._frames)
            for transform, h, (body, (ax, ay, az)) in zip(message.transforms, half, self._turning, strict=True):
                s = math.sin(h)
                w, x, y, z = _quat_product(body, (math.cos(h), s * ax, s * ay, s * az))
                transform.timestamp.CopyFrom(when)
                transform.rotation.x, transform.rotation.y, transform.rotation.z, transform.rotation.w = x, y, z, w
            for k, frame in self._anchored:  # the hinge turns about its anchor: the origin moves
                hinge = rotation_of(np.array([math.cos(half[k]), *(math.sin(half[k]) * frame.axis)]))
                shift = frame.position + rotation_of(frame.quaternion) @ (frame.anchor - hinge @ frame.anchor)
                message.transforms[k].translation.CopyFrom(_vec(shift))
            out.append(message)
        return out

    def static_transforms(self, ns: int) -> FrameTransforms:
        """``foxglove.FrameTransforms`` of the fixed frames (bodies without a joint, the effector on its link),
        once at ``ns``."""
        welded = [
            FrameTransform(
                timestamp=stamp(ns),
                parent_frame_id=self._frame_of.get(int(self.model.body_parentid[b.body]), self.root),
                child_frame_id=self._frame_of[b.body],
                translation=_vec(b.position),
                rotation=_quat(b.quaternion),
            )
            for b in self._welded
        ]
        effector = FrameTransform(
            timestamp=stamp(ns),
            parent_frame_id=self._frame_of.get(self.effector_body, self.root),
            child_frame_id=self.effector_frame,
            translation=_vec(self.effector_offset),
            rotation=_quat(self.effector_quat),
        )
        return FrameTransforms(transforms=[*welded, effector])

    def joint_states(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, ns: int) -> JointStates:
        """``foxglove.JointStates``: MuJoCo's joint names, position (rad), velocity (rad/s), effort (N m)."""
        message = JointStates()
        message.CopyFrom(self._joint_names)
        message.timestamp.CopyFrom(stamp(ns))
        values = zip(message.joints, *(np.asarray(v, dtype=float).tolist() for v in (q, qd, tau)), strict=True)
        for joint, a, v, e in values:
            joint.position, joint.velocity, joint.effort = a, v, e
        return message

    def _entity(self, ns: int, frame: str, name: str, what: str, frame_locked: bool = True) -> SceneEntity:
        return SceneEntity(
            timestamp=stamp(ns),
            frame_id=frame,
            id=f"{self.prefix}{name}",
            lifetime=Duration(),
            frame_locked=frame_locked,
            metadata=[KeyValuePair(key="what", value=what)],
        )

    def scene(
        self,
        target: np.ndarray,
        ns: int,
        ghost: tuple[float, float, float, float] | None = None,
        path: np.ndarray | None = None,
    ) -> SceneUpdate:
        """``foxglove.SceneUpdate``: the target, a floor at the foot of the base and, if given, the
        effector ``path`` ``(K, 3)`` m as a line in the root frame, with the miss (the path's end to the
        target, if farther than :data:`MISS_SHOWN_M`) as a line labelled in mm. The arm itself is the
        URDF's (:mod:`ikbench.urdf`); with ``ghost`` (RGBA) the links are drawn too, a translucent
        envelope :data:`GHOST_SCALE` times the visual capsules, around the arm they are compared with."""
        entities = self._ghost(ns, ghost) if ghost is not None else []
        update = SceneUpdate(entities=entities)
        when = stamp(ns)
        for fixed in self._fixed_entities(target):  # copies of ready-made entities, stamped
            entity = update.entities.add()
            entity.CopyFrom(fixed)
            entity.timestamp.CopyFrom(when)
        if path is not None:
            trail = update.entities.add()
            trail.CopyFrom(self._trail)  # a ready-made entity and line, stamped and given the path
            trail.timestamp.CopyFrom(when)
            add = trail.lines[0].points.add
            for x, y, z in np.asarray(path, dtype=float).tolist():
                add(x=x, y=y, z=z)
            miss = float(np.linalg.norm(path[-1] - target))
            if miss > MISS_SHOWN_M:
                self._add_miss(update, when, path[-1], target, miss)
        return update

    def _fixed_entities(self, target: np.ndarray) -> list[SceneEntity]:
        """The target and the floor, unstamped: made once for a target (a run shows its scene at every new
        best)."""
        key = np.asarray(target, dtype=float).tobytes()
        if self._fixed is None or self._fixed[0] != key:
            target_entity = self._entity(0, self.root, "target", "target", frame_locked=False)
            target_entity.spheres.append(
                SpherePrimitive(
                    pose=_pose(target), size=Vector3(x=0.12, y=0.12, z=0.12), color=_color((0.9, 0.2, 0.2, 0.8))
                )
            )
            floor = self._entity(0, self.root, "floor", "floor at the foot of the base", frame_locked=False)
            floor.cubes.append(
                CubePrimitive(
                    pose=_pose(np.array([0.0, 0.0, self.floor_z - 0.005])),
                    size=Vector3(x=FLOOR_SIZE_M, y=FLOOR_SIZE_M, z=0.01),
                    color=_color((0.8, 0.82, 0.85, 0.6)),
                )
            )
            self._fixed = (key, [target_entity, floor])
        return self._fixed[1]

    def _ghost(self, ns: int, rgba: tuple[float, float, float, float]) -> list[SceneEntity]:
        """One entity per link, in its frame: each visual capsule as a cylinder :data:`GHOST_SCALE` times
        as thick."""
        e = []
        for body in self.bodies:
            frame = self._frame_of[body]
            link = self._entity(ns, frame, frame.removeprefix(self.prefix), "link")
            for capsule in link_capsules(self.model, body):
                d = 2.0 * capsule.radius * GHOST_SCALE
                link.cylinders.append(
                    CylinderPrimitive(
                        pose=_pose(capsule.centre, capsule.quaternion),
                        size=Vector3(x=d, y=d, z=2.0 * capsule.half_length),
                        bottom_scale=1.0,
                        top_scale=1.0,
                        color=_color(rgba),
                    )
                )
            e.append(link)
        return e

    def _add_miss(self, update: SceneUpdate, when: Timestamp, end: np.ndarray, target: np.ndarray, miss: float) -> None:
        """The line from where the effector ends to the target, with its length in mm beside it, stamped
        ``when``: a copy of a ready-made entity (:meth:`_miss_entity`), its points, label and texts set."""
        e = update.entities.add()
        e.CopyFrom(self._miss)
        e.timestamp.CopyFrom(when)
        e.metadata[0].value = f"the effector ends {miss * 1000:.3g} mm from the target"
        add = e.lines[0].points.add
        for x, y, z in np.asarray([end, target], dtype=float).tolist():
            add(x=x, y=y, z=z)
        label = e.texts[0]
        position = label.pose.position
        position.x, position.y, position.z = (0.5 * (end + target) + np.array([0.0, 0.0, 0.08])).tolist()
        label.text = f"miss {miss * 1000:.3g} mm"

    def _miss_entity(self) -> SceneEntity:
        """The miss's line and label with no points, place, length or time (:meth:`_add_miss` fills them)."""
        e = self._entity(0, self.root, "miss", "", False)
        red = _color((0.85, 0.1, 0.1, 1.0))
        e.lines.append(_line(np.empty((0, 3)), 3.0, True, red))
        e.texts.append(
            TextPrimitive(pose=_pose(np.zeros(3)), billboard=True, font_size=14.0, scale_invariant=True, color=red)
        )
        return e
