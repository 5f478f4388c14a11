"""Finding and loading the MuJoCo model file: the one source of the arm's parameters."""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import mujoco

MODEL_NAME = "arm4dof.xml"


SHIPPED_ARMS = {"arm4dof": "effector", "panda": "attachment_site", "ur5e": "attachment_site"}  # name -> effector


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
