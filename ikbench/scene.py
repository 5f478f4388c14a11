"""Foxglove 3D messages for the arm: ``foxglove.FrameTransforms`` and ``foxglove.SceneUpdate``.

Frames and shapes come from the MuJoCo model (body offsets, joint axes, link geoms), so
the scene is the arm that was simulated. Messages follow Foxglove's JSON layouts
(times as ``{"sec", "nsec"}``, quaternions ``{"x", "y", "z", "w"}``); the JSON schemas
below describe the fields we write.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ikbench.arm import LINK_BODIES

WORLD_FRAME = "world"
EFFECTOR_FRAME = "effector"
MIN_DRAWN_RADIUS = 0.025  # m: the real rods (1 cm) are hard to see at 3 m scale


def _object(properties: dict, **extra: object) -> dict:
    return {"type": "object", "properties": properties, **extra}


_NUM = {"type": "number"}
_TIME = _object({"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}})
_VEC3 = _object({"x": _NUM, "y": _NUM, "z": _NUM})
_QUAT = _object({"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
_POSE = _object({"position": _VEC3, "orientation": _QUAT})
_COLOR = _object({"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})

FRAME_TRANSFORMS_SCHEMA = _object(
    {
        "transforms": {
            "type": "array",
            "items": _object(
                {
                    "timestamp": _TIME,
                    "parent_frame_id": {"type": "string"},
                    "child_frame_id": {"type": "string"},
                    "translation": _VEC3,
                    "rotation": _QUAT,
                }
            ),
        }
    },
    title="foxglove.FrameTransforms",
    description="An array of FrameTransform messages",
)

SCENE_UPDATE_SCHEMA = _object(
    {
        "deletions": {
            "type": "array",
            "items": _object({"timestamp": _TIME, "type": {"type": "integer"}, "id": {"type": "string"}}),
        },
        "entities": {
            "type": "array",
            "items": _object(
                {
                    "timestamp": _TIME,
                    "frame_id": {"type": "string"},
                    "id": {"type": "string"},
                    "lifetime": _TIME,
                    "frame_locked": {"type": "boolean"},
                    "metadata": {
                        "type": "array",
                        "items": _object({"key": {"type": "string"}, "value": {"type": "string"}}),
                    },
                    "spheres": {"type": "array", "items": _object({"pose": _POSE, "size": _VEC3, "color": _COLOR})},
                    "cylinders": {
                        "type": "array",
                        "items": _object(
                            {"pose": _POSE, "size": _VEC3, "bottom_scale": _NUM, "top_scale": _NUM, "color": _COLOR}
                        ),
                    },
                    "lines": {
                        "type": "array",
                        "items": _object(
                            {
                                "type": {"type": "integer"},
                                "pose": _POSE,
                                "thickness": _NUM,
                                "scale_invariant": {"type": "boolean"},
                                "points": {"type": "array", "items": _VEC3},
                                "color": _COLOR,
                                "colors": {"type": "array", "items": _COLOR},
                                "indices": {"type": "array", "items": {"type": "integer"}},
                            }
                        ),
                    },
                }
            ),
        },
    },
    title="foxglove.SceneUpdate",
    description="An update to the entities displayed in a 3D scene",
)


def stamp(ns: int) -> dict:
    """A Foxglove time from nanoseconds."""
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def _vec(v: np.ndarray) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _quat(wxyz: np.ndarray) -> dict:
    return {"x": float(wxyz[1]), "y": float(wxyz[2]), "z": float(wxyz[3]), "w": float(wxyz[0])}


_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def entity(ns: int, frame_id: str, entity_id: str, frame_locked: bool, what: str = "", **primitives: list) -> dict:
    """A ``foxglove.SceneEntity`` with every primitive list present (empty unless given)."""
    out = {
        "timestamp": stamp(ns),
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": stamp(0),
        "frame_locked": frame_locked,
        "metadata": [{"key": "what", "value": what}] if what else [],
    }
    out.update({name: primitives.get(name, []) for name in _PRIMITIVES})
    return out


class ArmScene:
    """Builds /tf and /scene messages for one MuJoCo arm model."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in LINK_BODIES]
        self.parents = [WORLD_FRAME, *LINK_BODIES[:-1]]
        self.joints = [int(model.body_jntadr[b]) for b in self.bodies]
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, EFFECTOR_FRAME)
        self.effector_offset = model.site_pos[site].copy()

    def transforms(self, q: np.ndarray, ns: int) -> dict:
        """``foxglove.FrameTransforms`` for configuration ``q`` ``(4,)`` rad at time ``ns``."""
        out = []
        for name, parent, body, joint, angle in zip(
            LINK_BODIES, self.parents, self.bodies, self.joints, q, strict=True
        ):
            turn = np.zeros(4)
            mujoco.mju_axisAngle2Quat(turn, self.model.jnt_axis[joint], float(angle))
            rot = np.zeros(4)
            mujoco.mju_mulQuat(rot, self.model.body_quat[body], turn)
            out.append(
                {
                    "timestamp": stamp(ns),
                    "parent_frame_id": parent,
                    "child_frame_id": name,
                    "translation": _vec(self.model.body_pos[body]),
                    "rotation": _quat(rot),
                }
            )
        out.append(
            {
                "timestamp": stamp(ns),
                "parent_frame_id": LINK_BODIES[-1],
                "child_frame_id": EFFECTOR_FRAME,
                "translation": _vec(self.effector_offset),
                "rotation": _quat(np.array([1.0, 0, 0, 0])),
            }
        )
        return {"transforms": out}

    def scene(
        self,
        target: np.ndarray,
        ns: int,
        prefix: str = "arm",
        color: tuple[float, float, float, float] = (0.55, 0.6, 0.7, 1.0),
        path: np.ndarray | None = None,
    ) -> dict:
        """``foxglove.SceneUpdate``: the link cylinders in their frames, the target sphere,
        and optionally the effector ``path`` ``(K, 3)`` m as a line in the world frame."""
        rgba = dict(zip("rgba", map(float, color), strict=True))
        entities = []
        for name, body in zip(LINK_BODIES, self.bodies, strict=True):
            cylinders = []
            for g in range(self.model.ngeom):
                if self.model.geom_bodyid[g] != body or self.model.geom_type[g] != mujoco.mjtGeom.mjGEOM_CYLINDER:
                    continue
                radius, half = self.model.geom_size[g][:2]
                diameter = 2.0 * max(float(radius), MIN_DRAWN_RADIUS)
                cylinders.append(
                    {
                        "pose": {
                            "position": _vec(self.model.geom_pos[g]),
                            "orientation": _quat(self.model.geom_quat[g]),
                        },
                        "size": {"x": diameter, "y": diameter, "z": 2.0 * float(half)},
                        "bottom_scale": 1.0,
                        "top_scale": 1.0,
                        "color": rgba,
                    }
                )
            entities.append(entity(ns, name, f"{prefix}/{name}", True, "link", cylinders=cylinders))
        sphere = {
            "pose": {"position": _vec(target), "orientation": _IDENTITY},
            "size": {"x": 0.12, "y": 0.12, "z": 0.12},
            "color": {"r": 0.9, "g": 0.2, "b": 0.2, "a": 0.8},
        }
        entities.append(entity(ns, WORLD_FRAME, f"{prefix}/target", False, "target", spheres=[sphere]))
        if path is not None:
            line = {
                "type": 0,
                "pose": {"position": _vec(np.zeros(3)), "orientation": _IDENTITY},
                "thickness": 0.01,
                "scale_invariant": False,
                "points": [_vec(p) for p in path],
                "color": {"r": 0.2, "g": 0.5, "b": 0.9, "a": 1.0},
                "colors": [],
                "indices": [],
            }
            entities.append(entity(ns, WORLD_FRAME, f"{prefix}/effector_path", False, "effector path", lines=[line]))
        return {"deletions": [], "entities": entities}
