"""Parameter sweeps: a grid of evolve settings x seeds, on local processes or a Dask cluster.

A grid file (TOML) has ``[base]`` (any evolve setting), ``[axes]`` (lists whose product
is the grid) and ``[run]`` (``seeds = [...]``, optionally ``report_table = "4.2"`` to set
the report's figures beside ours). The report's six experiments ship as
``table-4.1`` ... ``table-4.6``.

Every run writes ``<out>/<cell>-s<seed>/run.mcap``. A re-run into the same folder skips
runs whose logs are complete, so an interrupted sweep loses nothing. Results:
``summary.csv`` (one row per run), ``table.md`` (mean +- std per cell) and
``error_vs_energy.png``. Each run is fixed by its seed, so the numbers are the same
whichever way the sweep runs.
"""

from __future__ import annotations

import csv
import itertools
import json
import shutil
import time
import tomllib
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib import resources
from pathlib import Path

import numpy as np

from ikbench import __version__
from ikbench.arm import Arm
from ikbench.config import SETTING_NAMES, RunConfig, make_config
from ikbench.errors import InputError
from ikbench.evolve import RUN_LOG_NAME, evolve
from ikbench.files import prepare_out_dir
from ikbench.grading import grade, problem_of, reference_optimum
from ikbench.optimize import Problem
from ikbench.report import report_tables
from ikbench.runlog import read_run
from ikbench.workers import process_pool, worker_count

ROW_FIELDS = (
    "error",
    "distance_mm",
    "simple_energy",
    "torque_rms",
    "torque_rms_dense",
    "evaluations",
    "elapsed_s",
    "status",
)
GRADE_FIELDS = ("energy_optimised", "reference_energy", "optimality_ratio", "comparable")
CELL_FIGURES = ("error", "distance_mm", "simple_energy", "torque_rms", "optimality_ratio")
ENERGY_FIELD = {"simple": "simple_energy", "torque-rms": "torque_rms"}


@dataclass(frozen=True)
class Grid:
    """A checked sweep: base settings, axes (name -> values) and seeds."""

    name: str
    base: dict
    axes: dict[str, list]
    seeds: list[int]
    report_table: str | None = None
    variants: dict[str, dict] = field(default_factory=dict)  # [variants.<name>]: settings taken together

    def settings(self, cell: dict, seed: int) -> dict:
        """The run settings of a cell: base, then the cell's variant, then its axis values, and the seed."""
        variant = self.variants.get(cell["variant"], {}) if "variant" in cell else {}
        return {**self.base, **variant, **{k: v for k, v in cell.items() if k != "variant"}, "seed": seed}

    def cells(self) -> list[dict]:
        """Every combination of the axes, in file order (first axis slowest)."""
        names = list(self.axes)
        return [dict(zip(names, values, strict=True)) for values in itertools.product(*self.axes.values())]

    @property
    def runs(self) -> list[tuple[dict, int]]:
        """Every (cell, seed), in grid order."""
        return [(cell, seed) for cell in self.cells() for seed in self.seeds]


def builtin_grids() -> list[str]:
    """Names of the grids shipped with ikbench (``table-4.1`` ... ``table-4.6``, ``solution-quality``)."""
    files = resources.files("ikbench") / "grids"
    return sorted(p.name.removesuffix(".toml") for p in files.iterdir() if p.name.endswith(".toml"))


def _grid_text(name_or_path: str) -> tuple[str, str]:
    if name_or_path in builtin_grids():
        return name_or_path, (resources.files("ikbench") / "grids" / f"{name_or_path}.toml").read_text()
    path = Path(name_or_path)
    if not path.is_file():
        raise InputError(f"grid {name_or_path!r} is neither a file nor a built-in grid ({', '.join(builtin_grids())})")
    return path.stem, path.read_text()


