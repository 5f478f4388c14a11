"""One run end to end: checked config -> algorithm (or the reference optimiser) -> run log (MCAP) ->
figures -> summary.

:func:`evolve` runs a registered algorithm (``ikbench evolve``), :func:`optimize_run` the reference
optimiser (``ikbench optimize``); both write the same ``run.mcap`` layout, so ``ikbench validate``
and ``ikbench plot`` read either. With ``reference=True`` a run's summary is graded against the
reference optimum of its problem (:mod:`ikbench.grading`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ikbench.arm import Arm
from ikbench.config import CONFIG_SCHEMA, RunConfig
from ikbench.errors import InputError
from ikbench.evaluation import EvaluatedProblem, Evaluations, Observer
from ikbench.files import prepare_out_dir
from ikbench.fitness import dense_torque_rms
from ikbench.grading import grade, reference_optimum
from ikbench.problem import FEASIBLE_M, check_problem, distance_mm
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
    TOPIC_START,
    McapLog,
    foxglove_layout,
    read_run,
    to_json,
)
from ikbench.scene import ArmScene
from ikbench.solvers import NAMES, make_algorithm
from ikbench.solvers.base import Algorithm, Params
from ikbench.solvers.driver import Best, Generation, Outcome, drive
from ikbench.standby import Standby, plotting_beside
from ikbench.trajectory import SplineTrajectory, Trajectory, spline_operators, time_grid
from ikbench.urdf import urdf_of
from ikbench.workers import worker_count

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


def trajectory_message(best: Best, cfg: RunConfig, arm: Arm, generation: int | None = None) -> dict:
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

    def __init__(self, log: McapLog, cfg: RunConfig, arm: Arm, budget: int | None, generations: int = 1) -> None:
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


class Progress(Observer):
    """Calls ``report(record)`` after each generation (a progress bar)."""

    def __init__(self, report: Callable[[Generation], None]) -> None:
        self.report = report

    def generation(self, record: Generation, best: Best) -> None:
        self.report(record)


def _with_figures(
    summary: dict, log_path: Path, painter: Standby | None, on_summary: Callable[[dict], None] | None
) -> dict:
    """The summary, with the figures read from the closed log here and drawn beside it, on several
    processes, when asked; ``on_summary(summary)`` runs while they are drawn (they are complete when
    this returns, whatever it does)."""
    if painter is None:
        if on_summary is not None:
            on_summary(summary)
        return summary
    from ikbench.figures import run_figures

    figures = run_figures(read_run(log_path))
    summary["figures"] = [str(log_path.parent / name) for name in figures]  # the paths they are drawn to
    drawn = painter.ask(figures, log_path.parent, True)
    try:
        if on_summary is not None:
            on_summary(summary)
    finally:
        drawn()
    return summary


def _claim(cfg: RunConfig, out_dir: str | Path | None) -> Path:
    """The run's log path in a new or empty-of-logs folder (InputError if a log is there)."""
    out = prepare_out_dir(out_dir if out_dir is not None else default_out_dir(cfg))
    log_path = out / RUN_LOG_NAME
    if log_path.exists():  # checked again, atomically, when the log is created (McapLog)
        raise InputError(f"{log_path} already exists; choose another --out (nothing was overwritten)")
    return log_path


def _summary(cfg: RunConfig, arm: Arm, best: Best, status: str, log_path: Path) -> dict:
    """The keys every run summary has (evolve and optimize)."""
    p = cfg.problem
    return {
        "status": status,
        "algorithm": cfg.algorithm,
        "fitness": cfg.fitness.form,
        "energy": p.energy,
        "boundary": p.boundary,
        "quadrature": p.quadrature,
        "seed": cfg.seed,
        "target": list(p.target),
        "effector": arm.effector(best.q[-1]).tolist(),
        "error": best.error,
        "distance_mm": distance_mm(best.error),
        "simple_energy": best.simple_energy,
        "torque_rms": best.torque_rms,
        "torque_rms_dense": dense_torque_rms(arm, best.trajectory),
        "fitness_value": best.fitness,
        "log": str(log_path),
        "foxglove_layout": str(foxglove_layout()),
    }


RUN_METADATA = "ikbench.run"  # the MCAP metadata record of how a run ended (players list it)


def run_metadata(summary: dict) -> dict[str, object]:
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


