"""Sweep grids: a TOML file of base settings, axes and seeds, checked before anything runs.

A grid file has ``[base]`` (any run setting), ``[axes]`` (lists whose product is the grid),
``[variants.<name>]`` (settings taken together, one axis) and ``[run]`` (``seeds = [...]``,
optionally ``report_table = "4.2"`` to set the report's figures beside ours). The report's six
experiments ship as ``table-4.1`` ... ``table-4.6``; ``solution-quality`` and ``beyond`` grade
the GAs against the reference optimum.
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

from ikbench.arm import Arm
from ikbench.config import SETTING_NAMES, make_config
from ikbench.errors import InputError
from ikbench.files import parse_toml, read_text
from ikbench.problem import Problem, check_problem
from ikbench.report import report_tables
from ikbench.robot import DEFAULT_MODEL, load_arm

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

MAX_RUNS = 100_000  # a grid's runs: each is a run folder and a row; counted before any is built
_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,63}")  # a variant's name: safe as part of a folder name


@dataclass(frozen=True)
class Grid:
    """A checked sweep: base settings, axes (name -> values) and seeds."""

    name: str
    base: dict
    axes: dict[str, list]
    seeds: list[int]
    report_table: str | None = None
    variants: dict[str, dict] = field(default_factory=dict)  # [variants.<name>]: settings taken together

    @property
    def model(self) -> str:
        """The arm every run of the grid uses (its [base] model setting; the report's arm by default)."""
        return self.base.get("model", DEFAULT_MODEL)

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
    if not path.exists():
        raise InputError(f"grid {name_or_path!r} is neither a file nor a built-in grid ({', '.join(builtin_grids())})")
    return path.stem, read_text(path, "grid")


def load_grid(name_or_path: str, arm: AnyArm | None = None) -> Grid:
    """Read and check a grid; every run's settings are checked before anything runs."""
    name, text = _grid_text(name_or_path)
    data = parse_toml(text, f"grid {name_or_path}")
    unknown = sorted(set(data) - {"base", "axes", "run", "variants"})
    if unknown:
        raise InputError(
            f"grid {name_or_path}: unknown table(s) {', '.join(unknown)}; allowed: base, axes, run, variants"
        )
    base, axes, run = data.get("base", {}), data.get("axes", {}), data.get("run", {})
    variants = data.get("variants", {})
    for table, value in (("base", base), ("axes", axes), ("run", run), ("variants", variants)):
        if not isinstance(value, dict):
            raise InputError(f"grid {name_or_path}: [{table}] must be a table, got {type(value).__name__} {value!r}")
    if not isinstance(variants, dict) or not all(isinstance(v, dict) for v in variants.values()):
        raise InputError(f"grid {name_or_path}: [variants.<name>] must be tables of settings")
    if "variant" in axes:
        raise InputError(f"grid {name_or_path}: 'variant' is not a setting; name variants as [variants.<name>]")
    for vname, vsettings in variants.items():
        if not _NAME.fullmatch(vname):
            raise InputError(
                f"grid {name_or_path}: variant name {vname!r} is not allowed; a name is 1-64 letters, digits, "
                "'-', '_' or '.', not starting with '.' (it names the variant's run folders)"
            )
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
    if any("model" in table for table in (axes, *variants.values())):
        raise InputError(
            f"grid {name_or_path}: a sweep runs on one arm: give model in [base], not as an axis or a variant"
        )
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
    if table is not None and base.get("model", DEFAULT_MODEL) != DEFAULT_MODEL:
        raise InputError(
            f"grid {name_or_path}: report_table sets the report's figures beside ours, and they are of its 4-DOF "
            f"arm; this grid's model is {str(base['model'])[:80]!r}"
        )
    if variants:
        axes = {"variant": list(variants), **axes}
    size = len(seeds) * math.prod(len(v) for v in axes.values())
    if size > MAX_RUNS:
        raise InputError(f"grid {name_or_path} has {size} runs (cells x seeds); at most {MAX_RUNS} are allowed")
    grid = Grid(name, base, axes, seeds, table, variants)
    folders: dict[str, dict] = {}
    for cell in grid.cells():  # two cells in one folder would overwrite each other's runs
        other = folders.setdefault(cell_key(cell), cell)
        if other is not cell:
            raise InputError(
                f"grid {name_or_path}: cells {other} and {cell} would share the run folder {cell_key(cell)!r}; "
                "make the axis values differ in their first 6 significant digits"
            )
    if arm is None:  # the grid's [base] model (checked by make_config below; loaded first for its message)
        try:
            arm = load_arm(grid.model) if isinstance(grid.model, str) else Arm.load()
        except InputError as exc:
            raise InputError(f"grid {name_or_path}: {exc}") from None
    checked: set[Problem] = set()  # the problems found sound: a grid's runs share a few (each check solves the IK)
    for cell, seed in grid.runs:
        try:
            cfg = make_config(grid.settings(cell, seed), arm)
            if cfg.problem not in checked:
                check_problem(cfg.problem, arm, exact_reach=True)  # every run is graded against E*
                checked.add(cfg.problem)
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
