"""NSGA-II over the CGA's representation and operators: the error-energy trade-off as a front.

Two objectives, both minimised: the error e (m^2) and the run's energy. DEAP supplies
the multi-objective fitness, ``selTournamentDCD`` for the parents and ``selNSGA2`` for the
(mu + lambda) survivors; the CGA supplies initialisation and variation. Each generation's
first front is reported with its hypervolume against a reference point fixed from the
initial population, which never decreases (the survivors are elitist). The run's best
trajectory is the front member of least energy among those that reach the target
(:data:`~ikbench.problem.REACHED_M`; the one nearest the target if none does).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from deap import base, creator, tools

from ikbench.arm import Arm
from ikbench.encoding import SplineEncoding
from ikbench.errors import InputError
from ikbench.fitness import Objective, Scores
from ikbench.problem import REACHED_M, Problem
from ikbench.solvers.base import DeapRandom, Entry, Step
from ikbench.solvers.cga import CGAVariation, VariationParams

NAME = "nsga2"
REFUSES = {
    "reach": "nsga2 trades the error against the energy: reach exact would make every error 0; use penalty",
    "polish": "polish refines the CGA's spline samples; algorithm 'nsga2' has none to refine",
}
REFERENCE_MARGIN = 1.1  # the hypervolume's reference point: the initial population's worst, times this


@dataclass
class FrontRecord:
    """One generation's first front (``ikbench.Front`` in the run log)."""

    index: int
    errors: np.ndarray  # (K,) m^2
    energies: np.ndarray  # (K,)
    hypervolume: float
    reference_point: tuple[float, float]  # (error m^2, energy)

    def to_dict(self) -> dict:
        order = np.argsort(self.errors)
        return {
            "index": self.index,
            "hypervolume": self.hypervolume,
            "reference_point": {"error": self.reference_point[0], "energy": self.reference_point[1]},
            "members": [{"error": float(self.errors[i]), "energy": float(self.energies[i])} for i in order],
        }


def hypervolume_2d(points: np.ndarray, reference: tuple[float, float]) -> float:
    """The area dominated by ``points`` ``(K, 2)`` (both minimised) and bounded by ``reference``."""
    inside = points[(points[:, 0] < reference[0]) & (points[:, 1] < reference[1])]
    if len(inside) == 0:
        return 0.0
    inside = inside[np.lexsort((inside[:, 1], inside[:, 0]))]
    area, ceiling = 0.0, reference[1]
    for e, f in inside:
        if f < ceiling:
            area += (reference[0] - e) * (ceiling - f)
            ceiling = f
    return float(area)


def _types() -> type:
    if not hasattr(creator, "IkFitnessFront"):
        creator.create("IkFitnessFront", base.Fitness, weights=(-1.0, -1.0))
        creator.create("IkIndividualFront", list, fitness=creator.IkFitnessFront)
    return creator.IkIndividualFront


@dataclass(frozen=True)
class NSGA2Params(VariationParams):
    """NSGA-II's parameters: the CGA's variation; the population a multiple of 4."""

    def check(self, problem: Problem) -> None:
        super().check(problem)
        if self.population % 4:
            raise InputError(
                f"nsga2 needs a population that is a multiple of 4 (DEAP's selTournamentDCD), got {self.population}"
            )


class NSGA2:
    """NSGA-II (mu + lambda, mu = lambda = the population) on the CGA's genomes."""

    name: ClassVar[str] = NAME
    elitist: ClassVar[bool] = True  # the pick is a member of the survivors' first front

    def __init__(self, params: NSGA2Params, problem: Problem, arm: Arm, objective: Objective, seed: int) -> None:
        self.encoding = SplineEncoding(problem, arm)
        self.variation = CGAVariation(params, self.encoding)
        self.objective = objective
        self._random = DeapRandom(seed)
        self._individual = _types()
        self._population: list = []
        self._reference = (0.0, 0.0)
        self._index = 0

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        if not self._population:
            return self.variation.initialize(rng)
        parents = self._random.run(tools.selTournamentDCD, self._population, len(self._population))
        return self.variation.vary(np.stack([p.genome for p in parents]), rng)

    def tell(self, genomes: np.ndarray, scores: Scores) -> Step:
        scored = []
        for i, (e, f) in enumerate(zip(scores.error.tolist(), scores.energy.tolist(), strict=True)):
            ind = self._individual([i])
            ind.fitness.values = (e, f)
            ind.genome = genomes[i]
            scored.append(ind)
        if not self._population:
            self._reference = (
                float(scores.error.max()) * REFERENCE_MARGIN,
                float(scores.energy.max()) * REFERENCE_MARGIN,
            )
            self._population = tools.selNSGA2(scored, len(scored))
        else:
            self._population = tools.selNSGA2(self._population + scored, len(self._population))
        front = tools.sortNondominated(self._population, len(self._population), first_front_only=True)[0]
        points = np.array([ind.fitness.values for ind in front])
        near = points[:, 0] <= REACHED_M**2
        pick = int(np.argmin(np.where(near, points[:, 1], np.inf))) if near.any() else int(np.argmin(points[:, 0]))
        chosen = front[pick]
        e, f = chosen.fitness.values
        values = np.array([ind.fitness.values for ind in self._population])
        record = FrontRecord(
            self._index, points[:, 0], points[:, 1], hypervolume_2d(points, self._reference), self._reference
        )
        self._index += 1
        return Step(
            genome=chosen.genome,
            fitness=float(self.objective.combine(np.array([e]), np.array([f]))[0]),
            error=e,
            energy=f,
            population_fitness=self.objective.combine(values[:, 0], values[:, 1]),
            sigma_error=self.objective.sigma_error,
            sigma_energy=self.objective.sigma_energy,
            front=record,
        )


ENTRY = Entry(NAME, NSGA2Params, NSGA2, "NSGA-II (DEAP) on the CGA's genomes: the error-energy front", REFUSES)
