"""One evolve run end to end: checked config -> GA -> run log (MCAP) -> figures -> summary."""

from __future__ import annotations

import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ikbench.arm import Arm
from ikbench.config import RunConfig
from ikbench.errors import InputError
from ikbench.fitness import Objective
from ikbench.runlog import (
    PLAYBACK_RATE_HZ,
    TOPIC_BEST,
    TOPIC_CONFIG,
    TOPIC_GENERATION,
    TOPIC_RESULT,
    McapLog,
)
from ikbench.scene import ArmScene
from ikbench.solvers import Best, Generation, make_solver, run_ga
from ikbench.trajectory import grid_times, time_grid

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


def evolve(
    cfg: RunConfig,
    out_dir: str | Path | None = None,
    arm: Arm | None = None,
    command_line: list[str] | None = None,
    progress: Callable[[Generation], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    figures: bool = True,
) -> dict:
    """Run the GA of ``cfg``, log it to ``out_dir/run.mcap``, draw figures; return the summary.

    The summary (also the ``/ikbench/result`` message, with the samples added) has
    status, algorithm, fitness, energy, seed, target, effector (m), error (m^2),
    distance_mm, simple_energy, torque_rms (N m), fitness_value, generations,
    evaluations, elapsed_s (GA loop wall time) and log (path).
    """
    arm = arm or Arm.load()
    out = Path(out_dir) if out_dir is not None else default_out_dir(cfg)
    log_path = out / RUN_LOG_NAME
    if log_path.exists():
        raise InputError(f"{log_path} already exists; choose another --out (nothing was overwritten)")
    out.mkdir(parents=True, exist_ok=True)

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
        best = outcome.best
        effector = arm.effector(best.q[-1])
        summary = {
            "status": outcome.status,
            "algorithm": cfg.algorithm,
            "fitness": cfg.fitness,
            "energy": cfg.energy,
            "seed": cfg.seed,
            "target": list(cfg.target),
            "effector": effector.tolist(),
            "error": best.error,
            "distance_mm": float(np.sqrt(best.error) * 1000.0),
            "simple_energy": best.simple_energy,
            "torque_rms": best.torque_rms,
            "fitness_value": best.fitness,
            "generations": outcome.generations,
            "evaluations": outcome.evaluations,
            "elapsed_s": outcome.elapsed_s,
            "log": str(log_path),
        }
        log.write(TOPIC_RESULT, "ikbench.Result", {**summary, **trajectory_message(best, cfg)})
        t = np.linspace(0.0, cfg.duration, round(cfg.duration * PLAYBACK_RATE_HZ) + 1)
        q = best.trajectory.evaluate(t)[0]
        log.playback(ArmScene(arm.model), t, q, np.asarray(cfg.target), t0, path=arm.effector(q))
    finally:
        log.close()
    if figures:
        from ikbench.plot import plot_run

        summary["figures"] = [str(p) for p in plot_run(log_path, out)]
    return summary
