"""One run end to end: checked config -> solver -> run log (MCAP) -> figures -> summary.

:func:`evolve` runs a GA (``ikbench evolve``), :func:`optimize_run` the reference
optimiser (``ikbench optimize``); both write the same ``run.mcap`` layout, so
``ikbench validate`` and ``ikbench plot`` read either. With ``reference=True`` a run's
summary is graded against the reference optimum of its problem (:mod:`ikbench.grading`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ikbench.arm import Arm
from ikbench.config import RunConfig
from ikbench.errors import InputError
from ikbench.fitness import Objective, dense_torque_rms
from ikbench.grading import grade, optimum_record, problem_of, reference_optimum
from ikbench.optimize import LocalResult, optimize
from ikbench.runlog import (
    PLAYBACK_RATE_HZ,
    TOPIC_BEST,
    TOPIC_CONFIG,
    TOPIC_GENERATION,
    TOPIC_RESULT,
    TOPIC_START,
    McapLog,
)
from ikbench.scene import ArmScene
from ikbench.solvers import SOLVERS, Best, Generation, make_solver, run_ga
from ikbench.trajectory import SplineTrajectory, grid_times, spline_operators, time_grid

RUN_LOG_NAME = "run.mcap"


def default_out_dir(cfg: RunConfig, root: str | Path = "runs") -> Path:
    """``runs/<UTC time>-<algorithm>-s<seed>/`` (a numbered suffix if it exists)."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    base = Path(root) / f"{stamp}-{cfg.algorithm}-s{cfg.seed}"
    out, k = base, 1
    while out.exists():
        out, k = base.with_name(f"{base.name}-{k}"), k + 1
    return out


def objective_of(cfg: RunConfig) -> Objective:
    """The fitness a config asks for."""
    weights = grid_times(cfg.samples, cfg.duration, cfg.quadrature)[1] if cfg.quadrature else None
    return Objective(
        cfg.fitness,
        cfg.energy,
        cfg.lambda_,
        np.asarray(cfg.target, dtype=float),
        cfg.sigma_error,
        cfg.sigma_energy,
        weights,
    )


def trajectory_message(best: Best, cfg: RunConfig, generation: int | None = None) -> dict:
    """``ikbench.Trajectory``: representation plus t, q, qd, qdd at the samples (SI, rad)."""
    msg = {
        "representation": best.trajectory.to_dict(),
        "t": time_grid(cfg.samples, cfg.duration),
        "q": best.q,
        "qd": best.qd,
        "qdd": best.qdd,
        "fitness_value": best.fitness,
        "error": best.error,
        "simple_energy": best.simple_energy,
        "torque_rms": best.torque_rms,
    }
    if generation is not None:
        msg["generation"] = generation
    return msg


def _claim(cfg: RunConfig, out_dir: str | Path | None) -> Path:
    """The run's log path in a new or empty-of-logs folder (InputError if a log is there)."""
    out = Path(out_dir) if out_dir is not None else default_out_dir(cfg)
    log_path = out / RUN_LOG_NAME
    if log_path.exists():
        raise InputError(f"{log_path} already exists; choose another --out (nothing was overwritten)")
    out.mkdir(parents=True, exist_ok=True)
    return log_path


def _summary(cfg: RunConfig, arm: Arm, best: Best, status: str, log_path: Path) -> dict:
    """The keys every run summary has (evolve and optimize)."""
    effector = arm.effector(best.q[-1])
    return {
        "status": status,
        "algorithm": cfg.algorithm,
        "fitness": cfg.fitness,
        "energy": cfg.energy,
        "boundary": cfg.boundary,
        "quadrature": cfg.quadrature,
        "seed": cfg.seed,
        "target": list(cfg.target),
        "effector": effector.tolist(),
        "error": best.error,
        "distance_mm": float(np.sqrt(best.error) * 1000.0),
        "simple_energy": best.simple_energy,
        "torque_rms": best.torque_rms,
        "torque_rms_dense": dense_torque_rms(arm, best.trajectory),
        "fitness_value": best.fitness,
        "log": str(log_path),
    }


def _finish(log: McapLog, cfg: RunConfig, arm: Arm, best: Best, summary: dict, t0: int, reference: bool) -> dict:
    """Grade (if asked), write the result and the playback; the summary with its reference block."""
    if reference:
        ref = reference_optimum(arm, problem_of(cfg), starts=cfg.starts)
        summary["reference"] = grade(best.energy, summary["distance_mm"], ref)
    log.write(TOPIC_RESULT, "ikbench.Result", {**summary, **trajectory_message(best, cfg)})
    t = np.linspace(0.0, cfg.duration, round(cfg.duration * PLAYBACK_RATE_HZ) + 1)
    q = best.trajectory.evaluate(t)[0]
    log.playback(ArmScene(arm.model), t, q, np.asarray(cfg.target), t0, path=arm.effector(q))
    return summary


