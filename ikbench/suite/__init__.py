"""The benchmark suite: instances with known optima, the Python API an optimiser calls, the peers, the
experiment runner and its report (``ikbench suite``).

- :mod:`~ikbench.suite.instances`: which targets (a named, versioned suite), their problem, E*;
- :mod:`~ikbench.suite.instance`: :class:`Instance`, one instance in one formulation as an optimiser sees it;
- :mod:`~ikbench.suite.record`: an instance's run as a ``run.mcap`` like evolve's;
- :mod:`~ikbench.suite.optima`: the wide searches behind the shipped E*, and their verification;
- :mod:`~ikbench.suite.peers`: other libraries' optimisers at their authors' defaults;
- :mod:`~ikbench.suite.experiment`: instances x algorithms x seeds, resumable, IOHprofiler data;
- :mod:`~ikbench.suite.leaderboard`: the runtime ECDF, the fixed-budget table, the workspace map.

A researcher's optimiser needs only this::

    from ikbench.suite import instance

    problem = instance("report", formulation="exact")   # d = 73, box bounds, budget 15,300
    f = problem(X)                                       # X (P, 73) -> f (P,), torque RMS in N m
    problem.precision()                                  # best so far / E* - 1
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from ikbench.evaluation import REPORT_BUDGET, BudgetExhausted
from ikbench.suite.instance import FORMULATIONS, Instance
from ikbench.suite.instances import SUITE, optimum, spec, specs


def instance(key: str | int = 0, formulation: str = "exact", budget: int = REPORT_BUDGET) -> Instance:
    """Instance ``key`` (an id, a number or a name) of suite :data:`SUITE` in ``formulation``."""
    return Instance(key, formulation, budget)


def listing() -> list[dict]:
    """Every instance: id, name, target (m), its distance from the shoulder (m) and E* (N m, None: not shipped)."""
    return [
        {
            "id": s.id,
            "name": s.name,
            "target": list(s.target),
            "distance_m": round(sum(v * v for v in s.target) ** 0.5, 4),
            "optimum": optimum(s.id),
        }
        for s in specs()
    ]


def run(
    optimise: Callable[..., object] | str,
    out: str | Path,
    instances: Sequence[str | int] | None = None,
    seeds: Sequence[int] | None = None,
    budget: int = REPORT_BUDGET,
    name: str | None = None,
    formulation: str | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
) -> dict:
    """Your optimiser through the whole benchmark: ``optimise(instance, seed)`` (or ``optimise(instance)``),
    a callable or its import path ``module:callable``, on ``instances`` (default: all) x ``seeds`` into
    ``out``, as ``ikbench suite run`` runs the suite's own: each run's trace, log and IOHprofiler data,
    resumable. ``name`` names its runs (default: the callable's name), ``formulation`` what it solves
    (default: its ``formulation`` attribute, else ``exact``); ``seeds`` default 0-4. Returns the counts and
    paths."""
    from ikbench.suite.experiment import DEFAULT_SEEDS, suite_run

    keys = None if instances is None else [str(i) for i in instances]
    chosen = DEFAULT_SEEDS if seeds is None else seeds
    return suite_run([optimise], out, keys, chosen, budget, workers, scheduler, name=name, formulation=formulation)


__all__ = [
    "FORMULATIONS",
    "REPORT_BUDGET",
    "SUITE",
    "BudgetExhausted",
    "Instance",
    "instance",
    "listing",
    "run",
    "spec",
]
