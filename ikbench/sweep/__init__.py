"""Parameter sweeps (``ikbench sweep``): a grid of run settings x seeds, on local processes or a Dask cluster.

- :mod:`~ikbench.sweep.grid`: the grid file format and its checks;
- :mod:`~ikbench.sweep.execute`: running the grid, reusing complete runs, on processes or Dask;
- :mod:`~ikbench.sweep.tables`: grading each run, per-cell statistics, ``summary.csv`` and ``table.md``.

Results: ``summary.csv`` (one row per run), ``table.md`` (mean +- std per cell) and
``error_vs_energy.png`` (:func:`ikbench.figures.sweep_figure`, drawn by :func:`ikbench.plot.draw_sweep`).
"""

from ikbench.sweep.execute import default_sweep_dir, reusable_result, run_one, sweep
from ikbench.sweep.grid import Grid, builtin_grids, cell_key, load_grid, run_dir
from ikbench.sweep.tables import cell_statistics, grade_rows, write_csv, write_table

__all__ = [
    "Grid",
    "builtin_grids",
    "cell_key",
    "cell_statistics",
    "default_sweep_dir",
    "grade_rows",
    "load_grid",
    "reusable_result",
    "run_dir",
    "run_one",
    "sweep",
    "write_csv",
    "write_table",
]
