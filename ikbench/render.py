"""An animation of a simulated motion drawn by MuJoCo's own renderer.

Headless machines render through EGL: ``ikbench/__init__.py`` sets MUJOCO_GL=egl when
there is no display, before MuJoCo is imported.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from ikbench.errors import InputError

FPS = 25
SIZE = (480, 640)  # height, width in pixels
FORMATS = (".gif", ".mp4")


def render_motion(xml: str, t: np.ndarray, q: np.ndarray, target: np.ndarray, path: str | Path) -> Path:
    """Render configurations ``q`` ``(K, 4)`` at times ``t`` (s) to ``path`` (.gif or .mp4), target marked."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise InputError(f"--render: file must end in {' or '.join(FORMATS)}, got {path.name!r}")
    try:
        import imageio.v3 as iio
    except ImportError:
        raise InputError("--render needs imageio: pip install 'ikbench[render]'") from None
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    camera = mujoco.MjvCamera()
    camera.lookat[:] = (0.5, 0.5, 0.5)
    camera.distance, camera.azimuth, camera.elevation = 6.0, 135.0, -20.0
    frames = []
    times = np.arange(0.0, t[-1] + 1e-9, 1.0 / FPS)
    with mujoco.Renderer(model, *SIZE) as renderer:
        for tk in times:
            k = min(int(np.searchsorted(t, tk)), len(t) - 1)
            data.qpos[:] = q[k]
            mujoco.mj_kinematics(model, data)
            renderer.update_scene(data, camera)
            scene = renderer.scene
            if scene.ngeom < scene.maxgeom:
                mujoco.mjv_initGeom(
                    scene.geoms[scene.ngeom],
                    mujoco.mjtGeom.mjGEOM_SPHERE,
                    np.array([0.08, 0, 0]),
                    np.asarray(target, dtype=float),
                    np.eye(3).ravel(),
                    np.array([0.9, 0.2, 0.2, 0.8], dtype=np.float32),
                )
                scene.ngeom += 1
            frames.append(renderer.render().copy())
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        iio.imwrite(path, np.stack(frames), duration=1000 / FPS, loop=0)
        return path
    try:
        iio.imwrite(path, np.stack(frames), fps=FPS, codec="libx264")
    except (ImportError, ValueError) as exc:  # imageio says "no backend" with a ValueError
        raise InputError(
            f"--render {path.name}: writing .mp4 needs imageio-ffmpeg (pip install 'ikbench[render]'): {exc}"
        ) from None
    return path
