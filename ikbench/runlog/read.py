"""Reading MCAP run logs back: through their summary, or record by record when a crash cut them off
(keeping every complete record), and :func:`recover`, a complete, indexed copy of a cut file."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory

from ikbench.errors import InputError
from ikbench.files import current_umask, existing_file
from ikbench.runlog.write import (
    MODEL_ATTACHMENT,
    TOPIC_BEST,
    TOPIC_CONFIG,
    TOPIC_GENERATION,
    TOPIC_RESULT,
    WHOLE_FILE_CHUNK_SIZE,
    versions,
)
from ikbench.trajectory import time_grid, trajectory_from_dict

MAX_CHUNK_BYTES = 64 * 1024 * 1024  # a chunk's uncompressed size, read at most (a zstd bomb is refused)


@dataclass
class LogContents:
    """Everything in an ikbench MCAP file by topic: JSON messages as dicts, protobuf ones decoded."""

    path: Path
    metadata: dict[str, str]
    attachments: dict[str, bytes]
    messages: dict[str, list[Any]] = field(default_factory=dict)
    log_times: dict[str, list[int]] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)
    encodings: dict[str, str] = field(default_factory=dict)
    truncated: bool = False  # the file had no complete summary: read record by record
    damage: str = ""  # what stopped the scan of a truncated file

    def one(self, topic: str) -> Any:
        """The last message on ``topic``, or None."""
        items = self.messages.get(topic)
        return items[-1] if items else None

    @property
    def count(self) -> int:
        """Messages read, over all topics."""
        return sum(map(len, self.messages.values()))


class _JsonDecoderFactory(McapDecoderFactory):
    """Decodes ikbench's JSON channels to dicts."""

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Any:
        return json.loads if message_encoding == "json" else None


def _bounded(uncompressed_size: int, path: Path) -> None:
    """InputError for a chunk larger than any ikbench writes (a small file that would expand past memory)."""
    if uncompressed_size > MAX_CHUNK_BYTES:
        raise InputError(
            f"{path} holds a chunk of {uncompressed_size / 2**20:.0f} MiB uncompressed; ikbench writes at most "
            f"{WHOLE_FILE_CHUNK_SIZE // 2**20} MiB a chunk, and reads at most {MAX_CHUNK_BYTES // 2**20}"
        )


def _records(f: IO[bytes], path: Path) -> Iterator[Any]:
    """Every record of an MCAP stream, chunks opened; stops (raising) at the first damaged one."""
    for record in StreamReader(f, skip_magic=False, emit_chunks=True).records:
        if isinstance(record, Chunk):
            _bounded(record.uncompressed_size, path)
            yield from breakup_chunk(record, validate_crc=True)
        else:
            yield record


def _add_message(contents: LogContents, schema: Schema | None, channel: Channel, message: Message, value: Any) -> None:
    topic = channel.topic
    contents.messages.setdefault(topic, []).append(value)
    contents.log_times.setdefault(topic, []).append(message.log_time)
    contents.schemas[topic] = schema.name if schema is not None else ""
    contents.encodings[topic] = channel.message_encoding