def playback(log: McapLog, arm: Arm, trajectory: Trajectory, target: np.ndarray, scene: ArmScene) -> None:
    """The planned motion at :data:`PLAYBACK_RATE_HZ` of trajectory time, from :data:`MOTION_START_S`
    after the origin (where a validation plays MuJoCo's), after the search's messages."""
    start = max(log.at(MOTION_START_S), log.last_ns + 1)
    t = np.linspace(0.0, trajectory.duration, round(trajectory.duration * PLAYBACK_RATE_HZ) + 1)
    q, qd, qdd = trajectory.evaluate(t)
    log.playback(scene, PLAN, t, q, qd, arm.torques(q, qd, qdd), target, start, path=arm.effector(q))


def _close_with_result(
    log: McapLog,
    cfg: RunConfig,
    arm: Arm,
    best: Best,
    summary: dict,
    reference: bool,
    should_stop: Callable[[], bool] | None = None,
) -> dict:
    """Grade (if asked, and not stopped), write the result, the end event and the playback; the summary.
    The result is stamped at the end of the search's span."""
    if reference:
        stopped = should_stop is not None and should_stop()
        ref = None if stopped else reference_optimum(arm, cfg.problem, starts=cfg.starts, should_stop=should_stop)
        if ref is None:
            log.event("warning", "stopped before the reference optimum was found: the run is not graded")
        else:
            summary["reference"] = grade(best.energy, summary["distance_mm"], ref)
    log.write(TOPIC_RESULT, "ikbench.Result", {**summary, **trajectory_message(best, cfg, arm)}, search_time(log, 1.0))
    log.add_metadata(RUN_METADATA, run_metadata(summary))
    log.event(
        "info" if summary["status"] == "completed" else "warning",
        f"run {summary['status']}: distance {summary['distance_mm']:.3g} mm, {cfg.problem.energy} {best.energy:.6g}",
    )
    playback(log, arm, best.trajectory, np.asarray(cfg.problem.target), ArmScene(arm.model))
    return summary


@contextmanager
def _run_log(log_path: Path, arm: Arm, cfg: RunConfig, command_line: list[str] | None) -> Iterator[McapLog]:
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


def _polish(cfg: RunConfig, algorithm: Any, problem: EvaluatedProblem) -> Any:
    """The memetic polish a config asks for (``polish`` K > 0 on a spline encoding), or None."""
    every = int(getattr(cfg.params, "polish", 0))
    if not every:
        return None
    from ikbench.solvers.polish import MemeticPolish

    return MemeticPolish(algorithm.encoding, problem, every)


def _algorithm_params(cfg: RunConfig) -> Params:
    """The parameters of ``cfg``'s algorithm; InputError unless it names a registered one (the optimiser
    runs by ``optimize_run``)."""
    if cfg.algorithm not in NAMES or cfg.params is None:
        raise InputError(f"evolve runs an algorithm: one of {', '.join(NAMES)}, got {cfg.algorithm!r}")
    return cfg.params


def evaluated_problem(
    cfg: RunConfig, arm: Arm, algorithm: Algorithm, evaluations: Evaluations | None = None
) -> EvaluatedProblem:
    """What ``cfg``'s search evaluates: its problem on ``arm``, its objective over ``algorithm``'s encoding,
    counted in ``evaluations`` (default: a new counter holding the config's budget)."""
    counter = evaluations if evaluations is not None else Evaluations(cfg.evaluation_budget)
    return EvaluatedProblem(arm, cfg.problem, cfg.objective(), algorithm.encoding, counter)


def search(
    cfg: RunConfig,
    arm: Arm,
    observers: Sequence[Observer] = (),
    should_stop: Callable[[], bool] | None = None,
    problem: Callable[[Algorithm], EvaluatedProblem] | None = None,
) -> Outcome:
    """The search of ``cfg``'s algorithm alone (no log, no figures): the driver's outcome. ``problem``
    makes what it evaluates from the algorithm (default :func:`evaluated_problem`: a suite instance
    gives its own), and ``observers`` are attached to it."""
    params = _algorithm_params(cfg)
    algorithm = make_algorithm(cfg.algorithm, params, cfg.problem, arm, cfg.objective(), cfg.seed)
    evaluated = problem(algorithm) if problem is not None else evaluated_problem(cfg, arm, algorithm)
    for observer in observers:
        evaluated.attach(observer)
    polish = _polish(cfg, algorithm, evaluated)
    return drive(algorithm, evaluated, params.run_generations(), cfg.seed, polish, should_stop)