def load_grid(name_or_path: str, arm: Arm | None = None) -> Grid:
    """Read and check a grid; every run's settings are checked before anything runs."""
    name, text = _grid_text(name_or_path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"grid {name_or_path}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - {"base", "axes", "run", "variants"})
    if unknown:
        raise InputError(
            f"grid {name_or_path}: unknown table(s) {', '.join(unknown)}; allowed: base, axes, run, variants"
        )
    base, axes, run = data.get("base", {}), data.get("axes", {}), data.get("run", {})
    variants = data.get("variants", {})
    if not isinstance(variants, dict) or not all(isinstance(v, dict) for v in variants.values()):
        raise InputError(f"grid {name_or_path}: [variants.<name>] must be tables of settings")
    if "variant" in axes:
        raise InputError(f"grid {name_or_path}: 'variant' is not a setting; name variants as [variants.<name>]")
    for vname, vsettings in variants.items():
        bad = sorted(set(vsettings) - set(SETTING_NAMES))
        if bad:
            raise InputError(f"grid {name_or_path}: unknown setting(s) in [variants.{vname}]: {', '.join(bad)}")
    for table, keys in (("base", base), ("axes", axes)):
        bad = sorted(set(keys) - set(SETTING_NAMES))
        if bad:
            raise InputError(
                f"grid {name_or_path}: unknown setting(s) in [{table}]: {', '.join(bad)}; "
                f"allowed: {', '.join(SETTING_NAMES)}"
            )
    if "seed" in base or "seed" in axes:
        raise InputError(f"grid {name_or_path}: give seeds as [run] seeds = [...], not as a setting")
    for key, values in axes.items():
        if not isinstance(values, list) or not values:
            raise InputError(f"grid {name_or_path}: [axes] {key} must be a non-empty list, got {values!r}")
        if key in base:
            raise InputError(f"grid {name_or_path}: {key} is both in [base] and in [axes]")
    bad_run = sorted(set(run) - {"seeds", "report_table"})
    if bad_run:
        raise InputError(
            f"grid {name_or_path}: unknown key(s) in [run]: {', '.join(bad_run)}; allowed: seeds, report_table"
        )
    seeds = run.get("seeds", [0])
    if (
        not isinstance(seeds, list)
        or not seeds
        or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)
    ):
        raise InputError(f"grid {name_or_path}: [run] seeds must be a list of whole numbers >= 0, got {seeds!r}")
    for key, values in (("[run] seeds", seeds), *((f"[axes] {k}", v) for k, v in axes.items())):
        seen: list = []
        for v in values:
            if v in seen:
                raise InputError(f"grid {name_or_path}: {key} lists {v!r} twice; each value must appear once")
            seen.append(v)
    table = run.get("report_table")
    if table is not None and table not in report_tables()["tables"]:
        raise InputError(
            f"grid {name_or_path}: report_table {table!r} is not one of {', '.join(report_tables()['tables'])}"
        )
    if variants:
        axes = {"variant": list(variants), **axes}
    grid = Grid(name, base, axes, seeds, table, variants)
    arm = arm or Arm.load()
    for cell, seed in grid.runs:
        try:
            make_config(grid.settings(cell, seed), arm)
        except InputError as exc:
            raise InputError(f"grid {name_or_path}, cell {cell_key(cell)}: {exc}") from None
    return grid


def _value_text(value: object) -> str:
    return ",".join(f"{v:g}" for v in value) if isinstance(value, list) else str(value)


def cell_key(cell: dict) -> str:
    """A folder-safe name for a cell: ``lambda=0.01_pmc=0.1``, ``target=1,1,2``."""
    return "_".join(f"{k}={_value_text(v)}" for k, v in cell.items()) or "base"


def run_dir(out: Path, cell: dict, seed: int) -> Path:
    """The folder of one run of a sweep."""
    return out / f"{cell_key(cell)}-s{seed}"


def _row(result: dict, log: Path, skipped: bool) -> dict:
    return {**{k: result[k] for k in ROW_FIELDS}, "log": str(log), "skipped": skipped}


def reusable_result(log: Path, cfg: RunConfig, arm: Arm) -> dict | None:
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


def run_one(settings: dict, out_dir: str, should_stop: Callable[[], bool] | None = None) -> dict:
    """Run one evolve (no figures) into ``out_dir``, replacing a leftover of an interrupted sweep.

    Top level and picklable: it is what the worker processes or Dask workers execute.
    """
    out = Path(out_dir)
    if out.exists():
        shutil.rmtree(out)
    done = evolve(make_config(settings), out, figures=False, should_stop=should_stop)
    return _row(done, out / RUN_LOG_NAME, False)


