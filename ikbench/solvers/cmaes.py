"""CMA-ES (Hansen's ``cma`` package) over the CGA's representation: the peer GAs are measured against.

The search vector is the spline encoding's box (:meth:`~ikbench.encoding.SplineEncoding.box`):
the interior samples q_1..q_{N-2} (rad) and the end, with ``reach = "exact"`` the exact-reach
gene u in [0, 1], otherwise theta_2..theta_4 of the final sample (theta_1 ends at atan2(y, x) as
in the CGA). Every coordinate is bounded (``cma``'s boundary handling). Each iteration asks for
the whole population and scores it in one batched call; the budget is the GA's:
``population`` x (``generations`` + 1) evaluations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ikbench.arm import Arm
from ikbench.encoding import REACHES, SplineEncoding
from ikbench.fitness import Objective, Scores
from ikbench.problem import Problem
from ikbench.solvers.base import Entry, Params, Step, batch_step, setting

NAME = "cmaes"
REFUSES = {"polish": "polish refines the CGA's spline samples; algorithm 'cmaes' has none to refine"}
SIGMA0 = 0.01  # initial step (rad; u shares it). Measured: 0.3 and 0.05 spend the budget shrinking the noise


@dataclass(frozen=True)
class CMAESParams(Params):
    """CMA-ES's parameters: its population (``popsize``), iterations and the encoding's reach."""

    reach: str = setting(
        "penalty", "penalty: the report's (21); exact: the final sample on the target's IK set", REACHES
    )


class CMAES:
    """CMA-ES from the interpolated motion to the middle of the IK set (exact) or of the limits."""

    name: ClassVar[str] = NAME
    elitist: ClassVar[bool] = False  # the driver keeps the best ever

    def __init__(self, params: CMAESParams, problem: Problem, arm: Arm, objective: Objective, seed: int) -> None:
        import cma  # imported by the runs that use it

        self.encoding = SplineEncoding(problem, arm, params.reach)
        lower, upper = self.encoding.box()
        options = {
            "bounds": [lower.tolist(), upper.tolist()],
            "popsize": params.population,
            "seed": int(seed) % (2**32 - 1) + 1,  # cma takes 0 as "random": shift by one
            "verbose": -9,
            "maxiter": params.generations + 1,
        }
        self._es = cma.CMAEvolutionStrategy(np.clip(self.encoding.middle_vector(), lower, upper), SIGMA0, options)
        self.sign = objective.sign
        self._x: list = []

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        self._x = self._es.ask()
        return self.encoding.from_vectors(np.asarray(self._x))

    def tell(self, genomes: np.ndarray, scores: Scores) -> Step:
        self._es.tell(list(np.asarray(self._x)), (-self.sign * scores.fitness).tolist())  # cma minimises
        return batch_step(genomes, scores, self.sign)


ENTRY = Entry(NAME, CMAESParams, CMAES, "CMA-ES (Hansen's cma) on the CGA's samples as a box-bounded vector", REFUSES)
