"""One run end to end: checked config -> algorithm (or the reference optimiser) -> run log (MCAP) ->
figures -> summary.

:func:`evolve` runs a registered algorithm (``ikbench evolve``), :func:`optimize_run` the reference
optimiser (``ikbench optimize``); both write the same ``run.mcap`` layout, so ``ikbench validate``
and ``ikbench plot`` read either. With ``reference=True`` a run's summary is graded against the
reference optimum of its problem (:mod:`ikbench.grading`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ikbench.config import RunConfig
from ikbench.errors import InputError
from ikbench.evaluation import EvaluatedProblem, Evaluations, Observer
from ikbench.fitness import dense_torque_rms
from ikbench.problem import FEASIBLE_M, check_problem, distance_mm
from ikbench.robot import load_arm
from ikbench.runlog import (
    TOPIC_START,
    read_run,
)
from ikbench.runwriter import (
    RunLogObserver,
    claim_log,
    close_with_result,
    layout_of,
    open_run_log,
    search_time,
    show_pose,
)
from ikbench.scene import ArmScene
from ikbench.solvers import NAMES, make_algorithm
from ikbench.solvers.base import Algorithm, Params
from ikbench.solvers.driver import Best, Generation, Outcome, drive
from ikbench.standby import Standby, plotting_beside
from ikbench.summary import RunSummary
from ikbench.trajectory import SplineTrajectory, spline_operators
from ikbench.workers import worker_count

if TYPE_CHECKING:
    from ikbench.robot import AnyArm


class Progress(Observer):
    """Calls ``report(record)`` after each generation (a progress bar)."""

    def __init__(self, report: Callable[[Generation], None]) -> None:
        self.report = report

    def generation(self, record: Generation, best: Best) -> None:
        self.report(record)


def _with_figures(
    summary: RunSummary,
    log_path: Path,
    painter: Standby | None,
    on_summary: Callable[[RunSummary], None] | None,
) -> RunSummary:
    """The summary, with the figures read from the closed log here and drawn beside it, on several
    processes, when asked; ``on_summary(summary)`` runs while they are drawn (they are complete when
    this returns, whatever it does)."""
    if painter is None:
        if on_summary is not None:
            on_summary(summary)
        return summary
    from ikbench.figures import run_figures

    figures = run_figures(read_run(log_path))
    summary.figures = [str(log_path.parent / name) for name in figures]  # the paths they are drawn to
    drawn = painter.ask(figures, log_path.parent, True)
    try:
        if on_summary is not None:
            on_summary(summary)
    finally:
        drawn()
    return summary


def _summary(cfg: RunConfig, arm: AnyArm, best: Best, status: str, log_path: Path) -> RunSummary:
    """What every run summary has (evolve and optimize): the settings and the best trajectory's figures."""
    p = cfg.problem
    return RunSummary(
        status=status,
        algorithm=cfg.algorithm,
        fitness=cfg.fitness.form,
        energy=p.energy,
        boundary=p.boundary,
        quadrature=p.quadrature,
        seed=cfg.seed,
        target=list(p.target),
        effector=arm.effector(best.q[-1]).tolist(),
        error=best.error,
        distance_mm=distance_mm(best.error),
        simple_energy=best.simple_energy,
        torque_rms=best.torque_rms,
        torque_rms_dense=dense_torque_rms(arm, best.trajectory),
        fitness_value=best.fitness,
        log=str(log_path),
        foxglove_layout=str(layout_of(arm, log_path, np.asarray(p.target))),
    )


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
    cfg: RunConfig, arm: AnyArm, algorithm: Algorithm, evaluations: Evaluations | None = None
) -> EvaluatedProblem:
    """What ``cfg``'s search evaluates: its problem on ``arm``, its objective over ``algorithm``'s encoding,
    counted in ``evaluations`` (default: a new counter holding the config's budget)."""
    counter = evaluations if evaluations is not None else Evaluations(cfg.evaluation_budget)
    return EvaluatedProblem(arm, cfg.problem, cfg.objective(), algorithm.encoding, counter)


