"""Finding and loading the MuJoCo model file: the one source of the arm's parameters."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import mujoco

MODEL_NAME = "arm4dof.xml"
MAX_JOINTS = 64  # an arm's joints (a chain's, :mod:`ikbench.chain`; the suite's family goes to 40)


SHIPPED_ARMS = ("arm4dof", "panda", "ur5e")  # models/<name>.xml; each effector by EFFECTOR_SITES
PLANAR = "planar-"  # a generated planar chain's name: planar-N (:func:`ikbench.mjcf.planar_chain_xml`)


def planar_joints(name: str) -> int | None:
    """N of a planar chain's name ``planar-N`` (one or two digits; the generator checks its range), None for
    any other name."""
    digits = name.removeprefix(PLANAR)
    if name.startswith(PLANAR) and digits.isascii() and digits.isdigit() and len(digits) <= 2:
        return int(digits)
    return None


def default_model_path(name: str = MODEL_NAME) -> Path:
    """Path of a bundled model file (default ``arm4dof.xml``; also ``panda.xml``, ``ur5e.xml``).

    An installed wheel carries them in ``ikbench/models/``; a clone (or an editable install) has them
    in ``models/`` beside the package.
    """
    packaged = resources.files("ikbench") / "models" / name
    if packaged.is_file():
        return Path(str(packaged))
    clone = Path(__file__).resolve().parent.parent / "models" / name
    if clone.is_file():
        return clone
    raise FileNotFoundError(f"bundled model {name} not found (looked at {packaged} and {clone})")


def load_mujoco_model(path: str | Path) -> tuple[mujoco.MjModel, str]:
    """Compile the MJCF file at ``path``; return the model and the exact XML text used."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model file not found: {path}")
    xml = path.read_text()
    try:
        model = compile_model(xml)
    except ValueError as exc:
        raise ValueError(f"model file {path} is not a valid MJCF model: {exc}") from exc
    return model, xml


@lru_cache(maxsize=8)
def compile_model(xml: str) -> mujoco.MjModel:
    """The compiled MJCF text, once per text in a process (a sweep's worker runs many runs of one
    model). Read only: whoever changes a model's options compiles its own (``validate``)."""
    import mujoco  # when first needed: importing ikbench, and refusing bad input, need no physics

    return mujoco.MjModel.from_xml_string(xml)


def rotation_of(wxyz: np.ndarray) -> np.ndarray:
    """The 3 x 3 rotation of a unit quaternion (w, x, y, z), as MuJoCo computes it."""
    import mujoco

    flat = np.zeros(9)
    mujoco.mju_quat2Mat(flat, np.asarray(wxyz, dtype=float))
    return flat.reshape(3, 3)


def body_inertia(model: mujoco.MjModel, body: int) -> np.ndarray:
    """The 3 x 3 inertia tensor (kg m^2) of ``body`` about its centre of mass, in the body's frame."""
    rot = rotation_of(model.body_iquat[body])
    return rot @ np.diag(model.body_inertia[body]) @ rot.T


EFFECTOR_SITES = ("effector", "attachment_site")  # an arm's effector: the first of these sites it has


@dataclass(frozen=True)
class BodyFrame:
    """One body of a model as a frame of the drawn arm: where it hangs at q = 0 and what turns it."""

    body: int  # MuJoCo's body id
    name: str
    parent: str  # its parent body's name ("world": on the world)
    position: np.ndarray  # (3,) in the parent's frame, m
    quaternion: np.ndarray  # (4,) w, x, y, z in the parent's frame
    joint: int  # its hinge's id, -1: welded to its parent
    axis: np.ndarray  # (3,) the hinge's axis in its own frame (zeros when welded)
    anchor: np.ndarray  # (3,) the hinge's anchor in its own frame, m


