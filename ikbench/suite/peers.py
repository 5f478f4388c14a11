"""The peers: other people's optimisers, by their own libraries at their authors' defaults, through the
public instance API only (:class:`~ikbench.suite.instance.Instance`).

Each adapter is a function ``(instance, seed) -> None`` that spends at most the instance's budget
and reads like the library's own examples. Where a library cannot be told an exact evaluation
budget (its last generation would run past it), :func:`capped` evaluates the rows that fit and
gives the others +inf, and the run ends there. Deviations from a library's defaults are the budget
itself and, for scipy's ``differential_evolution``, ``polish=False`` (its L-BFGS-B polish would
spend evaluations past the budget); each is named in the adapter.

The libraries are the ``peers`` extra: ``pip install "ikbench[peers]"``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ikbench.evaluation import BudgetExhausted
from ikbench.suite.instance import Instance


def capped(instance: Instance, X: np.ndarray) -> np.ndarray:
    """f of the rows of ``X`` that the budget still covers, +inf for the rest (not evaluated)."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    out = np.full(len(X), np.inf)
    n = min(len(X), instance.remaining)
    if n:
        out[:n] = instance(X[:n])
    return out


def cma_ipop(instance: Instance, seed: int) -> None:
    """CMA-ES (``cma``, Hansen) with IPOP restarts: default population 4 + 3 ln d, doubled at each
    restart, from the instance's start point with sigma0 0.01 rad (:data:`ikbench.solvers.cmaes.SIGMA0`,
    the authors' rule: the optimum within x0 +- 3 sigma0)."""
    import cma

    from ikbench.solvers.cmaes import SIGMA0

    def objective(X: list) -> list:
        return capped(instance, np.asarray(X)).tolist()

    options = {
        "bounds": [instance.lower.tolist(), instance.upper.tolist()],
        "maxfevals": instance.remaining,
        "seed": seed + 1,  # cma takes 0 as "random"
        "verbose": -9,
    }
    with contextlib.suppress(BudgetExhausted):  # capped() keeps it within; cma may still ask once more
        cma.fmin2(None, instance.x0, SIGMA0, options, restarts=9, incpopsize=2, parallel_objective=objective)


def _pymoo(instance: Instance, seed: int, algorithm: object) -> None:
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize

    class Suite(Problem):
        def __init__(self) -> None:
            super().__init__(n_var=instance.dimension, n_obj=1, xl=instance.lower, xu=instance.upper)

        def _evaluate(self, x: np.ndarray, out: dict, *args: object, **kwargs: object) -> None:
            out["F"] = capped(instance, x)

    minimize(Suite(), algorithm, termination=("n_eval", instance.remaining), seed=seed, verbose=False)


def pymoo_ga(instance: Instance, seed: int) -> None:
    """pymoo's GA at its defaults (population 100, SBX, polynomial mutation, tournament selection)."""
    from pymoo.algorithms.soo.nonconvex.ga import GA

    _pymoo(instance, seed, GA())


def pymoo_de(instance: Instance, seed: int) -> None:
    """pymoo's differential evolution at its defaults (DE/rand/1/bin, population 100)."""
    from pymoo.algorithms.soo.nonconvex.de import DE

    _pymoo(instance, seed, DE())


NEVERGRAD_WORKERS = 30  # candidates asked before any is told: one batched evaluation each


def nevergrad_ngopt(instance: Instance, seed: int) -> None:
    """Nevergrad's NGOpt (its algorithm selector) told the budget and :data:`NEVERGRAD_WORKERS` workers:
    it asks that many candidates, they are scored in one batched call, then told. (With one worker
    NGOpt picks a sequential method that took 93 s for 3,000 evaluations on the default instance.)"""
    import nevergrad as ng

    parametrization = ng.p.Array(init=instance.x0, lower=instance.lower, upper=instance.upper)
    parametrization.random_state = np.random.RandomState(seed)
    optimizer = ng.optimizers.NGOpt(
        parametrization=parametrization, budget=instance.remaining, num_workers=NEVERGRAD_WORKERS
    )
    while instance.remaining > 0:
        candidates = [optimizer.ask() for _ in range(min(NEVERGRAD_WORKERS, instance.remaining))]
        values, _ = instance.evaluate(np.array([c.value for c in candidates]))
        for candidate, value in zip(candidates, values, strict=True):
            optimizer.tell(candidate, float(value))


