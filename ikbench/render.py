"""An animation of a simulated motion drawn by MuJoCo's own renderer.

Headless machines render through EGL: ``ikbench/__init__.py`` sets MUJOCO_GL=egl when
there is no display, before MuJoCo is imported.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np

from ikbench.arm import Arm
from ikbench.errors import InputError
from ikbench.files import write_atomic

FPS = 25
MAX_FRAMES = 300  # frames are held in memory (0.9 MB each): a longer motion plays real time at fewer frames
SIZE = (480, 640)  # height, width in pixels
FORMATS = (".gif", ".mp4")
TRAIL_POINTS = 60  # effector positions drawn as the trail, at most


def check_render_path(path: str | Path) -> Path:
    """The animation's path if its type is one we write (.gif, .mp4); InputError before any work if not."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise InputError(f"--render: file must end in {' or '.join(FORMATS)}, got {path.name!r}")
    if path.is_dir():
        raise InputError(f"--render: {path} is a folder, not a file")
    folder = next((p for p in path.resolve().parents if p.exists()), None)
    if folder is None or not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"--render: {path} cannot be written (its folder {folder} is not a writable folder)")
    if str(path.resolve()).startswith("/proc/") or str(path.resolve()).startswith("/sys/"):
        raise InputError(f"--render: {path} is in a system folder, not one for files")
    return path


def _camera(points: np.ndarray, q: np.ndarray) -> mujoco.MjvCamera:
    """A camera that frames ``points`` ``(K, 3)`` m (the arm over the whole motion, its base and the
    target), looking across the plane the arm moves in."""
    camera = mujoco.MjvCamera()
    low, high = points.min(axis=0), points.max(axis=0)
    camera.lookat[:] = 0.5 * (low + high)
    camera.distance = 1.5 * float(np.max(high - low))  # MuJoCo's 45 degree field of view
    camera.azimuth = float(np.degrees(np.mean(q[:, 0]))) + 90.0  # side-on to the mean plane of the motion
    camera.elevation = -20.0
    return camera


def _marker(scene: mujoco.MjvScene, position: np.ndarray, radius: float, rgba: tuple[float, ...]) -> None:
    if scene.ngeom < scene.maxgeom:
        mujoco.mjv_initGeom(
            scene.geoms[scene.ngeom],
            mujoco.mjtGeom.mjGEOM_SPHERE,
            np.array([radius, 0, 0]),
            np.asarray(position, dtype=float),
            np.eye(3).ravel(),
            np.array(rgba, dtype=np.float32),
        )
        scene.ngeom += 1


def render_motion(xml: str, t: np.ndarray, q: np.ndarray, target: np.ndarray, path: str | Path) -> Path:
    """Render configurations ``q`` ``(K, 4)`` at times ``t`` (s) to ``path`` (.gif or .mp4).

    The links are drawn by the model's visual capsules; the target is a red sphere and the
    effector's path so far a trail of small blue spheres.
    """
    path = check_render_path(path)
    try:
        import imageio.v3 as iio
    except ImportError:
        raise InputError("--render needs imageio: pip install 'ikbench[render]'") from None
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "effector")
    arm = Arm.from_xml(xml)
    points = np.concatenate([arm.joint_positions(q).reshape(-1, 3), np.asarray(target, dtype=float)[None]])
    camera = _camera(points, q)
    frames = []
    trail: list[np.ndarray] = []
    count = min(round(float(t[-1]) * FPS) + 1, MAX_FRAMES)
    times = np.linspace(0.0, float(t[-1]), max(count, 2))
    step_s = float(times[1] - times[0])  # each frame shows this much of the motion: real time playback
    with mujoco.Renderer(model, *SIZE) as renderer:
        for tk in times:
            k = min(int(np.searchsorted(t, tk)), len(t) - 1)
            data.qpos[:] = q[k]
            mujoco.mj_kinematics(model, data)
            trail.append(data.site_xpos[site].copy())
            renderer.update_scene(data, camera)
            _marker(renderer.scene, target, 0.08, (0.9, 0.2, 0.2, 0.8))
            for p in trail[:: max(1, len(trail) // TRAIL_POINTS)]:
                _marker(renderer.scene, p, 0.025, (0.2, 0.5, 0.95, 0.9))
            frames.append(renderer.render().copy())
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        gif = iio.imwrite("<bytes>", np.stack(frames), extension=".gif", duration=1000 * step_s, loop=0)
        return write_atomic(path, gif)
    try:
        movie = iio.imwrite("<bytes>", np.stack(frames), extension=".mp4", fps=1.0 / step_s, codec="libx264")
        return write_atomic(path, movie)
    except (ImportError, ValueError) as exc:  # imageio says "no backend" with a ValueError
        raise InputError(
            f"--render {path.name}: writing .mp4 needs imageio-ffmpeg (pip install 'ikbench[render]'): {exc}"
        ) from None