def _scan(contents: LogContents, f: IO[bytes]) -> None:
    """Read a file record by record, keeping every complete one (a file cut off by a crash)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    factories = [DecoderFactory(), _JsonDecoderFactory()]
    try:
        for record in _records(f, contents.path):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message) and record.channel_id in channels:
                channel = channels[record.channel_id]
                schema = schemas.get(channel.schema_id)
                decoders = (d.decoder_for(channel.message_encoding, schema) for d in factories)
                decode = next((d for d in decoders if d is not None), bytes)
                _add_message(contents, schema, channel, record, decode(record.data))
            elif isinstance(record, Metadata):
                contents.metadata.update({f"{record.name}.{k}": v for k, v in record.metadata.items()})
            elif isinstance(record, Attachment):
                contents.attachments[record.name] = bytes(record.data)
    except InputError:
        raise
    except Exception as exc:  # the cut: whatever the reader raises on a partial record
        contents.damage = f"{type(exc).__name__}: {exc}"


def recover(path: str | Path, out: str | Path) -> dict:
    """A complete, indexed MCAP file at ``out`` holding every complete record of ``path`` (a log cut off
    by a crash, which players refuse): what ``mcap recover`` does. Returns what was recovered.

    Schemas, channels, messages (with their times), attachments and metadata are copied as they
    are; the copy has a summary, chunk and message indexes and CRCs. ``out`` is never overwritten.
    """
    path, out = existing_file(path, "MCAP log file"), Path(out)
    if out.exists() or out.is_symlink():
        raise InputError(f"{out} already exists; choose another output (nothing was overwritten)")
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    counts = {"messages": 0, "attachments": 0, "metadata": 0}
    damage = ""
    import tempfile

    # created exclusively, under a name of its own: a file or a link planted beside ``out`` is never written
    handle, name = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".partial")
    partial = Path(name)
    try:
        with os.fdopen(handle, "wb") as sink, path.open("rb") as source:
            os.chmod(partial, 0o666 & ~current_umask())  # mkstemp's 0600 would hide the copy from everyone else
            if source.read(8) != b"\x89MCAP0\r\n":
                raise InputError(f"{path} is not an MCAP file (no MCAP magic at its start)")
            source.seek(0)
            writer = Writer(sink, chunk_size=WHOLE_FILE_CHUNK_SIZE, compression=CompressionType.ZSTD)
            writer.start(profile="", library=f"ikbench {versions()['ikbench']} (recovered)")
            try:
                for record in _records(source, path):
                    if isinstance(record, Schema):
                        schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                    elif isinstance(record, Channel) and record.schema_id in schemas:
                        channels[record.id] = writer.register_channel(
                            record.topic, record.message_encoding, schemas[record.schema_id], record.metadata
                        )
                    elif isinstance(record, Message) and record.channel_id in channels:
                        writer.add_message(
                            channels[record.channel_id],
                            record.log_time,
                            record.data,
                            record.publish_time,
                            record.sequence,
                        )
                        counts["messages"] += 1
                    elif isinstance(record, Attachment):
                        writer.add_attachment(
                            record.create_time, record.log_time, record.name, record.media_type, record.data
                        )
                        counts["attachments"] += 1
                    elif isinstance(record, Metadata):
                        writer.add_metadata(record.name, dict(record.metadata))
                        counts["metadata"] += 1
            except InputError:
                raise
            except Exception as exc:  # the cut: whatever the reader raises on a partial record
                damage = f"{type(exc).__name__}: {exc}"
            writer.finish()
        os.link(partial, out)  # refuses an ``out`` that appeared meanwhile: never overwritten
    finally:
        with suppress(OSError):
            partial.unlink()
    return {"source": str(path), "recovered": str(out), **counts, "cut": damage or "none (the file was complete)"}


def read_log(path: str | Path) -> LogContents:
    """Read and decode an ikbench MCAP file; InputError for a missing or foreign file.

    A file without a readable summary (cut off by a crash) is scanned record by record:
    ``truncated`` is then set and every complete message is kept.
    """
    path = existing_file(path, "MCAP log file")
    contents = LogContents(path, {}, {})
    try:
        with path.open("rb") as f:
            head = f.read(8)
            if len(head) < 8 and b"\x89MCAP0\r\n".startswith(head):
                raise InputError(f"{path} is empty or was cut off before its header: nothing to read or recover")
            if head != b"\x89MCAP0\r\n":
                raise InputError(f"{path} is not an MCAP file (no MCAP magic at its start)")
            f.seek(0)
            try:
                reader = make_reader(f, decoder_factories=[DecoderFactory(), _JsonDecoderFactory()])
                summary = reader.get_summary()
                for index in summary.chunk_indexes if summary is not None else ():
                    _bounded(index.uncompressed_size, path)
                for record in reader.iter_metadata():
                    contents.metadata.update({f"{record.name}.{k}": v for k, v in record.metadata.items()})
                for attachment in reader.iter_attachments():
                    contents.attachments[attachment.name] = bytes(attachment.data)
                for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
                    _add_message(contents, schema, channel, message, decoded)
            except InputError:
                raise
            except Exception:  # no summary, a damaged index, a cut file: scan what is there
                contents = LogContents(path, {}, {}, truncated=True)
                f.seek(0)
                _scan(contents, f)
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror or exc}") from None
    except McapError as exc:
        raise InputError(f"{path} is not a readable MCAP file ({exc})") from None
    if contents.truncated and contents.count == 0 and not contents.attachments:
        raise InputError(f"{path} is not a readable MCAP file ({contents.damage or 'no complete record'})")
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
        """The result's status ("completed", "interrupted"); "truncated" for a file cut off by a crash
        before its result, "incomplete" for a complete file with no result."""
        if self.result:
            return str(self.result["status"])
        return "truncated" if self.contents.truncated else "incomplete"

    @property
    def origin_ns(self) -> int:
        """The origin of the run's timeline (ns): the time of its config, its first message."""
        times = self.contents.log_times.get(TOPIC_CONFIG) or [t for v in self.contents.log_times.values() for t in v]
        return min(times, default=0)

    @property
    def recovery(self) -> str:
        """For a file cut off by a crash: what was recovered (empty for a complete file)."""
        if not self.contents.truncated:
            return ""
        last = f", up to generation {self.generations[-1]['index']}" if self.generations else ""
        return f"truncated: recovered {self.contents.count} messages{last}"

    def latest_trajectory(self) -> dict:
        """The result's trajectory message, or the last best of a run with no result."""
        msg = self.result or (self.bests[-1] if self.bests else None)
        if msg is None:
            raise InputError(f"{self.path} has no trajectory yet (no {TOPIC_RESULT} or {TOPIC_BEST} message)")
        return msg


