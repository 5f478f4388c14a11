"""Random search: every generation a fresh batch drawn uniformly in the spline encoding's box.

The floor of every benchmark: an algorithm that does not beat it has learned nothing. With
exact reach (its default) every candidate reaches the target, so it is graded on its energy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ikbench.encoding import REACHES, SplineEncoding
from ikbench.fitness import Objective, Scores
from ikbench.problem import Problem
from ikbench.solvers.base import Entry, Params, Step, batch_step, setting

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

NAME = "random"


@dataclass(frozen=True)
class RandomParams(Params):
    """Random search's parameters: the batch size, the batches, the encoding's reach."""

    reach: str = setting("exact", "penalty: the report's (21); exact: the final sample on the target's IK set", REACHES)


class RandomSearch:
    """Uniform samples of the box, ``population`` per generation."""

    name: ClassVar[str] = NAME
    elitist: ClassVar[bool] = False  # the driver keeps the best ever

    def __init__(self, params: RandomParams, problem: Problem, arm: AnyArm, objective: Objective, seed: int) -> None:
        self.encoding = SplineEncoding(problem, arm, params.reach)
        self.lower, self.upper = self.encoding.box()
        self.population, self.sign = params.population, objective.sign

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        return self.encoding.from_vectors(rng.uniform(self.lower, self.upper, (self.population, len(self.lower))))

    def tell(self, genomes: np.ndarray, scores: Scores) -> Step:
        return batch_step(genomes, scores, self.sign)


ENTRY = Entry(NAME, RandomParams, RandomSearch, "random search in the CGA's box: the floor of every benchmark")
