"""Running a sweep: every (cell, seed) not already complete, on local processes or a Dask cluster.

Every run writes ``<out>/<cell>-s<seed>/run.mcap``. A re-run into the same folder skips runs
whose logs are complete, so an interrupted sweep loses nothing. Each run is fixed by its seed,
so the numbers are the same whichever way the sweep runs.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ikbench import __version__
from ikbench.config import RunConfig, make_config
from ikbench.errors import InputError
from ikbench.figures import sweep_figure
from ikbench.files import exclusive, inside, prepare_out_dir
from ikbench.robot import DEFAULT_MODEL, load_arm
from ikbench.run import evolve
from ikbench.runlog import read_run
from ikbench.runwriter import RUN_LOG_NAME
from ikbench.standby import Standby, plotting_standby
from ikbench.sweep.grid import Grid, run_dir
from ikbench.sweep.tables import ROW_FIELDS, cell_statistics, grade_rows, write_csv, write_table
from ikbench.workers import DASK_LOG_NAME, check_scheduler, run_on_dask, schedule, worker_count

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

FIGURE_NAME = "error_vs_energy.png"


def _row(result: Mapping[str, Any], log: Path, skipped: bool) -> dict:
    return {**{k: result[k] for k in ROW_FIELDS}, "log": str(log), "skipped": skipped}


def reusable_result(log: Path, cfg: RunConfig, arm: AnyArm) -> dict | None:
    """The result of ``log`` if it is a complete run of exactly ``cfg`` (same ikbench version and model).

    None when there is nothing to reuse (no log, an unreadable, unfinished or interrupted
    one: it is replaced). InputError when a complete run there was made with other
    settings, another ikbench version or another model: reusing it would mix results.
    """
    if not log.is_file():
        return None
    try:
        run = read_run(log)
    except InputError:
        return None
    if not run.result or run.result["status"] != "completed":
        return None
    want = json.loads(json.dumps(cfg.to_dict()))
    for key in sorted(set(want) | set(run.config), key=lambda k: list(want).index(k) if k in want else 999):
        if run.config.get(key) != want.get(key):
            raise InputError(
                f"{log} was made with {key} = {run.config.get(key)!r}, the grid now asks {want.get(key)!r}; "
                "sweep into another --out (nothing was overwritten)"
            )
    if run.metadata.get("ikbench.ikbench") != __version__:
        raise InputError(
            f"{log} was made by ikbench {run.metadata.get('ikbench.ikbench')}, this is {__version__}; "
            "sweep into another --out (nothing was overwritten)"
        )
    if run.model_xml != arm.xml:
        raise InputError(f"{log} was made with another model file; sweep into another --out (nothing was overwritten)")
    return run.result


@cache
def arm_of(model: str) -> AnyArm:
    """A sweep's arm by its model setting, loaded once per process: its runs all use it (a load is a model
    compile)."""
    return load_arm(model)


def run_one(settings: dict, out_dir: str, should_stop: Callable[[], bool] | None = None) -> dict:
    """Run one evolve (no figures) into ``out_dir``, replacing a leftover of an interrupted sweep.

    Top level and picklable: it is what the worker processes or Dask workers execute.
    """
    out = Path(out_dir)
    if out.exists():
        shutil.rmtree(out)
    arm = arm_of(settings.get("model", DEFAULT_MODEL))
    done = evolve(make_config(settings, arm), out, arm=arm, figures=False, should_stop=should_stop)
    return _row(done, out / RUN_LOG_NAME, False)


def _run_task(task: tuple[int, dict, str]) -> dict:
    """One run of a sweep in a worker process."""
    return run_one(task[1], task[2])


def _execute(
    tasks: list[tuple[int, dict, str]],
    out: Path,
    workers: int,
    scheduler: str | None,
    should_stop: Callable[[], bool],
    on_row: Callable[[int, dict], None],
) -> None:
    """Run the tasks (index, settings, folder) on local processes or a Dask cluster; ``on_row(index, row)``
    sees each completed run as it finishes.

    Once ``should_stop()`` is true no run is started any more: queued runs are cancelled (on a
    cluster, its futures), running ones finish (in this process, they stop as interrupted).
    """
    if scheduler is not None:
        dask_tasks = [(i, (settings, folder)) for i, settings, folder in tasks]
        run_on_dask(dask_tasks, run_one, scheduler, should_stop, on_row, out / DASK_LOG_NAME)
        return

    def finished(j: int, row: dict) -> list:
        if row["status"] == "completed":
            on_row(tasks[j][0], row)
        return []

    schedule(tasks, lambda task: run_one(task[1], task[2], should_stop), _run_task, finished, should_stop, workers)


def default_sweep_dir(grid: Grid, root: str | Path = "runs") -> Path:
    """``runs/sweep-<name>-<UTC time>/``."""
    return Path(root) / f"sweep-{grid.name}-{datetime.now(UTC).strftime('%Y%m%dT%H%M%SZ')}"


def sweep(
    grid: Grid,
    out_dir: str | Path | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    painter: Standby | None = None,
) -> dict:
    """Run every (cell, seed) of ``grid`` not already complete in ``out_dir``; write the tables and the figure.

    A complete run already in ``out_dir`` is reused only if it was made with exactly this
    cell's settings (InputError otherwise, before any work). ``progress(done, total)``
    sees each finished run; once ``should_stop()`` is true no run starts any more and the
    tables cover what completed (``status`` "interrupted"). Returns the paths written,
    the per-cell means and the sweep's wall time. ``painter``: the plotting standby to draw the figure
    (:func:`ikbench.standby.plotting_standby`, started earlier so that it imports beside more of the
    work), else one is started here.
    """
    if scheduler is not None and workers is not None:
        raise InputError("--workers with --scheduler: the Dask cluster decides how many workers run; give one of them")
    workers = worker_count(workers)
    if scheduler is not None:
        check_scheduler(scheduler)
    # resolved: a Dask worker's working folder is not ours
    out = prepare_out_dir(out_dir if out_dir is not None else default_sweep_dir(grid)).resolve()
    with exclusive(out, f"ikbench sweep {grid.name}"), painter or plotting_standby() as standby:
        return _sweep(grid, out, workers, scheduler, progress, should_stop, standby)


def _sweep(
    grid: Grid,
    out: Path,
    workers: int,
    scheduler: str | None,
    progress: Callable[[int, int], None] | None,
    should_stop: Callable[[], bool] | None,
    painter: Standby,
) -> dict:
    arm = arm_of(grid.model)
    runs = grid.runs
    rows: list[dict | None] = [None] * len(runs)
    tasks: list[tuple[int, dict, str]] = []
    for i, (cell, seed) in enumerate(runs):
        settings = grid.settings(cell, seed)
        folder = inside(out, run_dir(out, cell, seed))
        log = folder / RUN_LOG_NAME
        done = reusable_result(log, make_config(settings, arm), arm) if log.is_file() else None  # a new sweep: none
        if done is not None:
            rows[i] = {**cell, "seed": seed, **_row(done, log, True)}
        else:
            tasks.append((i, settings, str(folder)))
    stop = should_stop or (lambda: False)
    started = time.perf_counter()
    finished = [len(runs) - len(tasks)]

    def on_row(i: int, row: dict) -> None:
        cell, seed = runs[i]
        rows[i] = {**cell, "seed": seed, **row}
        finished[0] += 1
        if progress is not None:
            progress(finished[0], len(runs))

    if progress is not None:
        progress(finished[0], len(runs))
    _execute(tasks, out, worker_count(workers, len(tasks)), scheduler, stop, on_row)
    complete = [r for r in rows if r is not None]
    references = grade_rows(grid, complete, arm)
    wall = time.perf_counter() - started
    cells = cell_statistics(grid, complete, references)
    (figure,) = painter.run({FIGURE_NAME: sweep_figure(grid.name, list(grid.axes), cells)}, out, False)
    paths = {
        "summary_csv": str(write_csv(out / "summary.csv", grid, complete)),
        "table_md": str(write_table(out / "table.md", grid, cells)),
        "figure": str(figure),
    }
    return {
        "status": "completed" if len(complete) == len(runs) else "interrupted",
        "grid": grid.name,
        "out": str(out),
        **paths,
        "runs": len(complete),
        "skipped": sum(r["skipped"] for r in complete),
        "workers": workers if scheduler is None else None,
        "scheduler": scheduler,
        "wall_s": wall,
        "references": len({json.dumps(r["problem"], sort_keys=True) for r in references.values()}),
        "cells": cells,
    }
