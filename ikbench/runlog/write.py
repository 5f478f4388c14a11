"""Writing MCAP run logs: the topics, the writer (chunked, zstd, indexed, flushed as chunks complete).

Layout of ``run.mcap`` (SPEC "The run log"): metadata ``ikbench`` (versions, command
line) and, at close, ``ikbench.run`` (what the run was and how it ended), attachment
``models/arm4dof.xml`` (the exact model text), ikbench's JSON channels
(``/ikbench/config``, ``/ikbench/generation``, ``/ikbench/best``, ``/ikbench/result``,
``/ikbench/start``; schemas in :mod:`ikbench.schemas`) and Foxglove's protobuf channels
(the planned arm on ``/plan/tf``, ``/plan/tf_static``, ``/plan/scene``, ``/plan/joint_states``; the
arm's URDF on ``/robot_description``; events on ``/log``; :mod:`ikbench.scene`); ``validation.mcap``
has the simulated arm on ``/sim/…`` and ``/validation/…``.

One timeline, the same for both files and independent of when either was written: times
are nanoseconds since the Unix epoch, from the run's start (its origin, the wall clock when
the run began). The search fills the first :data:`SEARCH_SPAN_S` in proportion to its progress
(evaluations spent of the budget; an optimize run's refinements done), and the motion, planned
and simulated alike, plays from :data:`MOTION_START_S`. Each message's publish time is the
wall clock when it was written.

Files are what MCAP's own writers make and Foxglove expects: chunked, zstd-compressed,
with message indexes, a summary section and CRCs. While a run goes, chunks are small
(:data:`CHUNK_SIZE`, a generation's messages or two), and the file is flushed as each
chunk completes, so a crash loses at most the open chunk; what is written at once (the
playback) is one chunk (:meth:`McapLog.at_once`). Reading them back: :mod:`ikbench.runlog.read`.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from importlib import metadata as importlib_metadata
from importlib import resources
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from ikbench.errors import InputError
from ikbench.scene import ArmScene, log_message
from ikbench.schemas import SCHEMAS

MODEL_ATTACHMENT = "models/arm4dof.xml"
METADATA_NAME = "ikbench"
TOPIC_CONFIG = "/ikbench/config"
TOPIC_GENERATION = "/ikbench/generation"
TOPIC_BEST = "/ikbench/best"
TOPIC_RESULT = "/ikbench/result"
TOPIC_START = "/ikbench/start"
TOPIC_FRONT = "/ikbench/front"
TOPIC_LOG = "/log"
TOPIC_ROBOT_DESCRIPTION = "/robot_description"  # the URDF, where Foxglove and Lichtblick look for one
ROBOT_DESCRIPTION_SCHEMA = "std_msgs/String"  # {"data": text}: the players' robot-description message (schemas)
PLAYBACK_RATE_HZ = 100.0  # /…/tf and /…/joint_states messages per second of trajectory time
SEARCH_SPAN_S = 2.0  # log time of the whole search (s after the origin), filled in proportion to its progress
MOTION_START_S = 2.5  # log time (s after the origin) where the motion, planned and simulated, starts


@dataclass(frozen=True)
class ArmTopics:
    """The Foxglove topics of one arm in a log: moving frames, fixed frames, scene, joint states."""

    tf: str
    tf_static: str
    scene: str
    joint_states: str

    @classmethod
    def under(cls, root: str) -> ArmTopics:
        return cls(f"{root}/tf", f"{root}/tf_static", f"{root}/scene", f"{root}/joint_states")


PLAN = ArmTopics.under("/plan")  # the run's arm (run.mcap)
SIM = ArmTopics.under("/sim")  # MuJoCo's simulated arm (validation.mcap)
CHUNK_SIZE = 8 * 1024  # bytes: a generation or two (its record and best ~3 kB of JSON, a new best's scene
# and frames ~1.6 kB more)
WHOLE_FILE_CHUNK_SIZE = 1024 * 1024  # a log written in one go (validation.mcap): MCAP's default
MESSAGE_RECORD_BYTES = 31  # an MCAP message record's bytes beside its data (opcode, length, header)


def foxglove_layout() -> Path:
    """The Foxglove layout shipped with ikbench (valid in Foxglove and Lichtblick): the 3D panel in the
    world frame from a steady oblique view, plots of fitness, error and energy per generation, of the
    joint torques and angles, and the run's events (RosOut)."""
    return Path(str(resources.files("ikbench") / "layouts" / "foxglove-layout.json"))


