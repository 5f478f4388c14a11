"""The run log's life, one writer for every search: ``evolve``'s, ``optimize``'s and an outside optimiser's.

:func:`claim_log` finds the log's path in a new (or log-free) folder; :func:`open_run_log` writes the
config, the start event, the robot and its first pose, and closes the log whatever happens;
:class:`RunLogObserver` writes each generation's record and best as the search goes (an observer
of the evaluated problem); :func:`close_with_result` grades (if asked), writes the result, the
file's metadata, the end event and the planned motion's playback.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager, suppress
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ikbench.config import CONFIG_SCHEMA, RunConfig
from ikbench.errors import InputError
from ikbench.evaluation import Observer
from ikbench.files import prepare_out_dir, write_atomic
from ikbench.grading import grade, reference_optimum
from ikbench.model import floor_height
from ikbench.runlog import (
    MOTION_START_S,
    PLAN,
    PLAYBACK_RATE_HZ,
    SEARCH_SPAN_S,
    TOPIC_BEST,
    TOPIC_CONFIG,
    TOPIC_FRONT,
    TOPIC_GENERATION,
    TOPIC_RESULT,
    McapLog,
    foxglove_layout,
    layout_for,
    to_json,
)
from ikbench.scene import ArmScene
from ikbench.solvers.driver import Best, Generation
from ikbench.summary import RunSummary
from ikbench.trajectory import Trajectory, time_grid
from ikbench.urdf import urdf_of

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

RUN_LOG_NAME = "run.mcap"
PROGRESS_EVERY = 10  # generations between /log progress events


def default_out_dir(cfg: RunConfig, root: str | Path = "runs") -> Path:
    """``runs/<UTC time>-<algorithm>-s<seed>/`` (a numbered suffix if it exists)."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    base = Path(root) / f"{stamp}-{cfg.algorithm}-s{cfg.seed}"
    out, k = base, 1
    while out.exists():
        out, k = base.with_name(f"{base.name}-{k}"), k + 1
    return out


def trajectory_message(best: Best, cfg: RunConfig, arm: AnyArm, generation: int | None = None) -> dict:
    """``ikbench.Trajectory``: the representation and the figures; the result (no ``generation``) also
    carries t, q, qd, qdd and the analytic torques at the samples (SI, rad).

    A generation's best leaves the samples out: the representation rebuilds them exactly
    (:func:`ikbench.runlog.sampled`), and they would be most of the log's size.
    """
    msg: dict = {
        "representation": best.trajectory.to_dict(),
        "fitness_value": best.fitness,
        "error": best.error,
        "simple_energy": best.simple_energy,
        "torque_rms": best.torque_rms,
    }
    if generation is not None:
        msg["generation"] = generation
    else:
        t = time_grid(cfg.problem.samples, cfg.problem.duration)
        tau = arm.torques(best.q, best.qd, best.qdd)
        msg["samples"] = [
            {"t": float(t[k]), "q": best.q[k], "qd": best.qd[k], "qdd": best.qdd[k], "torque": tau[k]}
            for k in range(len(t))
        ]
    return msg


def search_time(log: McapLog, progress: float) -> int:
    """The log time of a search ``progress`` (0 to 1: evaluations spent of the budget, refinements done)."""
    return max(log.at(SEARCH_SPAN_S * min(max(float(progress), 0.0), 1.0)), log.last_ns)


def show_pose(
    log: McapLog, scene: ArmScene, q: np.ndarray, target: np.ndarray, path: np.ndarray | None, ns: int
) -> None:
    """The arm at ``q`` ``(4,)`` rad with the target and, if given, an effector ``path`` ``(K, 3)`` m, on
    the plan's frames and scene at ``ns``: a 3D view of the search as it goes (and of a run cut off
    during it)."""
    log.write_proto(PLAN.scene, scene.scene(target, ns, path=path), ns)
    log.write_proto(PLAN.tf, scene.transforms(q, ns), ns)


