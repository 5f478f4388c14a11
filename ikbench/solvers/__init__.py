"""The algorithms, by name: each is one module with its parameters, an ask/tell class and its ``ENTRY``.

:data:`MODULES` lists them (name -> module in ``ikbench/solvers/``); :func:`registry` imports them
on first use and maps each name to its :class:`~ikbench.solvers.base.Entry` (parameters, factory,
a line of description, the settings it refuses and why). The configuration's checks, the command
line's choices, the run and the tests read it: an algorithm is added by writing its module and
one line here (docs/architecture.md, "Adding an algorithm").
"""

from __future__ import annotations

from functools import cache
from importlib import import_module
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ikbench.fitness import Objective
    from ikbench.problem import Problem
    from ikbench.robot import AnyArm
    from ikbench.solvers.base import Algorithm, Entry, Params

MODULES: dict[str, str] = {  # algorithm name -> its module, one line an algorithm
    "cga": "cga",
    "poly": "poly",
    "nsga2": "nsga2",
    "cmaes": "cmaes",
    "random": "random_search",
}
NAMES: tuple[str, ...] = tuple(MODULES)
DEFAULT_ALGORITHM = NAMES[0]  # the first listed: the report's CGA


@cache
def registry() -> dict[str, Entry]:
    """Every algorithm's entry, by name (the modules imported on first use)."""
    entries = {name: import_module(f"ikbench.solvers.{module}").ENTRY for name, module in MODULES.items()}
    for name, entry in entries.items():
        assert entry.name == name, f"ikbench/solvers/{MODULES[name]}.py registers {entry.name!r}, listed as {name!r}"
    return entries


def make_algorithm(
    name: str, params: Params, problem: Problem, arm: AnyArm, objective: Objective, seed: int
) -> Algorithm:
    """The algorithm ``name`` with its parameters, on ``problem``, scoring with ``objective``."""
    return registry()[name].factory(params, problem, arm, objective, seed)