def _execute(
    tasks: list[tuple[int, dict, str]], workers: int, scheduler: str | None, should_stop: Callable[[], bool]
) -> Iterator[tuple[int, dict]]:
    """Yield (task index, row) as runs finish, on local processes or a Dask cluster.

    Once ``should_stop()`` is true no run is started any more: queued runs are cancelled
    (on a cluster, its futures), running ones finish and are yielded.
    """
    if scheduler is not None:
        try:
            from distributed import Client
            from distributed import as_completed as dask_completed
        except ImportError:
            raise InputError("--scheduler needs Dask: pip install 'ikbench[dask]'") from None
        try:
            client = Client(scheduler, timeout=10)
        except OSError as exc:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        with client:
            futures = [client.submit(run_one, s, d, pure=False) for _, s, d in tasks]
            index = {f.key: i for (i, _, _), f in zip(tasks, futures, strict=True)}
            done_keys = set()
            for future in dask_completed(futures):
                done_keys.add(future.key)
                if future.status == "finished":
                    yield index[future.key], future.result()
                if should_stop():
                    client.cancel([f for f in futures if f.key not in done_keys])
                    break
        return
    if workers == 1:
        for i, s, d in tasks:
            if should_stop():
                return
            row = run_one(s, d, should_stop)
            if row["status"] == "completed":
                yield i, row
        return
    pool = process_pool(workers)
    try:
        pending = {pool.submit(run_one, s, d): i for i, s, d in tasks}
        stopping = False
        while pending:
            finished, _ = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            for future in finished:
                i = pending.pop(future)
                if not future.cancelled():
                    yield i, future.result()
            if should_stop() and not stopping:
                stopping = True
                for future in list(pending):
                    if future.cancel():
                        pending.pop(future)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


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
) -> dict:
    """Run every (cell, seed) of ``grid`` not already complete in ``out_dir``; write the tables.

    A complete run already in ``out_dir`` is reused only if it was made with exactly this
    cell's settings (InputError otherwise, before any work). ``progress(done, total)``
    sees each finished run; once ``should_stop()`` is true no run starts any more and the
    tables cover what completed (``status`` "interrupted"). Returns the paths written,
    the per-cell means and the sweep's wall time.
    """
    workers = worker_count(workers)
    out = prepare_out_dir(out_dir if out_dir is not None else default_sweep_dir(grid))
    arm = Arm.load()
    runs = grid.runs
    rows: list[dict | None] = [None] * len(runs)
    tasks: list[tuple[int, dict, str]] = []
    for i, (cell, seed) in enumerate(runs):
        settings = grid.settings(cell, seed)
        folder = run_dir(out, cell, seed)
        done = reusable_result(folder / RUN_LOG_NAME, make_config(settings, arm), arm)
        if done is not None:
            rows[i] = {**cell, "seed": seed, **_row(done, folder / RUN_LOG_NAME, True)}
        else:
            tasks.append((i, settings, str(folder)))
    stop = should_stop or (lambda: False)
    started = time.perf_counter()
    finished = len(runs) - len(tasks)
    if progress is not None:
        progress(finished, len(runs))
    for i, row in _execute(tasks, workers, scheduler, stop):
        cell, seed = runs[i]
        rows[i] = {**cell, "seed": seed, **row}
        finished += 1
        if progress is not None:
            progress(finished, len(runs))
    complete = [r for r in rows if r is not None]
    references = grade_rows(grid, complete, arm)
    wall = time.perf_counter() - started
    cells = cell_statistics(grid, complete, references)
    paths = {
        "summary_csv": str(write_csv(out / "summary.csv", grid, complete)),
        "table_md": str(write_table(out / "table.md", grid, cells)),
        "figure": str(plot_cells(out / "error_vs_energy.png", grid, cells)),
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


def _cell_config(grid: Grid, cell: dict, arm: Arm, seed: int = 0) -> RunConfig:
    return make_config(grid.settings(cell, seed), arm)


def grade_rows(grid: Grid, rows: list[dict], arm: Arm | None = None) -> dict[str, dict]:
    """Grade every row against the reference optimum of its problem, one optimise per distinct problem.

    Adds energy_optimised, reference_energy, optimality_ratio (E / E*) and comparable (within
    1 mm of the target) to each row; returns the reference records by cell key.
    """
    arm = arm or Arm.load()
    by_problem: dict[Problem, dict] = {}
    by_cell: dict[str, dict] = {}
    for cell in grid.cells():
        cfg = _cell_config(grid, cell, arm)
        problem = problem_of(cfg)
        if problem not in by_problem:
            by_problem[problem] = reference_optimum(arm, problem, starts=cfg.starts)
        by_cell[cell_key(cell)] = {**by_problem[problem], "energy_kind": cfg.energy}
    for row in rows:
        ref = by_cell[cell_key({k: row[k] for k in grid.axes})]
        energy = float(row[ENERGY_FIELD[ref["energy_kind"]]])
        block = grade(energy, float(row["distance_mm"]), ref)
        row.update(
            energy_optimised=energy,
            reference_energy=ref["energy"],
            optimality_ratio=block["optimality_ratio"],
            comparable=block["comparable"],
        )
    return by_cell


def cell_statistics(grid: Grid, rows: list[dict], references: dict[str, dict] | None = None) -> list[dict]:
    """Mean and std (ddof = 0) over seeds of error, both energies and E / E*, per cell; E* and the baseline."""
    out = []
    for cell in grid.cells():
        mine = [r for r in rows if all(r[k] == v for k, v in cell.items())]
        stats: dict = {**cell, "runs": len(mine)}
        ref = (references or {}).get(cell_key(cell))
        if ref is not None:
            stats.update(
                reference_energy=ref["energy"],
                baseline_energy=ref["baseline"]["energy"],
                energy_kind=ref["energy_kind"],
                comparable_runs=sum(bool(r.get("comparable")) for r in mine),
            )
        for name in CELL_FIGURES:
            values = np.array([r[name] for r in mine if name in r], dtype=float)
            stats[f"{name}_mean"] = float(values.mean()) if len(values) else float("nan")
            stats[f"{name}_std"] = float(values.std()) if len(values) else float("nan")
        if grid.report_table:
            ref = _report_cell(grid.report_table, cell)
            if ref is not None:
                stats.update({f"report_{k}": ref[k] for k in ("error_mean", "error_std", "energy_mean", "energy_std")})
        out.append(stats)
    return out


def _report_cell(table: str, cell: dict) -> dict | None:
    for row in report_tables()["tables"][table]["rows"]:
        if all(k in row and float(row[k]) == float(v) for k, v in cell.items()):
            return row
    return None


def write_csv(path: Path, grid: Grid, rows: list[dict]) -> Path:
    """summary.csv: every axis value, seed, the run's figures, status and log path."""
    fields = [*grid.axes, "seed", *ROW_FIELDS, *GRADE_FIELDS, "log"]
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    return path


def _pm(mean: float, std: float) -> str:
    return f"{mean:.3g} ± {std:.3g}"


def write_table(path: Path, grid: Grid, cells: list[dict]) -> Path:
    """table.md: mean ± std per cell (and the report's figures when the grid names its table)."""
    head = [*grid.axes, "runs", "error e [m²]", "distance [mm]", "simple energy", "torque RMS [N m]", "E / E*"]
    head += ["E*", "baseline"]
    head.append("runs within 1 mm")
    with_report = any("report_error_mean" in c for c in cells)
    if with_report:
        head += [f"report {grid.report_table}: error", f"report {grid.report_table}: energy"]
    lines = [
        f"# Sweep {grid.name}",
        "",
        f"Base settings: {grid.base}; seeds {grid.seeds}; mean ± std over seeds.",
        "E / E*: the energy each run optimised over the reference optimum of its problem (`ikbench optimize`, "
        "exact reach); a run farther than 1 mm from the target solved an easier problem, so its ratio flatters it. "
        "Baseline: the best IK configuration reached by joint-space interpolation.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for c in cells:
        row = [str(c[k]) for k in grid.axes] + [str(c["runs"])]
        row += [_pm(c[f"{n}_mean"], c[f"{n}_std"]) for n in CELL_FIGURES]
        if "reference_energy" in c:
            row += [f"{c['reference_energy']:.4g}", f"{c['baseline_energy']:.4g}", str(c["comparable_runs"])]
        else:
            row += ["", "", ""]
        if with_report:
            row += [
                _pm(c["report_error_mean"], c["report_error_std"]) if "report_error_mean" in c else "",
                _pm(c["report_energy_mean"], c["report_energy_std"]) if "report_energy_mean" in c else "",
            ]
        lines.append("| " + " | ".join(row) + " |")
    path.write_text("\n".join(lines) + "\n")
    return path


def plot_cells(path: Path, grid: Grid, cells: list[dict]) -> Path:
    """Mean error vs mean energy per cell (log-log), with std bars; E* and the baseline as lines.

    The energy axis is the one the cells optimised (the simple energy when they differ).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = {c.get("energy_kind", "simple") for c in cells}
    kind = kinds.pop() if len(kinds) == 1 else "simple"
    field = ENERGY_FIELD[kind]
    fig, ax = plt.subplots(figsize=(8, 6), constrained_layout=True)
    drawn: set[float] = set()
    for c in cells:
        if c.get("energy_kind") == kind and c["reference_energy"] not in drawn:
            first = not drawn
            drawn.add(c["reference_energy"])
            ax.axvline(
                c["reference_energy"], color="k", ls="--", lw=1, label="E* (reference optimum)" if first else None
            )
            ax.axvline(c["baseline_energy"], color="0.5", ls=":", lw=1, label="trivial baseline" if first else None)
    for c in cells:
        label = ", ".join(f"{k}={v}" for k, v in c.items() if k in grid.axes)
        ax.errorbar(
            c[f"{field}_mean"],
            c["error_mean"],
            xerr=c[f"{field}_std"],
            yerr=c["error_std"],
            fmt="o",
            capsize=2,
            label=label,
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"{'simple energy' if kind == 'simple' else 'torque RMS [N m]'} (mean over seeds)")
    ax.set_ylabel("error e [m²] (mean over seeds)")
    ax.set_title(f"Sweep {grid.name}: error vs energy per cell")
    ax.grid(alpha=0.3, which="both")
    if len(cells) <= 20:
        ax.legend(fontsize=7, loc="best")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
