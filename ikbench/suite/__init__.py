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

The second suite, ``ikb-chain-1``, scales in dimension over other arms (planar chains of 2-40 joints, the
Franka Panda, the UR5e): ``instance("ikb-chain-1/12")`` (its formulations: report, the default there,
and constrained).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from ikbench.evaluation import REPORT_BUDGET, BudgetExhausted
from ikbench.suite.instance import FORMULATIONS, Instance, formulation_on
from ikbench.suite.instances import CHAIN_SUITE, SUITE, SUITES, optimum, spec, specs


def instance(key: str | int = 0, formulation: str | None = None, budget: int = REPORT_BUDGET) -> Instance:
    """Instance ``key`` (an id, a number or a name; a number is of :data:`SUITE`) in ``formulation`` (default:
    exact on ``ikb-phys-1``, report on ``ikb-chain-1``)."""
    s = spec(key)
    return Instance(s, formulation or formulation_on("exact", s), budget)


def listing(suite: str = SUITE) -> list[dict]:
    """Every instance of ``suite``: id, name, target (m), its distance from the shoulder (m; on a chain, from its
    first joint), E* (N m, None: not shipped) and, on ``ikb-chain-1``, the arm, its joints, the duration (s) and
    the dimension of the constrained formulation."""
    rows, arms = [], {}
    for s in specs(suite):
        row: dict[str, object] = {"id": s.id, "name": s.name, "target": list(s.target)}
        if s.suite == CHAIN_SUITE:
            from ikbench.chain import Chain

            if s.model not in arms:  # each arm loaded once (two or four instances an arm)
                arms[s.model] = Chain.shipped(s.model)
            arm = arms[s.model]
            base = sum((v - b) ** 2 for v, b in zip(s.target, arm.base, strict=True)) ** 0.5
            row.update(distance_m=round(float(base), 4), model=s.model, joints=arm.joints, duration=s.duration)
            row["dimension"] = s.dimension
        else:
            row["distance_m"] = round(sum(v * v for v in s.target) ** 0.5, 4)
        row["optimum"] = optimum(s.id)
        rows.append(row)
    return rows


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
    suite: str = SUITE,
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
    return suite_run(
        [optimise], out, keys, chosen, budget, workers, scheduler, name=name, formulation=formulation, suite=suite
    )


__all__ = [
    "FORMULATIONS",
    "REPORT_BUDGET",
    "SUITE",
    "SUITES",
    "BudgetExhausted",
    "Instance",
    "instance",
    "listing",
    "run",
    "spec",
]
