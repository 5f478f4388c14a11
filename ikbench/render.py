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
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from ikbench.errors import InputError
from ikbench.files import current_umask, writable_file
from ikbench.model import STICK_RADIUS_M, STICK_RGBA, effector_site
from ikbench.robot import side_headings

if TYPE_CHECKING:
    from ikbench.chain import Chain
    from ikbench.robot import AnyArm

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


def _camera(points: np.ndarray, heading: float) -> mujoco.MjvCamera:
    """A camera that frames ``points`` ``(K, 3)`` m (the arm over the whole motion, its base and the
    target), looking across the vertical plane at ``heading`` (rad from x) the arm moves in."""
    camera = mujoco.MjvCamera()
    low, high = points.min(axis=0), points.max(axis=0)
    camera.lookat[:] = 0.5 * (low + high)
    camera.distance = 1.5 * float(np.max(high - low))  # MuJoCo's 45 degree field of view
    camera.azimuth = float(np.degrees(heading)) + 90.0  # side-on to the mean plane of the motion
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


def _sticks(scene: mujoco.MjvScene, joints: np.ndarray, segments: list[tuple[int, int]]) -> None:
    """Grey capsules between the points ``joints`` ``(J, 3)`` m that ``segments`` pair: a model with no geom
    MuJoCo draws (the Menagerie arms here carry no meshes) drawn as sticks."""
    for a, b in segments:
        if scene.ngeom >= scene.maxgeom or np.allclose(joints[a], joints[b]):
            continue
        geom = scene.geoms[scene.ngeom]
        rgba = np.array(STICK_RGBA, dtype=np.float32)
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, STICK_RADIUS_M, joints[a], joints[b])
        scene.ngeom += 1


def _segments(chain: Chain) -> list[tuple[int, int]]:
    """The pairs of :meth:`~ikbench.chain.Chain.joint_positions` a link joins: each hinge's anchor to its
    parent's, the effector to its link's anchor."""
    pairs = [(k, link.parent) for k, link in enumerate(chain.links) if link.parent >= 0]
    return [*pairs, (chain.joints, chain.effector_link)]


def _frames(
    arm: AnyArm, t: np.ndarray, q: np.ndarray, target: np.ndarray, times: np.ndarray
) -> Generator[np.ndarray, None, None]:
    """Each frame ``(H, W, 3)`` uint8 of the motion at ``times``, rendered one at a time (none is kept)."""
    model = mujoco.MjModel.from_xml_string(arm.xml)
    data = mujoco.MjData(model)
    site = effector_site(model)
    joints = arm.joint_positions(q)
    points = np.concatenate([joints.reshape(-1, 3), np.asarray(target, dtype=float)[None]])
    camera = _camera(points, float(np.mean(side_headings(arm, q, target))))
    plane = mujoco.mjtGeom.mjGEOM_PLANE
    drawn = any(model.geom_group[g] <= 2 and model.geom_type[g] != plane for g in range(model.ngeom))
    segments = [] if drawn or arm.closed_form else _segments(arm)  # type: ignore[arg-type]
    trail: list[np.ndarray] = []
    with mujoco.Renderer(model, *SIZE) as renderer:
        for tk in times:
            k = min(int(np.searchsorted(t, tk)), len(t) - 1)
            data.qpos[:] = q[k]
            mujoco.mj_kinematics(model, data)
            trail.append(data.site_xpos[site].copy())
            renderer.update_scene(data, camera)
            _sticks(renderer.scene, joints[k], segments)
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


def render_motion(arm: AnyArm, t: np.ndarray, q: np.ndarray, target: np.ndarray, path: str | Path) -> Path:
    """Render ``arm``'s configurations ``q`` ``(K, n)`` at times ``t`` (s) to ``path`` (.gif or .mp4).

    The links are drawn by the model's geoms (a model with none: grey sticks between its joints); the
    target is a red sphere and the effector's path so far a trail of small blue spheres. Frames are
    streamed to ffmpeg as they are rendered (the memory does not grow with the motion), into a temporary
    file renamed over ``path``.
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
    frames = _frames(arm, t, q, target, times)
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
