"""The report's generational GA (2.3), shared by the CGA and the polynomial GA: tournament of 3,
variation, elitism.

DEAP supplies the fitness types (weight -1 for ``mse``, +1 for the maximised fitnesses), the
tournament (drawn from the run's private stream of ``random``) and the hall of fame (the elite);
the algorithm's :class:`Variation` supplies initialisation and variation as whole-population array
operations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from ikbench.encoding import Encoding
from ikbench.fitness import Objective, Scores
from ikbench.problem import Problem
from ikbench.solvers.base import DeapRandom, Params, Step, batch_step, probability, setting

TOURNAMENT = 3


@dataclass(frozen=True)
class GAParams(Params):
    """The report's GA probabilities (its defaults)."""

    pci: float = setting(0.9, "probability that a pair crosses")
    pcc: float = setting(0.9, "probability that a row (CGA) or gene (poly) of a crossing pair crosses")
    pmi: float = setting(0.5, "probability that an individual mutates")
    pmc: float = setting(0.1, "probability that a row or gene of a mutating individual mutates")

    def check(self, problem: Problem) -> None:
        super().check(problem)
        for name in ("pci", "pcc", "pmi", "pmc"):
            probability(name, getattr(self, name))


class Variation(Protocol):
    """How a GA's genomes start and change: pure functions of the population and a Generator."""

    def initialize(self, rng: np.random.Generator) -> np.ndarray: ...
    def vary(self, parents: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...


def deap_types(sign: float) -> tuple[type, type]:
    """DEAP fitness and individual classes for one optimisation sense (created once)."""
    from deap import base, creator  # on first use: checking a run's settings needs no DEAP (0.1 s)

    suffix = "Max" if sign > 0 else "Min"
    if not hasattr(creator, f"IkFitness{suffix}"):
        creator.create(f"IkFitness{suffix}", base.Fitness, weights=(sign,))
        creator.create(f"IkIndividual{suffix}", list, fitness=getattr(creator, f"IkFitness{suffix}"))
    return getattr(creator, f"IkFitness{suffix}"), getattr(creator, f"IkIndividual{suffix}")


class GenerationalGA:
    """Each generation after the first: tournament of 3, variation, the elite (best so far) replacing
    the first offspring."""

    name: ClassVar[str] = "ga"
    elitist: ClassVar[bool] = True

    def __init__(self, encoding: Encoding, variation: Variation, objective: Objective, seed: int) -> None:
        self.encoding, self.variation, self.sign = encoding, variation, objective.sign
        self._random = DeapRandom(seed)
        self._individual = deap_types(self.sign)[1]
        from deap import tools

        self._hall = tools.HallOfFame(1, similar=lambda a, b: np.array_equal(a.genome, b.genome))
        self._genomes: np.ndarray | None = None
        self._weighted = np.empty(0)

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        if self._genomes is None:
            return self.variation.initialize(rng)
        chosen = self._random.tournament_indices(self._weighted, tournsize=TOURNAMENT)  # DEAP's selTournament
        genomes = self.variation.vary(self._genomes[chosen], rng)
        genomes[0] = self._hall[0].genome
        return genomes

    def tell(self, genomes: np.ndarray, scores: Scores) -> Step:
        self._genomes = genomes
        self._weighted = self.sign * scores.fitness
        step = batch_step(genomes, scores, self.sign)
        elite = self._individual([0])
        elite.fitness.values = (step.fitness,)
        elite.genome = step.genome
        self._hall.update([elite])  # only the generation's best can enter a hall of one
        return step
