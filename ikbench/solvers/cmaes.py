"""CMA-ES (Hansen's ``cma`` package) over the CGA's representation: the peer GAs are measured against.

The search vector is the spline encoding's box (:meth:`~ikbench.encoding.SplineEncoding.box`):
the interior samples q_1..q_{N-2} (rad) and the end, with ``reach = "exact"`` (the default) the
exact-reach gene u in [0, 1], otherwise theta_2..theta_4 of the final sample (theta_1 ends at
atan2(y, x) as in the CGA). Every coordinate is bounded (``cma``'s boundary handling). Each
iteration asks for the whole population and scores it in one batched call.

Defaults are the authors': the population is cma's own, 4 + floor(3 ln d) (17 for the default 73
dimensions), with IPOP restarts (the population doubled at each restart, from the same start)
until the report's budget of 15,300 evaluations is spent (``generations = 0``). A population or a
number of generations given runs that many, without restarts past the budget they set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ikbench.encoding import REACHES, SplineEncoding
from ikbench.evaluation import REPORT_BUDGET
from ikbench.fitness import Objective, Scores
from ikbench.problem import Problem
from ikbench.solvers.base import MAX_GENERATIONS, Entry, Params, Step, batch_step, setting

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

NAME = "cmaes"
REFUSES = {"polish": "polish refines the CGA's spline samples; algorithm 'cmaes' has none to refine"}
# Initial step (rad; u shares it). Measured on the default physical instance (ikbench.suite, cma's default
# population, IPOP): 0.01 ends at 1.58 x E*, 0.03 at 1.64, 0.1 at 2.13, 0.6 (a fifth of the box) at 6.4.
SIGMA0 = 0.01


@dataclass(frozen=True)
class CMAESParams(Params):
    """CMA-ES's parameters: its population (0: cma's default), iterations (0: the report's budget with IPOP
    restarts) and the encoding's reach."""

    population: int = setting(0, "individuals per iteration (0: cma's default 4 + floor(3 ln d), IPOP-doubled)")
    generations: int = setting(0, "iterations after the first (0: until the report's 15,300 evaluations)")
    reach: str = setting("exact", "penalty: the report's (21); exact: the final sample on the target's IK set", REACHES)

    def check(self, problem: Problem) -> None:
        if self.population:
            super().check(problem)
        elif self.generations:
            Params(population=2, generations=self.generations).check(problem)

    def budget(self) -> int | None:
        if not self.generations:
            return REPORT_BUDGET
        if not self.population:  # the iterations end the run, however many IPOP restarts spend
            return None
        return self.population * (self.generations + 1)

    def run_generations(self) -> int:
        return self.generations or MAX_GENERATIONS


def default_population(dimension: int) -> int:
    """cma's default population 4 + floor(3 ln d)."""
    return 4 + int(3 * math.log(dimension))


class CMAES:
    """CMA-ES from the interpolated motion to the middle of the IK set (exact) or of the limits, with IPOP
    restarts when it stops before the budget."""

    name: ClassVar[str] = NAME
    elitist: ClassVar[bool] = False  # the driver keeps the best ever

    def __init__(self, params: CMAESParams, problem: Problem, arm: AnyArm, objective: Objective, seed: int) -> None:
        self.encoding = SplineEncoding(problem, arm, params.reach)
        lower, upper = self.encoding.box()
        self._x0 = np.clip(self.encoding.middle_vector(), lower, upper)
        self._options = {"bounds": [lower.tolist(), upper.tolist()], "verbose": -9}
        if params.generations:
            self._options["maxiter"] = params.generations + 1
        self._seed = int(seed) % (2**32 - 2) + 1  # cma takes 0 as "random": shift by one
        self._popsize = params.population or default_population(len(lower))
        self.restarts = 0
        self._start()
        self.sign = objective.sign
        self._x: list = []

    def _start(self) -> None:
        import cma  # imported by the runs that use it

        options = {**self._options, "popsize": self._popsize, "seed": self._seed + self.restarts}
        self._es = cma.CMAEvolutionStrategy(self._x0, SIGMA0, options)

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        self._x = self._es.ask()
        return self.encoding.from_vectors(np.asarray(self._x))

    def tell(self, genomes: np.ndarray, scores: Scores) -> Step:
        self._es.tell(list(np.asarray(self._x)), (-self.sign * scores.fitness).tolist())  # cma minimises
        if self._es.stop() and "maxiter" not in self._es.stop():  # IPOP: a restart with twice the population
            self.restarts += 1
            self._popsize *= 2
            self._start()
        return batch_step(genomes, scores, self.sign)


ENTRY = Entry(NAME, CMAESParams, CMAES, "CMA-ES (Hansen's cma) on the CGA's samples as a box-bounded vector", REFUSES)