class RunLogObserver(Observer):
    """Writes each generation's record, its best and a progress event every few generations to the log,
    and shows each new best in 3D: the arm at its end, with its effector's path. A generation is
    stamped by its evaluations of the run's ``budget`` (:func:`search_time`), or, with no budget, by
    its index of the ``generations`` the run may take."""

    def __init__(self, log: McapLog, cfg: RunConfig, arm: AnyArm, budget: int | None, generations: int = 1) -> None:
        self.log, self.cfg, self.arm = log, cfg, arm
        self.budget = None if budget is None else max(int(budget), 1)
        self.generations = max(int(generations), 1)
        self.scene = ArmScene(arm.model)
        self.target = np.asarray(cfg.problem.target, dtype=float)
        self._shown: Best | None = None
        self._encoded: tuple[Best | None, bytes] = (None, b"")  # a best's message without its generation

    def _best_message(self, best: Best, generation: int) -> bytes:
        """The ``ikbench.Trajectory`` of ``best`` at ``generation``, as JSON: encoded once per best (a best
        stays for many generations), its generation added last, as :func:`trajectory_message` orders it."""
        if self._encoded[0] is not best:
            message = trajectory_message(best, self.cfg, self.arm, generation)
            del message["generation"]
            self._encoded = (best, to_json(message)[:-1])  # without its closing brace
        return self._encoded[1] + b',"generation":%d}' % generation  # to_json's separators

    def generation(self, record: Generation, best: Best) -> None:
        progress = record.index / self.generations if self.budget is None else record.evaluations / self.budget
        ns = search_time(self.log, progress)
        self.log.write(TOPIC_GENERATION, "ikbench.Generation", record.to_dict(), ns)
        self.log.write(TOPIC_BEST, "ikbench.Trajectory", self._best_message(best, record.index), ns)
        if best is not self._shown:
            show_pose(self.log, self.scene, best.q[-1], self.target, self.arm.effector(best.q), ns)
            self._shown = best
        if record.index % PROGRESS_EVERY == 0 and record.index:
            self.log.event(
                "info",
                f"generation {record.index}: best fitness {record.best_fitness:.6g}, "
                f"e {record.best_error:.3g} m^2, energy {record.best_energy:.6g}",
            )

    def front(self, front: Any) -> None:
        self.log.write(TOPIC_FRONT, "ikbench.Front", front.to_dict())


def claim_log(cfg: RunConfig, out_dir: str | Path | None) -> Path:
    """The run's log path in a new or empty-of-logs folder (InputError if a log is there)."""
    out = prepare_out_dir(out_dir if out_dir is not None else default_out_dir(cfg))
    log_path = out / RUN_LOG_NAME
    if log_path.exists():  # checked again, atomically, when the log is created (McapLog)
        raise InputError(f"{log_path} already exists; choose another --out (nothing was overwritten)")
    return log_path


RUN_METADATA = "ikbench.run"  # the MCAP metadata record of how a run ended (players list it)


def run_metadata(summary: Mapping[str, Any]) -> dict[str, object]:
    """What a player's file information shows of a run: algorithm, seed, target, status, distance, energies."""
    keys = ("algorithm", "optimizer", "instance", "seed", "status", "energy", "boundary", "quadrature")
    out: dict[str, object] = {k: summary[k] for k in keys if k in summary}
    out["target_m"] = ", ".join(f"{v:g}" for v in summary["target"])
    out["distance_mm"] = f"{summary['distance_mm']:.6g}"
    out["torque_rms_Nm"] = f"{summary['torque_rms']:.6g}"
    out["simple_energy"] = f"{summary['simple_energy']:.6g}"
    if "reference" in summary:
        out["optimality_ratio"] = f"{summary['reference']['optimality_ratio']:.6g}"
    from ikbench.runlog.write import versions

    out["ikbench"] = versions()["ikbench"]
    return out