def scipy_de(instance: Instance, seed: int) -> None:
    """scipy's ``differential_evolution``, vectorised, at its defaults (best1bin, popsize 15 x d, Latin
    hypercube init), ``maxiter`` from the budget and ``polish=False`` (its polish is past the budget)."""
    from scipy.optimize import Bounds, differential_evolution

    population = 15 * instance.dimension
    maxiter = max(instance.remaining // population - 1, 0)

    def objective(X: np.ndarray) -> np.ndarray:  # scipy passes (d, S)
        return capped(instance, X.T)

    differential_evolution(
        objective,  # type: ignore[arg-type]  # vectorized: scipy passes (d, S), takes (S,)
        Bounds(instance.lower, instance.upper),
        maxiter=maxiter,
        rng=np.random.default_rng(seed),
        vectorized=True,
        updating="deferred",
        polish=False,
        tol=0.0,
    )


def slsqp(instance: Instance, seed: int) -> None:
    """Multi-start SLSQP (scipy) on the constrained formulation with its exact gradients: from the start
    point, then from points drawn uniformly in the box, until the budget is spent."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(seed)
    x0 = instance.x0
    constraint = {"type": "eq", "fun": instance.constraint, "jac": instance.constraint_jacobian}
    bounds = list(zip(instance.lower, instance.upper, strict=True))
    while instance.remaining > 0:
        try:
            minimize(  # type: ignore[call-overload]
                lambda x: instance(x),
                x0,
                jac=instance.gradient,
                method="SLSQP",
                bounds=bounds,
                constraints=[constraint],
                options={"maxiter": 500},
            )
        except BudgetExhausted:
            return
        x0 = rng.uniform(instance.lower, instance.upper)


def random_search(instance: Instance, seed: int) -> None:
    """The floor: points drawn uniformly in the box, in batches of 100."""
    rng = np.random.default_rng(seed)
    while instance.remaining > 0:
        n = min(100, instance.remaining)
        instance(rng.uniform(instance.lower, instance.upper, (n, instance.dimension)))


@dataclass(frozen=True)
class Peer:
    """An optimiser from another library: its adapter, the formulation it solves and its library."""

    name: str
    run: Callable[[Instance, int], None]
    formulation: str
    library: str  # the module it imports (the peers extra)
    description: str
    min_budget: int = 1  # the least budget it can run on (a GA's first generation)


PEERS = {
    p.name: p
    for p in (
        Peer("cma-ipop", cma_ipop, "exact", "cma", "CMA-ES, default population, IPOP restarts (cma)"),
        Peer("pymoo-ga", pymoo_ga, "exact", "pymoo", "genetic algorithm at pymoo's defaults"),
        Peer("pymoo-de", pymoo_de, "exact", "pymoo", "differential evolution at pymoo's defaults"),
        Peer("nevergrad-ngopt", nevergrad_ngopt, "exact", "nevergrad", "Nevergrad's NGOpt selector"),
        Peer("scipy-de", scipy_de, "exact", "scipy", "scipy's differential_evolution, vectorised"),
        Peer("scipy-slsqp", slsqp, "constrained", "scipy", "multi-start SLSQP with exact gradients"),
        Peer("random", random_search, "exact", "numpy", "uniform random search in the box (the floor)"),
    )
}


def missing_library(peer: Peer) -> str | None:
    """The message for a peer whose library is not installed (None: it is)."""
    import importlib.util

    if importlib.util.find_spec(peer.library) is None:
        return f'peer {peer.name!r} needs {peer.library}: pip install "ikbench[peers]"'
    return None
