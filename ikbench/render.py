"""An animation of a simulated motion drawn by MuJoCo's own renderer.

Headless machines render through EGL: ``ikbench/__init__.py`` sets MUJOCO_GL=egl when
there is no display, before MuJoCo is imported.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import subprocess
import tempfile
from collections.abc import Generator
from pathlib import Path

import mujoco
import numpy as np

from ikbench.arm import Arm
from ikbench.errors import InputError
from ikbench.files import current_umask, writable_file

FPS = 25
MAX_FRAMES = 300  # a longer motion plays real time at fewer frames (a file of a reasonable size)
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


def _frames(
    xml: str, t: np.ndarray, q: np.ndarray, target: np.ndarray, times: np.ndarray
) -> Generator[np.ndarray, None, None]:
    """Each frame ``(H, W, 3)`` uint8 of the motion at ``times``, rendered one at a time (none is kept)."""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "effector")
    arm = Arm.from_xml(xml)
    points = np.concatenate([arm.joint_positions(q).reshape(-1, 3), np.asarray(target, dtype=float)[None]])
    camera = _camera(points, q)
    trail: list[np.ndarray] = []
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
            yield renderer.render()


def _palette(frame: np.ndarray, path: Path) -> None:
    """A GIF's 256 colours, chosen from the first frame (the scene's colours: the floor, the arm, the
    target, the trail), as the 16 x 16 image ffmpeg's ``paletteuse`` reads."""
    from PIL import Image

    colours = np.asarray((Image.fromarray(frame).quantize(colors=256).getpalette() or [])[: 3 * 256], dtype=np.uint8)
    colours = np.pad(colours, (0, 3 * 256 - len(colours)))
    Image.fromarray(colours.reshape(16, 16, 3)).save(path)


def render_motion(xml: str, t: np.ndarray, q: np.ndarray, target: np.ndarray, path: str | Path) -> Path:
    """Render configurations ``q`` ``(K, 4)`` at times ``t`` (s) to ``path`` (.gif or .mp4).

    The links are drawn by the model's visual capsules; the target is a red sphere and the
    effector's path so far a trail of small blue spheres. Frames are streamed to ffmpeg as they are
    rendered (the memory does not grow with the motion), into a temporary file renamed over ``path``.
    """
    path = writable_file(check_render_path(path))
    try:
        import imageio_ffmpeg  # type: ignore[import-untyped]
    except ImportError:
        raise InputError("--render needs imageio-ffmpeg: pip install 'ikbench[render]'") from None
    count = min(round(float(t[-1]) * FPS) + 1, MAX_FRAMES)
    times = np.linspace(0.0, float(t[-1]), max(count, 2))
    fps = 1.0 / float(times[1] - times[0])  # each frame shows this much of the motion: real time playback
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(handle)
    temporary = Path(name)
    palette = temporary.with_suffix(".palette.png")
    frames = _frames(xml, t, q, target, times)
    try:
        first = next(frames)
        height, width = first.shape[:2]
        command = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error"]
        command += ["-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", f"{fps:.6g}", "-i", "-"]
        if path.suffix.lower() == ".gif":
            _palette(first, palette)
            command += ["-i", str(palette), "-lavfi", "[0:v][1:v]paletteuse=dither=bayer", "-loop", "0"]
        else:
            command += ["-c:v", "libx264", "-pix_fmt", "yuv420p", "-movflags", "+faststart"]
        encoder = subprocess.Popen([*command, str(temporary)], stdin=subprocess.PIPE, stderr=subprocess.PIPE)
        assert encoder.stdin is not None
        try:
            for frame in itertools.chain([first], frames):
                encoder.stdin.write(np.ascontiguousarray(frame).tobytes())
        except BrokenPipeError:
            pass  # ffmpeg stopped: its message follows
        finally:
            encoder.stdin.close()
            error = encoder.stderr.read() if encoder.stderr is not None else b""  # -loglevel error: a few lines
            encoder.wait()
        if encoder.returncode != 0:
            raise InputError(f"--render {path.name}: ffmpeg failed: {error.decode(errors='replace').strip()[-300:]}")
        os.chmod(temporary, 0o666 & ~current_umask())
        os.replace(temporary, path)
    finally:
        frames.close()
        for leftover in (temporary, palette):
            with contextlib.suppress(OSError):
                leftover.unlink()
    return path
