"""MCAP logs: one file per run, written as the run goes, read back checked, recovered after a crash.

Layout of ``run.mcap`` (SPEC "The run log"): metadata ``ikbench`` (versions, command line),
attachment ``models/arm4dof.xml`` (the exact model text), ikbench's JSON channels
(``/ikbench/config``, ``/ikbench/generation``, ``/ikbench/best``, ``/ikbench/result``,
``/ikbench/start``; schemas in :mod:`ikbench.schemas`), Foxglove's protobuf channels of the planned
arm (``/plan/tf``, ``/plan/tf_static``, ``/plan/scene``, ``/plan/joint_states``) and ``/log``
(:mod:`ikbench.scene`), the URDF on ``/robot_description``; one deterministic timeline
(:mod:`~ikbench.runlog.write`). :mod:`~ikbench.runlog.write` writes them, :mod:`~ikbench.runlog.read`
reads and recovers.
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
    MOTION_START_S,
    PLAN,
    PLAYBACK_RATE_HZ,
    SEARCH_SPAN_S,
    SIM,
    TOPIC_BEST,
    TOPIC_CONFIG,
    TOPIC_FRONT,
    TOPIC_GENERATION,
    TOPIC_LOG,
    TOPIC_RESULT,
    TOPIC_ROBOT_DESCRIPTION,
    TOPIC_START,
    WHOLE_FILE_CHUNK_SIZE,
    ArmTopics,
    McapLog,
    foxglove_layout,
    layout_for,
    to_json,
    versions,
)

__all__ = [
    "CHUNK_SIZE",
    "MAX_CHUNK_BYTES",
    "METADATA_NAME",
    "MODEL_ATTACHMENT",
    "MOTION_START_S",
    "PLAN",
    "PLAYBACK_RATE_HZ",
    "SEARCH_SPAN_S",
    "SIM",
    "TOPIC_BEST",
    "TOPIC_CONFIG",
    "TOPIC_FRONT",
    "TOPIC_GENERATION",
    "TOPIC_LOG",
    "TOPIC_RESULT",
    "TOPIC_ROBOT_DESCRIPTION",
    "TOPIC_START",
    "WHOLE_FILE_CHUNK_SIZE",
    "ArmTopics",
    "LogContents",
    "McapLog",
    "RunLog",
    "foxglove_layout",
    "layout_for",
    "read_log",
    "read_run",
    "recover",
    "sampled",
    "to_json",
    "versions",
]
