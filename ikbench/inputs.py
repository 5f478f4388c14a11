"""The boundary for run logs from anywhere: a log is checked against ikbench's own schemas and bounds
before any of it is used.

``validate`` and ``plot`` read logs that others made, by hand or by a fuzzer: every JSON message of a
run is checked against the JSON Schema ikbench defines for its channel (not the one the file
carries), the config against the same checks and bounds as settings people write
(:func:`ikbench.config.make_config`), and the trajectory to be replayed against the config (its
samples, duration, finite angles within the joint limits), so that a crafted file is refused with
the file, the channel and the field named, never a traceback, a hang or an allocation past the
machine.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ikbench.config import CONFIG_SCHEMA, RunConfig, make_config
from ikbench.errors import InputError
from ikbench.robot import DEFAULT_MODEL, arm_from_xml
from ikbench.runlog import TOPIC_BEST, TOPIC_CONFIG, TOPIC_GENERATION, TOPIC_RESULT, RunLog, read_run
from ikbench.schemas import SCHEMAS
from ikbench.trajectory import time_grid

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

LIMIT_SLACK = 1e-6  # rad: a logged angle this far past a joint limit is round-off, farther is not a plan
# A logged velocity or acceleration beyond these is no plan: the settings' extremes (1000 samples in 0.01 s,
# angles within 2 pi) reach about 1e9 rad/s and 1e14 rad/s^2, and the torques of these stay finite numbers.
MAX_SPEED = 1e10  # rad/s
MAX_ACCELERATION = 1e16  # rad/s^2


def check_schema(message: object, schema: dict, where: str) -> None:
    """InputError naming ``where`` and the first failing field unless ``message`` meets the JSON Schema."""
    from jsonschema import Draft202012Validator

    error = next(iter(sorted(Draft202012Validator(schema).iter_errors(message), key=lambda e: e.path)), None)
    if error is not None:
        field = "/".join(str(p) for p in error.absolute_path) or "the message"
        raise InputError(f"{where}: {field}: {error.message[:200]}")


def _finite(value: Any, where: str) -> None:
    """InputError if a number in ``value`` is NaN or infinite (JSON readers accept them; ikbench writes none)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise InputError(f"{where}: a number is {value} (NaN and infinity are not values a run logs)")
    if isinstance(value, dict):
        for k, v in value.items():
            _finite(v, f"{where}/{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _finite(v, f"{where}/{i}")


def checked_run(path: str | Path) -> tuple[RunLog, RunConfig, AnyArm]:
    """A run log read and checked, its config as a checked :class:`RunConfig` and the arm of its attached
    model; InputError naming the file, the channel and the field otherwise."""
    run = read_run(path)
    where = str(run.path)
    arm = attached_arm(run)
    check_schema(run.config, CONFIG_SCHEMA, f"{where}: {TOPIC_CONFIG}")
    try:
        cfg = make_config({k: v for k, v in run.config.items() if v is not None}, arm)  # the target within its reach
    except InputError as exc:
        raise InputError(f"{where}: {TOPIC_CONFIG}: {exc}") from None
    for topic, name, messages in (
        (TOPIC_GENERATION, "ikbench.Generation", run.generations),
        (TOPIC_BEST, "ikbench.Trajectory", run.bests),
        (TOPIC_RESULT, "ikbench.Result", [run.result] if run.result is not None else []),
    ):
        for i, message in enumerate(messages):
            _finite(message, f"{where}: {topic}[{i}]")
            check_schema(message, SCHEMAS[name], f"{where}: {topic}[{i}]")
    if run.result is not None or run.bests:
        topic = TOPIC_RESULT if run.result else TOPIC_BEST
        _check_trajectory(run.latest_trajectory(), cfg, arm, f"{where}: {topic}")
    return run, cfg, arm


def attached_arm(run: RunLog) -> AnyArm:
    """The arm of the model a log carries; InputError naming the file if it cannot be used."""
    try:
        return arm_from_xml(run.model_xml, str(run.config.get("model", DEFAULT_MODEL)))
    except ValueError as exc:
        raise InputError(f"{run.path}: the attached model cannot be used ({str(exc)[:300]})") from None


def _check_trajectory(message: dict, cfg: RunConfig, arm: AnyArm, where: str) -> None:
    """The trajectory a reader will rebuild and replay: of the config's duration and samples, every
    angle finite and within the joint limits of the attached model."""
    rep = message["representation"]
    part = "knots" if rep["kind"] == "spline" else "coefficients"
    if part not in rep:
        raise InputError(f"{where}: representation of kind {rep['kind']} has no {part}")
    p = cfg.problem
    if not math.isclose(float(rep["duration"]), p.duration, rel_tol=1e-12):
        raise InputError(f"{where}: representation/duration {rep['duration']} s is not the config's {p.duration} s")
    if rep.get("boundary") not in (None, p.boundary):
        raise InputError(f"{where}: representation/boundary {rep.get('boundary')!r} is not the config's")
    if rep["kind"] == "spline" and len(rep["knots"]) != p.samples:
        raise InputError(f"{where}: representation has {len(rep['knots'])} knots, the config {p.samples} samples")
    if rep["kind"] == "polynomial" and len(rep["coefficients"]) > int(cfg.to_dict()["coefficients"]) + 1:
        raise InputError(f"{where}: representation has more coefficients than the config's degree allows")
    rows = message.get("samples")  # a result's; a generation's best has none (its representation rebuilds them)
    if rows is not None and len(rows) != p.samples:
        raise InputError(f"{where}: samples has {len(rows)} entries, the config {p.samples}")
    rows = rows or []
    vectors = [(f"knots[{k}]/q", r["q"]) for k, r in enumerate(rep.get("knots", []))]
    vectors += [(f"coefficients[{k}]/a", r["a"]) for k, r in enumerate(rep.get("coefficients", []))]
    vectors += [(f"samples[{k}]/{f}", r[f]) for k, r in enumerate(rows) for f in ("q", "qd", "qdd", "torque") if f in r]
    for name, vector in vectors:
        if len(vector) != arm.joints:
            raise InputError(f"{where}: {name} has {len(vector)} entries; the attached arm has {arm.joints} joints")
    for k, (row, t) in enumerate(zip(rows, time_grid(p.samples, p.duration)[: len(rows)], strict=True)):
        if not math.isclose(row["t"], t, rel_tol=1e-9, abs_tol=1e-12 * p.duration):
            raise InputError(f"{where}: samples[{k}]/t = {row['t']} s is not the config's sample time {t:.12g} s")
        for field, bound, unit in (("qd", MAX_SPEED, "rad/s"), ("qdd", MAX_ACCELERATION, "rad/s^2")):
            if any(abs(v) > bound for v in row[field]):
                raise InputError(
                    f"{where}: samples[{k}]/{field} = {row[field]} {unit}: beyond any plan (|{field}| <= {bound:g})"
                )
    angles = [k["q"] for k in rep.get("knots", [])] + [r["q"] for r in rows]
    for q in angles:
        if any(
            not lo - LIMIT_SLACK <= a <= hi + LIMIT_SLACK for a, lo, hi in zip(q, arm.lower, arm.upper, strict=True)
        ):
            raise InputError(f"{where}: the angles {q} rad are outside the joint limits of the attached model")