def search(
    cfg: RunConfig,
    arm: AnyArm,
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
    arm: AnyArm | None = None,
    command_line: list[str] | None = None,
    progress: Callable[[Generation], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    figures: bool | Standby = True,
    reference: bool = False,
    observers: Sequence[Observer] = (),
    on_summary: Callable[[RunSummary], None] | None = None,
) -> RunSummary:
    """Run the algorithm of ``cfg``, log it to ``out_dir/run.mcap``, draw figures; return the summary.

    The summary is a :class:`~ikbench.summary.RunSummary` (its fields and units are there; its
    ``to_dict()`` is also the ``/ikbench/result`` message, with the samples added); with ``reference``
    it has the ``reference`` block, and ``stop`` says why the search ended.
    ``progress`` sees every generation's record; ``observers`` watch the run beside the log.
    ``on_summary(summary)`` runs once the log is closed, while the figures are drawn (a command
    prints the summary, or validates the log, meanwhile); they are complete when this returns.
    """
    _algorithm_params(cfg)  # refused before the log is made
    budget = cfg.evaluation_budget
    with plotting_beside(figures) as painter:
        arm = arm or load_arm(cfg.model)
        check_problem(cfg.problem, arm, exact_reach=cfg.exact_reach or reference)  # grading needs E*
        log_path = claim_log(cfg, out_dir)
        with open_run_log(log_path, arm, cfg, command_line) as log:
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
            close_with_result(log, cfg, arm, outcome.best, summary, reference, should_stop)
        return _with_figures(summary, log_path, painter, on_summary)


def bests_of_samples(cfg: RunConfig, arm: AnyArm, samples: np.ndarray, fitness: Sequence[float]) -> list[Best]:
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
    arm: AnyArm,
    history: Sequence[tuple[Generation, Best]],
    best: Best,
    extra: dict,
    out_dir: str | Path,
    command_line: list[str] | None = None,
) -> RunSummary:
    """A search made elsewhere (an external optimiser on a suite instance) as a run log like evolve's:
    its config, ``history`` as the generations, the result with ``extra`` in it, the playback; the summary."""
    log_path = claim_log(cfg, out_dir)
    with open_run_log(log_path, arm, cfg, command_line) as log:
        observer = RunLogObserver(log, cfg, arm, max((record.evaluations for record, _ in history), default=1))
        for record, record_best in history:
            observer.generation(record, record_best)
        summary = _summary(cfg, arm, best, "completed", log_path)
        summary.update(**extra)
        close_with_result(log, cfg, arm, best, summary, reference=False)
    return summary


def optimize_run(
    cfg: RunConfig,
    out_dir: str | Path | None = None,
    arm: AnyArm | None = None,
    command_line: list[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    figures: bool | Standby = True,
    front: bool = False,
    workers: int | None = 1,
    on_start: Callable[[int, Any], None] | None = None,
    budget: int | None = None,
    on_summary: Callable[[RunSummary], None] | None = None,
) -> RunSummary:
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
        arm = arm or load_arm(cfg.model)
        check_problem(cfg.problem, arm, exact_reach=cfg.exact_reach)
        workers = worker_count(workers)
        log_path = claim_log(cfg, out_dir)
        problem = cfg.problem
        with open_run_log(log_path, arm, cfg, command_line) as log:
            best_energy = [np.inf]
            total = search_size(problem, cfg.starts, arm.closed_form)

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
            summary.fitness = "energy"  # exact reach: the objective is the energy alone
            summary.update(
                generations=0,
                evaluations=opt.evaluations,
                elapsed_s=opt.elapsed_s,
                solver_status=opt.status,
                stop=stop,
                search=opt.search(),
            )
            if front:
                summary.front = reference_front(arm, opt)
            close_with_result(log, cfg, arm, best, summary, reference=False)
        return _with_figures(summary, log_path, painter, on_summary)
