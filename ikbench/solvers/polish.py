"""The memetic (Lamarckian) polish: a few SLSQP iterations of the reference optimiser on the elite.

Every ``every`` generations and at the last, the generation's best is refined (least energy at
exact reach, :func:`~ikbench.optimize.refine`) and written back into the population if its
fitness is better, so a polish never makes the elite worse. With niches (the arcs of the
exact-reach encoding), the initial population's best of each niche is polished too, so that every
region they name is searched before selection narrows the population. The trajectories it
evaluates (each exact gradient, a reverse pass through the batched model, counts as one) are the
driver's evaluations too.
"""

from __future__ import annotations

import numpy as np

from ikbench.arm import Arm
from ikbench.encoding import SplineEncoding
from ikbench.fitness import Objective, Scores
from ikbench.optimize import Transcription, refine
from ikbench.optimize.transcription import EvaluationLimit

POLISH_ITERATIONS = 100  # SLSQP iterations of one polish of the elite


class MemeticPolish:
    """The polish of a spline-encoded run (:class:`~ikbench.solvers.driver.Polish`)."""

    def __init__(self, encoding: SplineEncoding, objective: Objective, arm: Arm, every: int) -> None:
        self.encoding, self.objective, self.arm, self.every = encoding, objective, arm, every
        self.transcription = Transcription(arm, encoding.problem)

    def chosen(self, generation: int, generations: int, genomes: np.ndarray, scores: Scores) -> list[int]:
        """The individuals a generation polishes: the best every ``every`` generations and at the last; at
        generation 0 with exact reach the best of each arc of the IK set; else none."""
        best_index = self.objective.best_index
        if generation > 0 and (generation % self.every == 0 or generation == generations):
            return [best_index(scores.fitness)]
        if generation == 0 and self.encoding.exact:
            labels = self.encoding.niches(genomes)
            groups = (np.flatnonzero(labels == label) for label in np.unique(labels))
            return [int(members[best_index(scores.fitness[members])]) for members in groups]
        return []

    def apply(
        self, generation: int, generations: int, genomes: np.ndarray, scores: Scores, allowance: int | None = None
    ) -> int:
        """Polish the chosen individuals in place (genome and scores, only where the fitness improves);
        the trajectories evaluated, at most ``allowance`` if given (what the budget leaves: a refinement
        that reaches it ends there)."""
        spent = 0
        for k in self.chosen(generation, generations, genomes, scores):
            left = None if allowance is None else allowance - spent
            if left is not None and left < 3:  # its first value, one SLSQP step and the candidate's score
                break
            spent += self._polish(k, genomes, scores, left)
        return spent

    def _polish(self, k: int, genomes: np.ndarray, scores: Scores, allowance: int | None = None) -> int:
        e, objective, tr = self.encoding, self.objective, self.transcription
        before = tr.evaluations
        tr.limit = None if allowance is None else before + allowance - 1  # one left for the candidate's score
        try:
            result = refine(tr, e.samples(genomes[k])[0], max_iterations=POLISH_ITERATIONS)
        except EvaluationLimit:  # before its first step: nothing to write back
            return tr.evaluations - before
        finally:
            tr.limit = None
        candidate = e.genome_of(result.samples)
        cost = tr.evaluations - before
        one = candidate[None]
        error = objective.error_of(self.arm, e.final(one))
        energy = objective.energy_of(self.arm, *e.trajectories(one))
        fitness = objective.combine(error, energy, (scores.sigma_error, scores.sigma_energy))
        if objective.sign * fitness[0] > objective.sign * scores.fitness[k]:
            genomes[k] = candidate
            scores.fitness[k], scores.error[k], scores.energy[k] = fitness[0], error[0], energy[0]
        return cost + 1