def evolve(
    cfg: RunConfig,
    out_dir: str | Path | None = None,
    arm: Arm | None = None,
    command_line: list[str] | None = None,
    progress: Callable[[Generation], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    figures: bool = True,
    reference: bool = False,
) -> dict:
    """Run the GA of ``cfg``, log it to ``out_dir/run.mcap``, draw figures; return the summary.

    The summary (also the ``/ikbench/result`` message, with the samples added) has
    status, algorithm, fitness, energy, boundary, quadrature, seed, target, effector (m),
    error (m^2), distance_mm, simple_energy and torque_rms (N m) on the evaluation grid,
    torque_rms_dense (1 ms grid), fitness_value, generations, evaluations, elapsed_s (GA
    loop wall time) and log (path); with ``reference`` also the ``reference`` block.
    """
    if cfg.algorithm not in SOLVERS:
        raise InputError(f"evolve runs a GA: algorithm must be one of {', '.join(SOLVERS)}, got {cfg.algorithm!r}")
    arm = arm or Arm.load()
    log_path = _claim(cfg, out_dir)
    solver = make_solver(cfg, arm)
    objective = objective_of(cfg)
    log = McapLog(log_path, arm.xml, command_line)
    t0 = time.time_ns()
    try:
        log.write(TOPIC_CONFIG, "ikbench.RunConfig", cfg.to_dict(), t0)

        def on_generation(record: Generation, best: Best) -> None:
            log.write(TOPIC_GENERATION, "ikbench.Generation", record.to_dict())
            log.write(TOPIC_BEST, "ikbench.Trajectory", trajectory_message(best, cfg, record.index))
            if progress is not None:
                progress(record)

        outcome = run_ga(solver, objective, arm, cfg.n_generations, cfg.seed, on_generation, should_stop)
        summary = _summary(cfg, arm, outcome.best, outcome.status, log_path)
        summary.update(generations=outcome.generations, evaluations=outcome.evaluations, elapsed_s=outcome.elapsed_s)
        _finish(log, cfg, arm, outcome.best, summary, t0, reference)
    finally:
        log.close()
    if figures:
        from ikbench.plot import plot_run

        summary["figures"] = [str(p) for p in plot_run(log_path, log_path.parent)]
    return summary


def optimize_run(
    cfg: RunConfig,
    out_dir: str | Path | None = None,
    arm: Arm | None = None,
    command_line: list[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    figures: bool = True,
) -> dict:
    """The reference optimum of ``cfg``'s problem as a run: ``run.mcap`` like evolve's, figures, summary.

    Summary: evolve's keys (algorithm ``"optimize"``, fitness_value = E*, generations 0)
    plus solver_status, starts, local_optima, iterations, constraint_violation (m) and
    baseline (the trivial baseline's energy, both energies and error). Each refined start
    is logged on ``/ikbench/start``.
    """
    arm = arm or Arm.load()
    log_path = _claim(cfg, out_dir)
    problem = problem_of(cfg)
    log = McapLog(log_path, arm.xml, command_line)
    t0 = time.time_ns()
    try:
        log.write(TOPIC_CONFIG, "ikbench.RunConfig", cfg.to_dict(), t0)
        best_energy = [np.inf]

        def on_start(i: int, result: LocalResult) -> None:
            feasible = result.violation <= 1e-6
            if feasible:
                best_energy[0] = min(best_energy[0], result.energy)
            record = {
                "index": i,
                "energy": result.energy,
                "constraint_violation": result.violation,
                "feasible": feasible,
                "success": result.success,
                "iterations": result.iterations,
                "best_energy": best_energy[0] if np.isfinite(best_energy[0]) else None,
            }
            log.write(TOPIC_START, "ikbench.OptimizeStart", record)
            if progress is not None:
                progress(i + 1, cfg.starts)

        opt = optimize(arm, problem, starts=cfg.starts, seed=cfg.seed, on_start=on_start, should_stop=should_stop)
        d1, d2 = spline_operators(cfg.samples, cfg.duration, cfg.boundary)
        best = Best(
            trajectory=SplineTrajectory(opt.samples, cfg.duration, cfg.boundary),
            q=opt.samples,
            qd=d1 @ opt.samples,
            qdd=d2 @ opt.samples,
            fitness=opt.energy,
            error=opt.error,
            energy=opt.energy,
            simple_energy=opt.simple_energy,
            torque_rms=opt.torque_rms,
        )
        status = "completed" if opt.starts == cfg.starts else "interrupted"
        summary = _summary(cfg, arm, best, status, log_path)
        summary["fitness"] = "energy"  # exact reach: the objective is the energy alone
        record = optimum_record(arm, opt)
        summary.update(
            generations=0,
            evaluations=opt.evaluations,
            elapsed_s=opt.elapsed_s,
            solver_status=opt.status,
            starts=opt.starts,
            local_optima=opt.local_optima,
            iterations=opt.iterations,
            constraint_violation=opt.constraint_violation,
            baseline=record["baseline"],
        )
        _finish(log, cfg, arm, best, summary, t0, reference=False)
    finally:
        log.close()
    if figures:
        from ikbench.plot import plot_run

        summary["figures"] = [str(p) for p in plot_run(log_path, log_path.parent)]
    return summary
