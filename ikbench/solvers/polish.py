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

from ikbench.encoding import SplineEncoding
from ikbench.evaluation import BudgetExhausted, EvaluatedProblem
from ikbench.fitness import Scores
from ikbench.optimize import Transcription, refine

POLISH_ITERATIONS = 100  # SLSQP iterations of one polish of the elite


class MemeticPolish:
    """The polish of a spline-encoded run (:class:`~ikbench.solvers.driver.Polish`)."""

    def __init__(self, encoding: SplineEncoding, problem: EvaluatedProblem, every: int) -> None:
        self.encoding, self.problem, self.objective, self.every = encoding, problem, problem.objective, every
        # its SLSQP steps are the run's evaluations: claimed from the run's counter
        self.transcription = Transcription(problem.arm, encoding.problem, problem.evaluations)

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

    def apply(self, generation: int, generations: int, genomes: np.ndarray, scores: Scores) -> int:
        """Polish the chosen individuals in place (genome and scores, only where the fitness improves);
        the trajectories evaluated, within what the run's budget leaves (a refinement that reaches it
        ends there)."""
        spent = 0
        counter = self.problem.evaluations
        for k in self.chosen(generation, generations, genomes, scores):
            left = counter.remaining
            if left is not None and left < 3:  # its first value, one SLSQP step and the candidate's score
                break
            spent += self._polish(k, genomes, scores, left)
        return spent

    def _polish(self, k: int, genomes: np.ndarray, scores: Scores, allowance: int | None = None) -> int:
        e, objective, counter = self.encoding, self.objective, self.problem.evaluations
        before = counter.spent
        try:
            with counter.capped(None if allowance is None else allowance - 1):  # one left for the candidate
                result = refine(self.transcription, e.samples(genomes[k])[0], max_iterations=POLISH_ITERATIONS)
        except BudgetExhausted:  # before its first step: nothing to write back
            return counter.spent - before
        candidate = e.genome_of(result.samples)
        one = self.problem.evaluate(candidate[None])  # counted, and seen by the problem's observers
        fitness = objective.combine(one.error, one.energy, (scores.sigma_error, scores.sigma_energy))
        if objective.sign * fitness[0] > objective.sign * scores.fitness[k]:
            genomes[k] = candidate
            scores.fitness[k], scores.error[k], scores.energy[k] = fitness[0], one.error[0], one.energy[0]
        return counter.spent - before