def body_frames(model: mujoco.MjModel) -> list[BodyFrame]:
    """Every body but the world, in the model's order, as frames: a hinge turns its body about the anchor, a
    body without a joint is welded to its parent. What the run log's frames and its URDF are made of."""
    import mujoco

    def name(b: int) -> str:
        return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"

    out = []
    for b in range(1, model.nbody):
        welded = model.body_jntnum[b] == 0
        j = -1 if welded else int(model.body_jntadr[b])
        out.append(
            BodyFrame(
                b,
                name(b),
                name(int(model.body_parentid[b])) if model.body_parentid[b] else "world",
                np.array(model.body_pos[b], dtype=float),
                np.array(model.body_quat[b], dtype=float),
                j,
                np.zeros(3) if welded else np.array(model.jnt_axis[j], dtype=float),
                np.zeros(3) if welded else np.array(model.jnt_pos[j], dtype=float),
            )
        )
    return out


STICK_RADIUS_M = 0.03  # a drawn link of a model without visual capsules, at most (and a tenth of its length)


@dataclass(frozen=True)
class Capsule:
    """A capsule that draws a link, in its body's frame (m): along the z of ``quaternion`` (w, x, y, z)."""

    centre: np.ndarray
    quaternion: np.ndarray
    radius: float
    half_length: float
    name: str
    rgba: tuple[float, float, float, float]


STICK_RGBA = (0.6, 0.62, 0.66, 1.0)


def link_capsules(model: mujoco.MjModel, body: int) -> list[Capsule]:
    """What draws ``body``: its visual capsules (geom group 1); in a model with none (the Menagerie arms are
    drawn from meshes it does not carry, a generated chain has collision capsules only), a stick from its
    origin to each child's and to the effector site on it."""
    import mujoco

    capsule = mujoco.mjtGeom.mjGEOM_CAPSULE
    visual = [g for g in range(model.ngeom) if model.geom_group[g] == 1 and model.geom_type[g] == capsule]
    if visual:
        return [
            Capsule(
                model.geom_pos[g].copy(),
                model.geom_quat[g].copy(),
                float(model.geom_size[g][0]),
                float(model.geom_size[g][1]),
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}",
                tuple(float(c) for c in model.geom_rgba[g]),  # type: ignore[arg-type]
            )
            for g in visual
            if model.geom_bodyid[g] == body
        ]
    body_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) or f"body{body}"
    ends = [model.body_pos[c] for c in range(1, model.nbody) if model.body_parentid[c] == body]
    ends += [model.site_pos[s] for s in range(model.nsite) if model.site_bodyid[s] == body and s == _effector_or(model)]
    out: list[Capsule] = []
    for end in ends:
        length = float(np.linalg.norm(end))
        if length < 1e-9:
            continue
        quat = np.zeros(4)
        mujoco.mju_quatZ2Vec(quat, np.asarray(end, dtype=float) / length)  # the capsule's z along the stick
        radius = min(STICK_RADIUS_M, 0.1 * length)
        name = f"{body_name}_stick{len(out)}"
        out.append(Capsule(0.5 * np.asarray(end, dtype=float), quat, radius, 0.5 * length, name, STICK_RGBA))
    return out


def _effector_or(model: mujoco.MjModel) -> int:
    try:
        return effector_site(model)
    except ValueError:
        return -1


def floor_height(model: mujoco.MjModel) -> float:
    """The floor's height (m) under the arm: its ``foot`` site's (the 4-DOF arm's, a planar chain's), else 0
    (a Menagerie arm stands at z = 0)."""
    import mujoco

    foot = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "foot")
    return float(model.site_pos[foot][2]) if foot >= 0 else 0.0


def effector_site(model: mujoco.MjModel) -> int:
    """The id of the model's effector site (:data:`EFFECTOR_SITES`); ValueError if it has none."""
    import mujoco

    for site in EFFECTOR_SITES:
        k = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        if k >= 0:
            return k
    raise ValueError(f"the model has no site named {' or '.join(EFFECTOR_SITES)} to be the effector")


def inverse_dynamics(model: mujoco.MjModel, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """MuJoCo's ``qfrc_inverse`` (N m) at each state: ``(K, 4)`` each -> ``(K, 4)``, one ``mj_inverse`` per row."""
    import mujoco

    data = mujoco.MjData(model)
    out = np.empty_like(q)
    for k in range(len(q)):
        data.qpos[:], data.qvel[:], data.qacc[:] = q[k], qd[k], qdd[k]
        mujoco.mj_inverse(model, data)
        out[k] = data.qfrc_inverse
    return out
