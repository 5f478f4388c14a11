"""NSGA-II over the CGA's representation and operators: the error-energy trade-off as a front.

Two objectives, both minimised: the error e (m^2) and the run's energy. DEAP supplies
the multi-objective fitness, ``selTournamentDCD`` for the parents and ``selNSGA2`` for the
(mu + lambda) survivors; the CGA supplies initialisation and variation. Each generation's
first front is reported with its hypervolume against a reference point fixed from the
initial population, which never decreases (the survivors are elitist). The run's best
trajectory is the front member of least energy among those within 1 mm of the target
(the one nearest the target if none is).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from deap import base, creator, tools

from ikbench.arm import Arm
from ikbench.fitness import NEAR_TARGET_M, Objective
from ikbench.solvers.cga import CGA
from ikbench.solvers.loop import Best, Generation, Outcome, _DeapRandom, best_of, generation_record, report

NEAR_M2 = NEAR_TARGET_M**2  # m^2: a front member this close to the target counts as reaching it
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


def run_nsga2(
    solver: CGA,
    objective: Objective,
    arm: Arm,
    generations: int,
    seed: int,
    on_generation: Callable[[Generation, Best], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    on_front: Callable[[FrontRecord], None] | None = None,
) -> Outcome:
    """NSGA-II for ``generations`` generations after the initial population (size a multiple of 4)."""
    deap_random = _DeapRandom(seed)
    rng = np.random.default_rng(seed)
    individual = _types()
    logbook = tools.Logbook()
    t0 = time.perf_counter()

    def scored(genome: np.ndarray) -> tuple[list, np.ndarray, np.ndarray]:
        error = objective.error_of(arm, solver.final(genome))
        energy = objective.energy_of(arm, *solver.trajectories(genome))
        inds = []
        for i, (e, f) in enumerate(zip(error.tolist(), energy.tolist(), strict=True)):
            ind = individual([i])
            ind.fitness.values = (e, f)
            ind.genome = genome[i]
            inds.append(ind)
        return inds, error, energy

    population, error, energy = scored(solver.initialize(rng))
    reference = (float(error.max()) * REFERENCE_MARGIN, float(energy.max()) * REFERENCE_MARGIN)
    population = tools.selNSGA2(population, len(population))
    evaluations, status, done = len(population), "completed", 0
    best: Best | None = None
    for gen in range(generations + 1):
        if gen > 0:
            parents = deap_random.run(tools.selTournamentDCD, population, len(population))
            children, _, _ = scored(solver.vary(np.stack([p.genome for p in parents]), rng))
            evaluations += len(children)
            population = tools.selNSGA2(population + children, len(population))
        front = tools.sortNondominated(population, len(population), first_front_only=True)[0]
        points = np.array([ind.fitness.values for ind in front])
        near = points[:, 0] <= NEAR_M2
        pick = int(np.argmin(np.where(near, points[:, 1], np.inf))) if near.any() else int(np.argmin(points[:, 0]))
        chosen = front[pick]
        e, f = chosen.fitness.values
        fitness = float(objective.combine(np.array([e]), np.array([f]))[0])
        best = best_of(solver, objective, arm, chosen.genome, fitness, e, f)
        values = np.array([ind.fitness.values for ind in population])
        combined = objective.combine(values[:, 0], values[:, 1])
        done = gen
        if on_front is not None:
            on_front(FrontRecord(gen, points[:, 0], points[:, 1], hypervolume_2d(points, reference), reference))
        record = generation_record(gen, evaluations, best, combined, objective, t0)
        if report(record, best, logbook, on_generation, should_stop) and gen < generations:
            status = "interrupted"
            break
    assert best is not None
    return Outcome(status, best, done, evaluations, time.perf_counter() - t0, logbook)
