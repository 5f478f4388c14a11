"""The report's result tables 4.1-4.6 (mean and std over 4 runs per cell), as shipped data."""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources


@lru_cache(maxsize=1)
def report_tables() -> dict:
    """The whole data set: ``{"setup": ..., "tables": {"4.1": {...}, ...}}``."""
    return json.loads((resources.files("ikbench") / "data" / "report_tables.json").read_text())


def report_row(table: str, lambda_: float, other: float) -> dict:
    """The row of ``table`` with this lambda and second axis (pmc or sigma_energy)."""
    spec = report_tables()["tables"][table]
    axis = spec["vary"][1]
    for row in spec["rows"]:
        if row["lambda"] == lambda_ and row[axis] == other:
            return row
    raise KeyError(f"table {table} has no row lambda={lambda_}, {axis}={other}")
