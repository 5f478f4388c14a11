"""A sweep's results: every run graded against its problem's reference optimum, per-cell statistics,
``summary.csv`` and ``table.md`` (the figure is :func:`ikbench.figures.sweep_figure`, drawn by
:func:`ikbench.plot.draw_sweep`)."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ikbench.arm import Arm
from ikbench.config import RunConfig, make_config
from ikbench.files import write_atomic
from ikbench.grading import grade, reference_optimum
from ikbench.problem import ENERGIES, Problem
from ikbench.report import report_tables
from ikbench.sweep.grid import Grid, cell_key

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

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


def _cell_config(grid: Grid, cell: dict, arm: AnyArm, seed: int = 0) -> RunConfig:
    return make_config(grid.settings(cell, seed), arm)


def grade_rows(grid: Grid, rows: list[dict], arm: AnyArm | None = None) -> dict[str, dict]:
    """Grade every row against the reference optimum of its problem, one optimise per distinct problem.

    Adds energy_optimised, reference_energy, optimality_ratio (E / E*) and comparable (within
    1 mm of the target) to each row; returns the reference records by cell key.
    """
    arm = arm or Arm.load()
    by_problem: dict[Problem, dict] = {}
    by_cell: dict[str, dict] = {}
    for cell in grid.cells():
        cfg = _cell_config(grid, cell, arm)
        problem = cfg.problem
        if problem not in by_problem:
            by_problem[problem] = reference_optimum(arm, problem, starts=cfg.starts)
        by_cell[cell_key(cell)] = {**by_problem[problem], "energy_kind": problem.energy}
    for row in rows:
        ref = by_cell[cell_key({k: row[k] for k in grid.axes})]
        energy = float(row[ENERGIES[ref["energy_kind"]].field])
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
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=fields, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    return write_atomic(path, text.getvalue())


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
    return write_atomic(path, "\n".join(lines) + "\n")
