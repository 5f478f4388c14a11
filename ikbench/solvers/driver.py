"""The one driver of every algorithm: ask, score in one batched call, polish, tell, record, stop.

It owns what all algorithms share: the best so far (:class:`Best`), the generation records
(:class:`Generation`, and DEAP's ``Logbook``), the optional memetic polish between scoring and
telling, and the rules that stop a run. What is evaluated, the one counter of evaluations with its
budget, and the observers that watch the run (the MCAP log, a progress bar, a suite's anytime
record) are the :class:`~ikbench.evaluation.EvaluatedProblem`'s.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from deap import tools

from ikbench.encoding import Encoding
from ikbench.errors import InputError
from ikbench.evaluation import EvaluatedProblem
from ikbench.fitness import Objective, Scores
from ikbench.problem import distance_mm
from ikbench.solvers.base import Algorithm, Step
from ikbench.trajectory import Trajectory


@dataclass
class Best:
    """The best individual so far, with both energies (on the run's evaluation grid)."""

    trajectory: Trajectory
    q: np.ndarray  # (N, 4) rad at the sample times
    qd: np.ndarray
    qdd: np.ndarray
    fitness: float
    error: float  # m^2
    energy: float  # the optimised energy
    simple_energy: float
    torque_rms: float  # N m


@dataclass
class Generation:
    """One generation's figures (``ikbench.Generation`` in the run log)."""

    index: int
    evaluations: int
    best_fitness: float
    mean_fitness: float
    worst_fitness: float
    best_error: float
    best_energy: float
    best_simple_energy: float
    best_torque_rms: float
    elapsed_s: float
    sigma_error: float  # sigma_1 of (24) used this generation
    sigma_energy: float  # sigma_2 of (24) used this generation

    def to_dict(self) -> dict:
        """The log's record: the fields, and the best's distance to the target in mm (what a plot shows)."""
        return {**self.__dict__, "best_distance_mm": distance_mm(self.best_error)}

    @classmethod
    def of_best(
        cls,
        index: int,
        evaluations: int,
        best: Best,
        mean_fitness: float,
        worst_fitness: float,
        elapsed_s: float,
        sigmas: tuple[float, float],
    ) -> Generation:
        """The record of a generation whose best so far is ``best`` (sigmas: sigma_1, sigma_2 of (24))."""
        return cls(
            index=index,
            evaluations=evaluations,
            best_fitness=best.fitness,
            mean_fitness=mean_fitness,
            worst_fitness=worst_fitness,
            best_error=best.error,
            best_energy=best.energy,
            best_simple_energy=best.simple_energy,
            best_torque_rms=best.torque_rms,
            elapsed_s=elapsed_s,
            sigma_error=sigmas[0],
            sigma_energy=sigmas[1],
        )


@dataclass
class Outcome:
    """What a finished (or interrupted) run returns."""

    status: str  # "completed" | "interrupted"
    best: Best
    generations: int  # generations of variation completed
    evaluations: int
    elapsed_s: float
    logbook: tools.Logbook = field(repr=False)
    polish_evaluations: int = 0  # trajectories the memetic polish evaluated (in evaluations too)
    stop: str = "generations"  # why it ended: one of ikbench.evaluation.STOP_REASONS


class Polish(Protocol):
    """A memetic refinement hook: improves some of a scored batch in place, between scoring and telling."""

    def apply(self, generation: int, generations: int, genomes: np.ndarray, scores: Scores) -> int:
        """Polish the chosen individuals of ``genomes`` (and their ``scores``) in place, each evaluation
        claimed from the run's counter (within what its budget leaves); the trajectories it evaluated."""
        ...


def best_of(encoding: Encoding, problem: EvaluatedProblem, step: Step) -> Best:
    """The :class:`Best` record of an algorithm's pick (its figures, not an evaluation: it was scored)."""
    grid = encoding.trajectories(step.genome[None])
    simple, rms = problem.objective.energies(problem.arm, *grid, np.array([step.energy]))
    q, qd, qdd = encoding.samples(step.genome)
    return Best(
        trajectory=encoding.representation(step.genome),
        q=q.copy(),
        qd=qd.copy(),
        qdd=qdd.copy(),
        fitness=step.fitness,
        error=step.error,
        energy=step.energy,
        simple_energy=float(simple[0]),
        torque_rms=float(rms[0]),
    )


def _record(index: int, evaluations: int, best: Best, step: Step, objective: Objective, started: float) -> Generation:
    fitness = step.population_fitness
    worst = float(fitness.min() if objective.maximise else fitness.max())
    elapsed = time.perf_counter() - started
    return Generation.of_best(
        index, evaluations, best, float(fitness.mean()), worst, elapsed, (step.sigma_error, step.sigma_energy)
    )


def _replaces(step: Step, best: Best | None, genome: np.ndarray, objective: Objective, elitist: bool) -> bool:
    """Whether the step's pick becomes the best so far (rebuilt only when it is another individual)."""
    if best is None:
        return True
    if elitist:
        return best.fitness != step.fitness or not np.array_equal(genome, step.genome)
    return objective.sign * step.fitness > objective.sign * best.fitness


def drive(
    algorithm: Algorithm,
    problem: EvaluatedProblem,
    generations: int,
    seed: int,
    polish: Polish | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> Outcome:
    """Run ``algorithm`` on ``problem`` for at most ``generations`` generations after the initial batch.

    Each generation: ``ask`` with the run's Generator (seeded by ``seed``), one batched evaluation
    of the genomes (claimed from the problem's counter), the ``polish`` if given, ``tell``, the best
    so far and the record (every observer of the problem sees it). The run stops, and says why
    (:data:`~ikbench.evaluation.STOP_REASONS`): ``budget`` once the counter's budget is spent or when
    the next generation, costing as much as the dearest one so far (a polish included), would spend
    past it; ``generations``; ``interrupted`` when ``should_stop()`` is true after a generation; or
    the reason an observer gave (:meth:`~ikbench.evaluation.EvaluatedProblem.request_stop`).
    """
    rng = np.random.default_rng(seed)
    encoding, objective, counter = algorithm.encoding, problem.objective, problem.evaluations
    budget = counter.budget
    logbook = tools.Logbook()
    logbook.header = ["gen", "evals", "best", "mean", "worst", "error", "energy"]
    t0 = time.perf_counter()
    polished = done = 0
    reason = "generations"
    best: Best | None = None
    best_genome = np.empty(0)
    dearest = 0  # the most evaluations a generation has cost
    for observer in problem.observers:
        observer.start(problem)
    for gen in range(generations + 1):
        spent = counter.spent
        if budget is not None and gen and spent + dearest > budget:
            reason = "budget"
            break
        genomes = algorithm.ask(rng)
        if not gen and counter.remaining is not None and len(genomes) > counter.remaining:
            raise InputError(
                f"a budget of {counter.remaining} evaluations is less than one generation "
                f"({len(genomes)} evaluations); give a larger budget"
            )
        scores = problem.evaluate(genomes)
        if polish is not None:
            polished += polish.apply(gen, generations, genomes, scores)
        dearest = max(dearest, counter.spent - spent)
        step = algorithm.tell(genomes, scores)
        if _replaces(step, best, best_genome, objective, algorithm.elitist):
            best = best_of(encoding, problem, step)
            best_genome = step.genome
        assert best is not None
        done = gen
        record = _record(gen, counter.spent, best, step, objective, t0)
        logbook.record(
            gen=record.index,
            evals=record.evaluations,
            best=record.best_fitness,
            mean=record.mean_fitness,
            worst=record.worst_fitness,
            error=record.best_error,
            energy=record.best_energy,
        )
        for observer in problem.observers:
            if step.front is not None:
                observer.front(step.front)
            observer.generation(record, best)
        if gen == generations:
            break
        if budget is not None and counter.spent >= budget:
            reason = "budget"
            break
        if problem.stop_request is not None:
            reason = problem.stop_request
            break
        if should_stop is not None and should_stop():
            reason = "interrupted"
            break
    assert best is not None
    status = "interrupted" if reason == "interrupted" else "completed"
    return Outcome(status, best, done, counter.spent, time.perf_counter() - t0, logbook, polished, reason)
