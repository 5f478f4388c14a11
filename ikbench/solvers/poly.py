"""The polynomial GA (report 3.2.2): genomes are the coefficients a_h1..a_hNT of (27).

SBX crossover and Gaussian mutation on the genes, each followed by regularisation (31)-(32)
and, with ``boundary = "rest"``, the projection onto a_h1 = 0, qd_h(T) = 0
(:class:`~ikbench.encoding.PolynomialEncoding`): the end conditions hold by the representation,
not by a penalty. The report's generational loop (:class:`~ikbench.solvers.ga.GenerationalGA`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ikbench.encoding import PolynomialEncoding
from ikbench.errors import InputError
from ikbench.fitness import Objective
from ikbench.operators import gaussian_mutation, sbx_crossover
from ikbench.problem import Problem
from ikbench.solvers.base import Entry, at_least, at_most, setting
from ikbench.solvers.ga import GAParams, GenerationalGA

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

NAME = "poly"
MAX_COEFFICIENTS = 40  # N_T: T^40 is finite for any duration the settings allow (at most 60 s)
REFUSES = {
    "reach": "reach exact is for the CGA (and cmaes): the polynomial GA's regularisation (31)-(32) scales the "
    "coefficients, which moves the final configuration off the target",
    "polish": "polish refines the CGA's spline samples; algorithm 'poly' has none to refine",
}


@dataclass(frozen=True)
class PolyParams(GAParams):
    """The polynomial GA's parameters (report defaults)."""

    generations: int = setting(70, "generations of variation (0 for the optimiser)")
    coefficients: int = setting(10, "N_T, polynomial degree (27)")
    sigma_mut: float = setting(0.1, "Gaussian mutation sigma of the polynomial GA, rad/s^m")
    eta: float = setting(2.0, "SBX distribution index")

    def check(self, problem: Problem) -> None:
        super().check(problem)
        at_least("coefficients", self.coefficients, 1)
        at_most("coefficients", self.coefficients, MAX_COEFFICIENTS, "t^N_T must stay a finite number")
        if problem.boundary == "rest" and self.coefficients < 3:
            raise InputError(
                f"coefficients must be >= 3 with boundary rest (qd(0) = qd(T) = 0 leaves N_T - 2 free), "
                f"got {self.coefficients}"
            )
        for name in ("sigma_mut", "eta"):
            if getattr(self, name) <= 0:
                raise InputError(f"{name} must be > 0, got {getattr(self, name)}")
        at_most("sigma_mut", self.sigma_mut, 1e3, "a mutation wider than that only saturates at the limits")


class PolyVariation:
    """The polynomial GA's operators on a :class:`PolynomialEncoding`'s genomes."""

    def __init__(self, params: PolyParams, encoding: PolynomialEncoding) -> None:
        self.params, self.encoding = params, encoding

    def initialize(self, rng: np.random.Generator) -> np.ndarray:
        """Coefficients uniform in [-1, 1], regularised (31)-(32)."""
        genome = rng.uniform(-1.0, 1.0, (self.params.population, self.params.coefficients, len(self.encoding.start)))
        return self.encoding.regularize(genome)

    def vary(self, parents: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """SBX then Gaussian mutation on the genes, each followed by regularisation."""
        p, shape = self.params, parents.shape
        flat = sbx_crossover(rng, parents.reshape(shape[0], -1), p.pci, p.pcc, p.eta)
        children = self.encoding.regularize(flat.reshape(shape))
        flat = gaussian_mutation(rng, children.reshape(shape[0], -1), p.pmi, p.pmc, p.sigma_mut)
        return self.encoding.regularize(flat.reshape(shape))


class PolynomialGA(GenerationalGA):
    """The report's polynomial GA."""

    name = NAME

    def __init__(self, params: PolyParams, problem: Problem, arm: AnyArm, objective: Objective, seed: int) -> None:
        encoding = PolynomialEncoding(problem, arm, params.coefficients)
        super().__init__(encoding, PolyVariation(params, encoding), objective, seed)


ENTRY = Entry(
    NAME, PolyParams, PolynomialGA, "the report's polynomial GA: the coefficients of (27) are the genome", REFUSES
)
