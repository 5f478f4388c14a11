"""The genetic algorithms: the continuous GA and the polynomial GA, and their shared loop."""

from __future__ import annotations

from ikbench.arm import Arm
from ikbench.config import RunConfig
from ikbench.solvers.cga import CGA
from ikbench.solvers.loop import Best, Generation, Outcome, Solver, run_ga
from ikbench.solvers.poly import PolynomialGA

SOLVERS: dict[str, type] = {"cga": CGA, "poly": PolynomialGA}


def make_solver(cfg: RunConfig, arm: Arm) -> Solver:
    """The solver for ``cfg.algorithm``."""
    return SOLVERS[cfg.algorithm](cfg, arm)


__all__ = ["CGA", "SOLVERS", "Best", "Generation", "Outcome", "PolynomialGA", "Solver", "make_solver", "run_ga"]
