"""MCAP logs: one file per run, written as the run goes, read back checked, recovered after a crash.

Layout of ``run.mcap`` (SPEC "The run log"): metadata ``ikbench`` (versions, command line),
attachment ``models/arm4dof.xml`` (the exact model text), ikbench's JSON channels
(``/ikbench/config``, ``/ikbench/generation``, ``/ikbench/best``, ``/ikbench/result``,
``/ikbench/start``; schemas in :mod:`ikbench.schemas`) and Foxglove's protobuf channels (``/tf``,
``/scene``, ``/joint_states``, ``/log``; :mod:`ikbench.scene`). Times are nanoseconds since the
Unix epoch. :mod:`~ikbench.runlog.write` writes them, :mod:`~ikbench.runlog.read` reads and recovers.
"""

from ikbench.runlog.read import (
    MAX_CHUNK_BYTES,
    LogContents,
    RunLog,
    read_log,
    read_run,
    recover,
    sampled,
)
from ikbench.runlog.write import (
    CHUNK_SIZE,
    METADATA_NAME,
    MODEL_ATTACHMENT,
    PLAYBACK_RATE_HZ,
    TOPIC_BEST,
    TOPIC_CONFIG,
    TOPIC_FRONT,
    TOPIC_GENERATION,
    TOPIC_JOINT_STATES,
    TOPIC_LOG,
    TOPIC_RESULT,
    TOPIC_SCENE,
    TOPIC_START,
    TOPIC_TF,
    WHOLE_FILE_CHUNK_SIZE,
    McapLog,
    foxglove_layout,
    to_json,
    versions,
)

__all__ = [
    "CHUNK_SIZE",
    "MAX_CHUNK_BYTES",
    "METADATA_NAME",
    "MODEL_ATTACHMENT",
    "PLAYBACK_RATE_HZ",
    "TOPIC_BEST",
    "TOPIC_CONFIG",
    "TOPIC_FRONT",
    "TOPIC_GENERATION",
    "TOPIC_JOINT_STATES",
    "TOPIC_LOG",
    "TOPIC_RESULT",
    "TOPIC_SCENE",
    "TOPIC_START",
    "TOPIC_TF",
    "WHOLE_FILE_CHUNK_SIZE",
    "LogContents",
    "McapLog",
    "RunLog",
    "foxglove_layout",
    "read_log",
    "read_run",
    "recover",
    "sampled",
    "to_json",
    "versions",
]