SHIPPED_REACH_M = 3.0  # the shipped layout's view and floor are the 4-DOF arm's (L2 + L3 + L4)
PALETTE = ("#1f77b4", "#2ca02c", "#d62728", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22")


def layout_for(joints: int, reach: float, centre: np.ndarray, floor_z: float) -> dict:
    """The shipped layout made for another arm: each per-joint plot's series (its paths indexed ``[0]``..``[3]``)
    for ``joints`` joints, and the 3D view and the floor grid scaled to ``reach`` (m) about ``centre`` (m),
    the grid at ``floor_z`` (m), and each frame's axes to its links (a 40-joint chain's are 5 cm long)."""
    layout = json.loads(foxglove_layout().read_text())
    for config in layout["configById"].values():
        paths = config.get("paths")
        if not paths or not any("[0]" in p["value"] for p in paths):
            continue
        first = [p for p in paths if "[0]" in p["value"]]  # one joint's series (the plan; analytic and MuJoCo)
        config["paths"] = [
            {
                **p,
                "value": p["value"].replace("[0]", f"[{k}]"),
                "label": p["label"].replace("1", str(k + 1), 1),
                "color": PALETTE[k % len(PALETTE)],
            }
            for k in range(joints)
            for p in first
        ]
    view = layout["configById"]["3D!ikbench"]
    scale = reach / SHIPPED_REACH_M
    view["cameraState"]["distance"] = round(view["cameraState"]["distance"] * scale, 3)
    view["cameraState"]["target"] = [round(float(v), 3) for v in centre]
    view["scene"]["transforms"]["axisScale"] = round(min(1.0, 2.0 * reach / joints), 3)  # 1: the player's own
    grid = view["layers"]["grid-foot"]
    grid.update(position=[0, 0, floor_z], size=round(2.0 * reach, 2), label=f"floor (z = {floor_z:g} m)")
    return layout


@lru_cache(maxsize=1)
def versions() -> dict[str, str]:
    """Versions of ikbench, its main dependencies and Python (read once: the package metadata is slow)."""
    out = {}
    for name in ("ikbench", "mujoco", "numpy", "deap", "scipy", "mcap"):
        try:
            out[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            out[name] = "unknown"
    out["python"] = platform.python_version()
    return out


def _json_default(obj: object) -> object:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.floating | np.integer | np.bool_):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def to_json(obj: object) -> bytes:
    """Compact JSON bytes (numpy arrays as lists; NaN/inf refused)."""
    return json.dumps(obj, default=_json_default, allow_nan=False, separators=(",", ":")).encode()


class _NamingTheFile:
    """A context in which a failed write (a full disk) says which file: the chunks already on disk stay
    readable. One per log, entered for every message (a generator's context costs several times more)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> None:
        return None

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, traceback: object) -> None:
        if isinstance(exc, OSError) and exc.filename is None:
            raise OSError(exc.errno, exc.strerror, str(self.path)) from exc


class McapLog:
    """An MCAP run log: JSON and Foxglove protobuf channels, the model attached; channels made on first use."""

    def __init__(
        self,
        path: str | Path,
        model_xml: str,
        command_line: list[str] | None = None,
        chunk_size: int = CHUNK_SIZE,
        schemas: dict[str, dict] | None = None,
        origin_ns: int | None = None,
    ) -> None:
        """``chunk_size``: small for a log written as a run goes (a crash loses one chunk), larger for
        one written at once (better compression). ``schemas``: JSON Schemas by name beyond
        :data:`ikbench.schemas.SCHEMAS` (the run's config). ``origin_ns``: the timeline's origin
        (a validation log takes its run's), by default the wall clock now."""
        self.path = Path(path)
        self._naming_the_file = _NamingTheFile(self.path)
        try:
            self._file: IO[bytes] = self.path.open("xb")  # exclusive creation: a log is never overwritten
        except FileExistsError:
            raise InputError(f"{self.path} already exists; choose another --out (nothing was overwritten)") from None
        except OSError as exc:
            raise InputError(f"cannot create the log {self.path}: {exc.strerror or exc}") from None
        # The writer's own limit is the whole-file one: this log ends its chunks itself (_add), at
        # ``chunk_size`` while a run goes and in one chunk for what is written at once (:meth:`at_once`).
        self._writer = Writer(
            self._file,
            chunk_size=max(chunk_size, WHOLE_FILE_CHUNK_SIZE),
            compression=CompressionType.ZSTD,
            enable_crcs=True,
        )
        self._writer.start(profile="", library=f"ikbench {versions()['ikbench']}")
        self.chunk_size = chunk_size
        self._open_bytes = 0  # message bytes in the open chunk
        self._whole = False
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._json_schemas = {**SCHEMAS, **(schemas or {})}
        self.origin_ns = time.time_ns() if origin_ns is None else int(origin_ns)
        self.last_ns = self.origin_ns
        meta = dict(versions())
        meta["command_line"] = json.dumps(command_line if command_line is not None else sys.argv)
        self._writer.add_metadata(METADATA_NAME, meta)
        now = time.time_ns()
        self._writer.add_attachment(now, now, MODEL_ATTACHMENT, "application/xml", model_xml.encode())
        self._flushed = self._file.tell()
        self._file.flush()
        self.closed = False

    def _channel(self, topic: str, schema: str, encoding: str, register: Any) -> int:
        if topic not in self._channels:
            if schema not in self._schemas:
                self._schemas[schema] = register()
            self._channels[topic] = self._writer.register_channel(topic, encoding, self._schemas[schema])
        return self._channels[topic]

    def at(self, seconds: float) -> int:
        """The log time ``seconds`` after the origin (ns)."""
        return self.origin_ns + round(float(seconds) * 1e9)

    def _add(self, channel: int, ns: int | None, data: bytes) -> None:
        ns = self.last_ns if ns is None else int(ns)  # unstamped: with the latest message
        self._writer.add_message(channel, log_time=ns, data=data, publish_time=time.time_ns())
        self.last_ns = max(self.last_ns, ns)
        self._open_bytes += MESSAGE_RECORD_BYTES + len(data)
        if self._open_bytes > self.chunk_size and not self._whole:
            self.flush()  # the chunk is complete: on disk
        elif self._file.tell() != self._flushed:  # the writer completed one (its whole-file limit)
            self._file.flush()
            self._flushed = self._file.tell()

    @contextmanager
    def at_once(self) -> Iterator[None]:
        """Messages written in one go (a playback) go into one chunk, finished and on disk at the end; what
        came before is put on disk first. Fewer, larger chunks: the same messages, read and compressed
        in fewer steps."""
        self.flush()
        self._whole = True
        try:
            yield
        finally:
            self._whole = False
        self.flush()

    def write(self, topic: str, schema: str, message: dict | bytes, ns: int | None = None) -> None:
        """Write one JSON message on ``topic`` (``schema`` a name of the log's JSON Schemas) at ``ns`` (by
        default the latest message's time); ``message`` a dict, or the bytes :func:`to_json` makes of one."""
        with self._naming_the_file:
            channel = self._channel(
                topic,
                schema,
                "json",
                lambda: self._writer.register_schema(schema, "jsonschema", to_json(self._json_schemas[schema])),
            )
            self._add(channel, ns, message if isinstance(message, bytes) else to_json(message))

    def write_proto(self, topic: str, message: Any, ns: int | None = None) -> None:
        """Write one Foxglove protobuf message on ``topic`` at ``ns``."""
        name = type(message).DESCRIPTOR.full_name
        with self._naming_the_file:
            channel = self._channel(topic, name, "protobuf", lambda: register_schema(self._writer, type(message)))
            self._add(channel, ns, message.SerializeToString())

    def event(self, level: str, text: str, ns: int | None = None) -> None:
        """A ``foxglove.Log`` event on ``/log`` (level info, warning or error), at ``ns`` or the latest time."""
        ns = self.last_ns if ns is None else ns
        self.write_proto(TOPIC_LOG, log_message(ns, level, text), ns)

    def robot(self, scene: ArmScene, topics: ArmTopics, urdf: str | None = None) -> None:
        """At the origin: the arm's fixed frames on ``topics.tf_static`` and, if given, its URDF on
        :data:`TOPIC_ROBOT_DESCRIPTION`."""
        self.write_proto(topics.tf_static, scene.static_transforms(self.origin_ns), self.origin_ns)
        if urdf is not None:
            self.write(TOPIC_ROBOT_DESCRIPTION, ROBOT_DESCRIPTION_SCHEMA, {"data": urdf}, self.origin_ns)

    def playback(
        self,
        scene: ArmScene,
        topics: ArmTopics,
        t: np.ndarray,
        q: np.ndarray,
        qd: np.ndarray,
        tau: np.ndarray,
        target: np.ndarray,
        start_ns: int,
        path: np.ndarray | None = None,
        ghost: tuple[float, float, float, float] | None = None,
    ) -> None:
        """The scene once, then the frames and joint states for ``q``, ``qd``, ``tau`` ``(K, 4)`` at times
        ``t`` (s after ``start_ns``), on ``topics``. ``path`` ``(K', 3)`` m, if given, is drawn as the
        effector's path; ``ghost`` (RGBA), if given, draws the links too (:meth:`ArmScene.scene`)."""
        times = [start_ns + round(float(tk) * 1e9) for tk in t]
        with self.at_once():
            self.write_proto(topics.scene, scene.scene(target, start_ns, ghost=ghost, path=path), start_ns)
            for k, (ns, frames) in enumerate(zip(times, scene.motion(q, times), strict=True)):
                self.write_proto(topics.tf, frames, ns)
                self.write_proto(topics.joint_states, scene.joint_states(q[k], qd[k], tau[k], ns), ns)

    def add_metadata(self, name: str, values: dict[str, object]) -> None:
        """A metadata record ``name`` (values as text; MCAP metadata is string to string)."""
        with self._naming_the_file:
            self._writer.add_metadata(name, {k: str(v) for k, v in values.items()})

    def flush(self) -> None:
        """Finish the open chunk and put everything written so far on disk (a run's config and start,
        before its search: a run killed at any moment after this leaves a log that says what it was)."""
        with self._naming_the_file:
            self._writer.flush()
            self._file.flush()
            self._flushed = self._file.tell()
            self._open_bytes = 0

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; the file is then complete."""
        if not self.closed:
            self.closed = True
            with self._naming_the_file:
                try:
                    self._writer.finish()
                finally:
                    self._file.close()