def sampled(msg: dict, samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """t ``(N,)`` s and q, qd, qdd ``(N, 4)`` at the samples of an ``ikbench.Trajectory`` message.

    The logged samples when the message has them (a result), else rebuilt from its
    representation at the ``samples`` sample times (a generation's best).
    """
    rows = msg.get("samples")
    if rows:
        t, q, qd, qdd = (np.asarray([r[k] for r in rows], dtype=float) for k in ("t", "q", "qd", "qdd"))
        return t, q, qd, qdd
    traj = trajectory_from_dict(msg["representation"])
    t = time_grid(samples, traj.duration)
    q, qd, qdd = traj.evaluate(t)
    return t, q, qd, qdd


def read_run(path: str | Path) -> RunLog:
    """Read a ``run.mcap`` written by ``ikbench evolve`` or ``optimize``; InputError if it is not one."""
    contents = read_log(path)
    config = contents.one(TOPIC_CONFIG)
    if (config is None or MODEL_ATTACHMENT not in contents.attachments) and contents.truncated:
        raise InputError(
            f"{contents.path} was cut off before its config and model were complete: it holds no run to read "
            f"({contents.count} messages recovered)"
        )
    if config is None or MODEL_ATTACHMENT not in contents.attachments:
        raise InputError(
            f"{contents.path} is an MCAP file but not an ikbench run log "
            f"(no {TOPIC_CONFIG} channel or {MODEL_ATTACHMENT} attachment)"
        )
    try:
        model_xml = contents.attachments[MODEL_ATTACHMENT].decode()
    except UnicodeDecodeError:
        raise InputError(f"{contents.path}: the attachment {MODEL_ATTACHMENT} is not UTF-8 text") from None
    return RunLog(
        path=contents.path,
        metadata=contents.metadata,
        model_xml=model_xml,
        config=config,
        generations=contents.messages.get(TOPIC_GENERATION, []),
        bests=contents.messages.get(TOPIC_BEST, []),
        result=contents.one(TOPIC_RESULT),
        contents=contents,
    )
