"""MCAP logs: one file per run, JSON messages, written as the run goes, read back checked.

Layout of ``run.mcap`` (SPEC "The run log"): metadata ``ikbench`` (versions, command
line), attachment ``models/arm4dof.xml`` (the exact model text), and the channels
``/ikbench/config``, ``/ikbench/generation``, ``/ikbench/best``, ``/ikbench/result``,
``/tf`` and ``/scene``. Times are nanoseconds. The writer does not chunk and flushes
after every message, so what was written is on disk whatever happens next.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from ikbench.errors import InputError
from ikbench.scene import FRAME_TRANSFORMS_SCHEMA, SCENE_UPDATE_SCHEMA, ArmScene

MODEL_ATTACHMENT = "models/arm4dof.xml"
METADATA_NAME = "ikbench"
TOPIC_CONFIG = "/ikbench/config"
TOPIC_GENERATION = "/ikbench/generation"
TOPIC_BEST = "/ikbench/best"
TOPIC_RESULT = "/ikbench/result"
TOPIC_START = "/ikbench/start"
TOPIC_TF = "/tf"
TOPIC_SCENE = "/scene"
PLAYBACK_RATE_HZ = 100.0  # /tf messages per second of trajectory time


def _ikbench_schema(title: str, description: str) -> dict:
    return {"title": title, "description": description, "type": "object"}


SCHEMAS: dict[str, dict] = {
    "ikbench.RunConfig": _ikbench_schema("ikbench.RunConfig", "Every setting of the run (degrees for start)"),
    "ikbench.Generation": _ikbench_schema("ikbench.Generation", "Figures of one generation"),
    "ikbench.Trajectory": _ikbench_schema("ikbench.Trajectory", "A trajectory: representation and samples (SI, rad)"),
    "ikbench.Result": _ikbench_schema("ikbench.Result", "The run's outcome and its best trajectory (SI, rad)"),
    "ikbench.OptimizeStart": _ikbench_schema("ikbench.OptimizeStart", "One start of the reference optimiser"),
    "ikbench.ValidationSummary": _ikbench_schema("ikbench.ValidationSummary", "MuJoCo validation figures"),
    "ikbench.TorqueSample": _ikbench_schema("ikbench.TorqueSample", "Analytic and MuJoCo torques at one sample"),
    "ikbench.SimulatedState": _ikbench_schema("ikbench.SimulatedState", "One step of MuJoCo's forward simulation"),
    "foxglove.FrameTransforms": FRAME_TRANSFORMS_SCHEMA,
    "foxglove.SceneUpdate": SCENE_UPDATE_SCHEMA,
}


def versions() -> dict[str, str]:
    """Versions of ikbench, its main dependencies and Python."""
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


class McapLog:
    """An MCAP file of JSON messages with the model attached; channels made on first use."""

    def __init__(self, path: str | Path, model_xml: str, command_line: list[str] | None = None) -> None:
        self.path = Path(path)
        self._file = self.path.open("wb")
        self._writer = Writer(self._file, use_chunking=False, compression=CompressionType.NONE)
        self._writer.start(profile="", library=f"ikbench {versions()['ikbench']}")
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        meta = versions()
        meta["command_line"] = json.dumps(command_line if command_line is not None else sys.argv)
        self._writer.add_metadata(METADATA_NAME, meta)
        now = time.time_ns()
        self._writer.add_attachment(now, now, MODEL_ATTACHMENT, "application/xml", model_xml.encode())
        self._file.flush()
        self.closed = False

    def write(self, topic: str, schema: str, message: dict, ns: int | None = None) -> None:
        """Write one JSON message on ``topic`` (``schema`` one of :data:`SCHEMAS`) at ``ns``."""
        if topic not in self._channels:
            if schema not in self._schemas:
                self._schemas[schema] = self._writer.register_schema(schema, "jsonschema", to_json(SCHEMAS[schema]))
            self._channels[topic] = self._writer.register_channel(topic, "json", self._schemas[schema])
        ns = time.time_ns() if ns is None else int(ns)
        self._writer.add_message(self._channels[topic], ns, to_json(message), ns)
        self._file.flush()

    def playback(
        self,
        scene: ArmScene,
        t: np.ndarray,
        q: np.ndarray,
        target: np.ndarray,
        start_ns: int,
        path: np.ndarray | None = None,
        prefix: str = "arm",
    ) -> None:
        """/scene once, then /tf for configurations ``q`` ``(K, 4)`` at times ``t`` (s) from ``start_ns``.

        ``path`` ``(K', 3)`` m, if given, is drawn as the effector's path.
        """
        self.write(TOPIC_SCENE, "foxglove.SceneUpdate", scene.scene(target, start_ns, prefix, path=path), start_ns)
        for tk, qk in zip(t, q, strict=True):
            ns = start_ns + round(float(tk) * 1e9)
            self.write(TOPIC_TF, "foxglove.FrameTransforms", scene.transforms(qk, ns), ns)

    def close(self) -> None:
        """Write the summary and footer; the file is then complete."""
        if not self.closed:
            self._writer.finish()
            self._file.close()
            self.closed = True


@dataclass
class LogContents:
    """Everything in an ikbench MCAP file, messages decoded from JSON, by topic."""

    path: Path
    metadata: dict[str, str]
    attachments: dict[str, bytes]
    messages: dict[str, list[dict]] = field(default_factory=dict)
    log_times: dict[str, list[int]] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)

    def one(self, topic: str) -> dict | None:
        """The last message on ``topic``, or None."""
        items = self.messages.get(topic)
        return items[-1] if items else None


def read_log(path: str | Path) -> LogContents:
    """Read and decode an ikbench MCAP file; InputError for a missing, foreign or damaged file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"log file not found: {path}")
    try:
        with path.open("rb") as f:
            reader = make_reader(f)
            contents = LogContents(path, {}, {})
            for record in reader.iter_metadata():
                contents.metadata.update({f"{record.name}.{k}": v for k, v in record.metadata.items()})
            for attachment in reader.iter_attachments():
                contents.attachments[attachment.name] = bytes(attachment.data)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                contents.messages.setdefault(channel.topic, []).append(json.loads(message.data))
                contents.log_times.setdefault(channel.topic, []).append(message.log_time)
                contents.schemas[channel.topic] = schema.name if schema is not None else ""
    except Exception as exc:
        # Damaged input surfaces as McapError, but also as struct, Unicode, JSON or
        # assertion errors from deep in the reader: all mean "not a readable log".
        raise InputError(f"{path} is not a readable MCAP file ({type(exc).__name__}: {exc})") from None
    return contents