def playback(log: McapLog, arm: AnyArm, trajectory: Trajectory, target: np.ndarray, scene: ArmScene) -> None:
    """The planned motion at :data:`PLAYBACK_RATE_HZ` of trajectory time, from :data:`MOTION_START_S`
    after the origin (where a validation plays MuJoCo's), after the search's messages."""
    start = max(log.at(MOTION_START_S), log.last_ns + 1)
    t = np.linspace(0.0, trajectory.duration, round(trajectory.duration * PLAYBACK_RATE_HZ) + 1)
    q, qd, qdd = trajectory.evaluate(t)
    log.playback(scene, PLAN, t, q, qd, arm.torques(q, qd, qdd), target, start, path=arm.effector(q))


def close_with_result(
    log: McapLog,
    cfg: RunConfig,
    arm: AnyArm,
    best: Best,
    summary: RunSummary,
    reference: bool,
    should_stop: Callable[[], bool] | None = None,
) -> RunSummary:
    """Grade (if asked, and not stopped), write the result, the end event and the playback; the summary.
    The result is stamped at the end of the search's span."""
    if reference:
        stopped = should_stop is not None and should_stop()
        ref = None if stopped else reference_optimum(arm, cfg.problem, starts=cfg.starts, should_stop=should_stop)
        if ref is None:
            log.event("warning", "stopped before the reference optimum was found: the run is not graded")
        else:
            summary.reference = grade(best.energy, summary["distance_mm"], ref)
    result = {**summary.to_dict(), **trajectory_message(best, cfg, arm)}
    log.write(TOPIC_RESULT, "ikbench.Result", result, search_time(log, 1.0))
    log.add_metadata(RUN_METADATA, run_metadata(summary))
    log.event(
        "info" if summary["status"] == "completed" else "warning",
        f"run {summary['status']}: distance {summary['distance_mm']:.3g} mm, {cfg.problem.energy} {best.energy:.6g}",
    )
    playback(log, arm, best.trajectory, np.asarray(cfg.problem.target), ArmScene(arm.model))
    return summary


LAYOUT_NAME = "foxglove-layout.json"  # a chain's layout, beside its run.mcap


def layout_of(arm: AnyArm, log_path: Path, target: np.ndarray) -> Path:
    """The Foxglove layout of a run on ``arm``: the shipped one (the 4-DOF arm's), or one made for the chain
    (its joints' plots, its reach) written beside the log."""
    if arm.closed_form:
        return foxglove_layout()
    centre = 0.5 * (arm.base + np.asarray(target, dtype=float))  # type: ignore[union-attr]
    layout = layout_for(arm.joints, arm.reach, centre, floor_height(arm.model))
    return write_atomic(log_path.parent / LAYOUT_NAME, json.dumps(layout, indent=1) + "\n")


@contextmanager
def open_run_log(log_path: Path, arm: AnyArm, cfg: RunConfig, command_line: list[str] | None) -> Iterator[McapLog]:
    """A new run log with its config and start event; an error is logged on ``/log``, and the log
    is closed (complete) whatever happens."""
    log = McapLog(log_path, arm.xml, command_line, schemas={"ikbench.RunConfig": CONFIG_SCHEMA})
    done = False
    try:
        log.write(TOPIC_CONFIG, "ikbench.RunConfig", cfg.to_dict(), log.origin_ns)
        log.event("info", f"{cfg.algorithm} run started: target {list(cfg.problem.target)} m, seed {cfg.seed}")
        target = np.asarray(cfg.problem.target, dtype=float)
        scene = ArmScene(arm.model)
        log.robot(scene, PLAN, urdf_of(arm.xml))
        show_pose(log, scene, np.asarray(cfg.problem.start), target, None, log.origin_ns)  # from the start
        log.flush()
        yield log
        done = True
    except Exception as exc:
        with suppress(OSError):  # the log may be what failed (a full disk): the first error is the one raised
            log.event("error", f"{type(exc).__name__}: {exc}")
        raise
    finally:
        if done:
            log.close()
        else:
            with suppress(OSError):
                log.close()
