"""The evolutionary solvers: the report's CGA and polynomial GA (their shared DEAP loop), NSGA-II and
CMA-ES over the CGA's representation."""

from __future__ import annotations

from ikbench.arm import Arm
from ikbench.config import RunConfig
from ikbench.solvers.cga import CGA
from ikbench.solvers.loop import Best, Generation, Outcome, Solver, run_ga
from ikbench.solvers.poly import PolynomialGA

# algorithm -> the representation it searches (NSGA-II and CMA-ES use the CGA's)
SOLVERS: dict[str, type] = {"cga": CGA, "poly": PolynomialGA, "nsga2": CGA, "cmaes": CGA}


def make_solver(cfg: RunConfig, arm: Arm) -> Solver:
    """The solver for ``cfg.algorithm``."""
    return SOLVERS[cfg.algorithm](cfg, arm)


__all__ = ["CGA", "SOLVERS", "Best", "Generation", "Outcome", "PolynomialGA", "Solver", "make_solver", "run_ga"]