@dataclass
class RunLog:
    """A run log read back: its config, per-generation records, bests and result."""

    path: Path
    metadata: dict[str, str]
    model_xml: str
    config: dict
    generations: list[dict]
    bests: list[dict]
    result: dict | None
    contents: LogContents = field(repr=False)

    @property
    def status(self) -> str:
        """ "completed", "interrupted", or "incomplete" when there is no result."""
        return self.result["status"] if self.result else "incomplete"

    def final_trajectory(self) -> dict:
        """The result's trajectory message, or the last best of a run with no result."""
        msg = self.result or (self.bests[-1] if self.bests else None)
        if msg is None:
            raise InputError(f"{self.path} has no trajectory yet (no {TOPIC_RESULT} or {TOPIC_BEST} message)")
        return msg


def read_run(path: str | Path) -> RunLog:
    """Read a ``run.mcap`` written by ``ikbench evolve``; InputError if it is not one."""
    contents = read_log(path)
    config = contents.one(TOPIC_CONFIG)
    if config is None or MODEL_ATTACHMENT not in contents.attachments:
        raise InputError(
            f"{contents.path} is an MCAP file but not an ikbench run log "
            f"(no {TOPIC_CONFIG} channel or {MODEL_ATTACHMENT} attachment)"
        )
    return RunLog(
        path=contents.path,
        metadata=contents.metadata,
        model_xml=contents.attachments[MODEL_ATTACHMENT].decode(),
        config=config,
        generations=contents.messages.get(TOPIC_GENERATION, []),
        bests=contents.messages.get(TOPIC_BEST, []),
        result=contents.one(TOPIC_RESULT),
        contents=contents,
    )
