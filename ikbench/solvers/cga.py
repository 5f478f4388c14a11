"""The continuous GA (report 2.3, 3.2.1): genomes are the sampled trajectories themselves.

Initial curves (6) or (7), crossover (8)-(10), mutation (11)-(13), saturation (26) after each
(:mod:`ikbench.operators`), in the report's generational loop (:class:`~ikbench.solvers.ga.GenerationalGA`).
With ``reach = "exact"`` the genome's extra gene u (:class:`~ikbench.encoding.SplineEncoding`)
is crossed (SBX, the same pairs) and mutated (Gaussian) with the rows.

The memetic variant (``polish`` K > 0) refines the elite by the reference optimiser every K
generations and at the end. With exact reach it also starts from the optimiser's kind of
starts: a few initial individuals are joint-space blends to both ends and the middle of each
arc of the IK set (the rest are the report's random curves), and the arcs are the niches whose
best is polished at generation 0. Without these, the population can miss a whole branch of the
IK set (measured: the back branch of the low target).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ikbench.encoding import REACHES, SplineEncoding
from ikbench.errors import InputError
from ikbench.fitness import Objective
from ikbench.operators import cga_crossover, cga_initialize, cga_mutate, gaussian_mutation, sbx_crossover
from ikbench.problem import Problem
from ikbench.solvers.base import Entry, at_least, setting
from ikbench.solvers.ga import GAParams, GenerationalGA

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

NAME = "cga"
INITS = ("gauss", "tanh")
REACH_GENE_SIGMA = 0.05  # Gaussian mutation of the exact-reach gene u (its range is [0, 1])


@dataclass(frozen=True)
class VariationParams(GAParams):
    """The CGA's variation (also NSGA-II's): the report's probabilities, initial curves, SBX of u."""

    eta: float = setting(2.0, "SBX distribution index")
    init: str = setting("gauss", "CGA initial curves: (6) modified Gaussian or (7) tanh", INITS)

    def check(self, problem: Problem) -> None:
        super().check(problem)
        if self.eta <= 0:
            raise InputError(f"eta must be > 0, got {self.eta}")


@dataclass(frozen=True)
class CGAParams(VariationParams):
    """The CGA's parameters (report defaults), exact reach and the memetic polish."""

    reach: str = setting(
        "penalty", "penalty: the report's (21); exact: the final sample on the target's IK set", REACHES
    )
    polish: int = setting(
        0, "refine the elite by the reference optimiser every K generations and at the end (0: never)"
    )

    def check(self, problem: Problem) -> None:
        super().check(problem)
        at_least("polish", self.polish, 0, " generations (0: never)")


class CGAVariation:
    """The CGA's operators on a :class:`SplineEncoding`'s genomes."""

    def __init__(self, params: VariationParams, encoding: SplineEncoding, seed_arcs: bool = False) -> None:
        self.params, self.encoding, self.seed_arcs = params, encoding, seed_arcs

    def initialize(self, rng: np.random.Generator) -> np.ndarray:
        """The initial population, smooth curves (6) or (7) within the limits."""
        p, e = self.params, self.encoding
        if e.reach_map is not None:
            u = rng.uniform(0.0, 1.0, p.population)
            finals = e.reach_map.final(u)
            samples = cga_initialize(
                rng, p.population, e.start, finals, np.zeros(e.joints, bool), e.lower, e.upper, e.n, p.init
            )
            if self.seed_arcs:
                blends, seeds = e.arc_blends(len(u))
                u[: len(seeds)] = seeds
                samples[: len(seeds)] = blends
            return e.reached(samples, u)
        free_final = ~e.fixed[-1]  # the 4-DOF arm's base ends pointing at the target
        genome = cga_initialize(rng, p.population, e.start, e.values[-1], free_final, e.lower, e.upper, e.n, p.init)
        return e.repair(genome)

    def vary(self, parents: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Crossover (8)-(10) then mutation (11)-(13), each followed by saturation (26)."""
        p, e = self.params, self.encoding
        if e.reach_map is not None:
            samples = e.repair(cga_crossover(rng, parents[:, : e.n], p.pci, p.pcc))
            u = sbx_crossover(rng, parents[:, e.n, :1], p.pci, p.pcc, p.eta)
            samples = cga_mutate(rng, e.reached(samples, u[:, 0])[:, : e.n], p.pmi, p.pmc)
            u = gaussian_mutation(rng, np.clip(u, 0.0, 1.0), p.pmi, p.pmc, REACH_GENE_SIGMA)
            return e.reached(samples, u[:, 0])
        children = e.repair(cga_crossover(rng, parents, p.pci, p.pcc))
        return e.repair(cga_mutate(rng, children, p.pmi, p.pmc))


class CGA(GenerationalGA):
    """The report's continuous GA."""

    name = NAME

    def __init__(self, params: CGAParams, problem: Problem, arm: AnyArm, objective: Objective, seed: int) -> None:
        encoding = SplineEncoding(problem, arm, params.reach)
        memetic_arcs = params.polish > 0 and encoding.exact
        super().__init__(encoding, CGAVariation(params, encoding, seed_arcs=memetic_arcs), objective, seed)


ENTRY = Entry(NAME, CGAParams, CGA, "the report's continuous GA: the samples are the genome (cubic spline)")