def evolve(
    cfg: RunConfig,
    out_dir: str | Path | None = None,
    arm: Arm | None = None,
    command_line: list[str] | None = None,
    progress: Callable[[Generation], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    figures: bool | Standby = True,
    reference: bool = False,
    observers: Sequence[Observer] = (),
    on_summary: Callable[[dict], None] | None = None,
) -> dict:
    """Run the algorithm of ``cfg``, log it to ``out_dir/run.mcap``, draw figures; return the summary.

    The summary (also the ``/ikbench/result`` message, with the samples added) has
    status, algorithm, fitness, energy, boundary, quadrature, seed, target, effector (m),
    error (m^2), distance_mm, simple_energy and torque_rms (N m) on the evaluation grid,
    torque_rms_dense (1 ms grid), fitness_value, generations, evaluations, polish_evaluations,
    elapsed_s (search wall time) and log (path); with ``reference`` also the ``reference`` block.
    ``progress`` sees every generation's record; ``observers`` watch the run beside the log.
    ``on_summary(summary)`` runs once the log is closed, while the figures are drawn (a command
    prints the summary, or validates the log, meanwhile); they are complete when this returns.
    """
    _algorithm_params(cfg)  # refused before the log is made
    budget = cfg.evaluation_budget
    with plotting_beside(figures) as painter:
        arm = arm or Arm.load()
        check_problem(cfg.problem, arm, exact_reach=cfg.exact_reach or reference)  # grading needs E*
        log_path = _claim(cfg, out_dir)
        with _run_log(log_path, arm, cfg, command_line) as log:
            own = RunLogObserver(log, cfg, arm, budget, _algorithm_params(cfg).run_generations())
            watchers = [own, *([Progress(progress)] if progress else []), *observers]
            outcome = search(cfg, arm, watchers, should_stop)
            if outcome.status == "interrupted":
                log.event("warning", f"interrupted after generation {outcome.generations}")
            summary = _summary(cfg, arm, outcome.best, outcome.status, log_path)
            summary.update(
                generations=outcome.generations,
                evaluations=outcome.evaluations,
                polish_evaluations=outcome.polish_evaluations,
                elapsed_s=outcome.elapsed_s,
                stop=outcome.stop,
            )
            _close_with_result(log, cfg, arm, outcome.best, summary, reference, should_stop)
        return _with_figures(summary, log_path, painter, on_summary)


def bests_of_samples(cfg: RunConfig, arm: Arm, samples: np.ndarray, fitness: Sequence[float]) -> list[Best]:
    """The :class:`Best` records of the splines through ``samples`` ``(K, N, 4)`` rad, with their
    ``fitness`` values ``(K,)``, scored on ``cfg``'s grid in one batch."""
    from ikbench.encoding import SplineEncoding

    encoding, objective = SplineEncoding(cfg.problem, arm), cfg.objective()
    grid = encoding.trajectories(samples)
    energy = objective.energy_of(arm, *grid)
    simple, rms = objective.energies(arm, *grid, energy)
    error = objective.error_of(arm, samples[:, -1])
    q, qd, qdd = encoding.samples(samples)
    return [
        Best(
            trajectory=encoding.representation(samples[k]),
            q=q[k],
            qd=qd[k],
            qdd=qdd[k],
            fitness=float(fitness[k]),
            error=float(error[k]),
            energy=float(energy[k]),
            simple_energy=float(simple[k]),
            torque_rms=float(rms[k]),
        )
        for k in range(len(samples))
    ]


def record_run(
    cfg: RunConfig,
    arm: Arm,
    history: Sequence[tuple[Generation, Best]],
    best: Best,
    extra: dict,
    out_dir: str | Path,
    command_line: list[str] | None = None,
) -> dict:
    """A search made elsewhere (an external optimiser on a suite instance) as a run log like evolve's:
    its config, ``history`` as the generations, the result with ``extra`` in it, the playback; the summary."""
    log_path = _claim(cfg, out_dir)
    with _run_log(log_path, arm, cfg, command_line) as log:
        observer = RunLogObserver(log, cfg, arm, max((record.evaluations for record, _ in history), default=1))
        for record, record_best in history:
            observer.generation(record, record_best)
        summary = {**_summary(cfg, arm, best, "completed", log_path), **extra}
        _close_with_result(log, cfg, arm, best, summary, reference=False)
    return summary


def optimize_run(
    cfg: RunConfig,
    out_dir: str | Path | None = None,
    arm: Arm | None = None,
    command_line: list[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    figures: bool | Standby = True,
    front: bool = False,
    workers: int | None = 1,
    on_start: Callable[[int, Any], None] | None = None,
    budget: int | None = None,
    on_summary: Callable[[dict], None] | None = None,
) -> dict:
    """The reference optimum of ``cfg``'s problem as a run: ``run.mcap`` like evolve's, figures, summary.

    ``workers`` processes run the refinements (None: the machine's cores). With ``front`` the
    summary also has ``front``: the reference error-energy front by the
    epsilon-constraint method (:func:`ikbench.optimize.reference_front`), drawn in ``front.png``.

    Summary: evolve's keys (algorithm ``"optimize"``, fitness_value = E*, generations 0)
    plus solver_status, starts (refinements run), local_optima, iterations, constraint_violation
    (m) and baseline (the trivial baseline's energy, both energies and error). Each refinement
    is logged on ``/ikbench/start`` (and seen by ``on_start(i, result)``, an
    :class:`~ikbench.optimize.LocalResult`, if given). ``budget`` caps the trajectories the search
    evaluates (:func:`~ikbench.optimize.optimize`; default the config's ``budget``, else no cap).
    ``on_summary`` as :func:`evolve`'s.
    """
    from ikbench.optimize import LocalResult, optimize, reference_front, search_size

    budget = cfg.evaluation_budget if budget is None else budget
    with plotting_beside(figures) as painter:
        arm = arm or Arm.load()
        check_problem(cfg.problem, arm, exact_reach=cfg.exact_reach)
        workers = worker_count(workers)
        log_path = _claim(cfg, out_dir)
        problem = cfg.problem
        with _run_log(log_path, arm, cfg, command_line) as log:
            best_energy = [np.inf]
            total = search_size(problem, cfg.starts)

            scene, target = ArmScene(arm.model), np.asarray(problem.target, dtype=float)

            def seen(i: int, result: LocalResult) -> None:
                feasible = result.violation <= FEASIBLE_M
                ns = search_time(log, (i + 1) / total)
                # a coarse energy is another problem's; a new best is shown in 3D, as evolve's are
                if feasible and len(result.samples) == problem.samples and result.energy < best_energy[0]:
                    best_energy[0] = result.energy
                    show_pose(log, scene, result.samples[-1], target, arm.effector(result.samples), ns)
                record = {
                    "index": i,
                    "samples": len(result.samples),
                    "energy": result.energy,
                    "constraint_violation": result.violation,
                    "feasible": feasible,
                    "success": result.success,
                    "iterations": result.iterations,
                }
                if np.isfinite(best_energy[0]):
                    record["best_energy"] = best_energy[0]
                log.write(TOPIC_START, "ikbench.OptimizeStart", record, ns)
                if progress is not None:
                    progress(i + 1, total)
                if on_start is not None:
                    on_start(i, result)

            opt = optimize(
                arm,
                problem,
                starts=cfg.starts,
                seed=cfg.seed,
                on_start=seen,
                should_stop=should_stop,
                workers=workers,
                budget=budget,
            )
            d1, d2 = spline_operators(problem.samples, problem.duration, problem.boundary)
            best = Best(
                trajectory=SplineTrajectory(opt.samples, problem.duration, problem.boundary),
                q=opt.samples,
                qd=d1 @ opt.samples,
                qdd=d2 @ opt.samples,
                fitness=opt.energy,
                error=opt.error,
                energy=opt.energy,
                simple_energy=opt.simple_energy,
                torque_rms=opt.torque_rms,
            )
            status = "interrupted" if opt.interrupted else "completed"
            spent = budget is not None and opt.evaluations >= budget
            stop = "interrupted" if opt.interrupted else "budget" if spent else "converged"
            summary = _summary(cfg, arm, best, status, log_path)
            summary["fitness"] = "energy"  # exact reach: the objective is the energy alone
            summary.update(
                generations=0,
                evaluations=opt.evaluations,
                elapsed_s=opt.elapsed_s,
                solver_status=opt.status,
                stop=stop,
                **opt.search(),
            )
            if front:
                summary["front"] = reference_front(arm, opt)
            _close_with_result(log, cfg, arm, best, summary, reference=False)
        return _with_figures(summary, log_path, painter, on_summary)
