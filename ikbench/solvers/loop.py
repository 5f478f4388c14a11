"""The generational loop shared by both GAs, on DEAP.

DEAP supplies the fitness types (weight -1 for ``mse``, +1 for the maximised fitnesses),
tournament selection, the hall of fame (the elite) and the logbook; the solver supplies
initialisation and variation as whole-population array operations, and the objective
scores the whole population in one call. Python's ``random`` (DEAP's tournaments) and a
numpy Generator (the operators) are both seeded from the run's seed.

DEAP draws from the global ``random`` module. Each run keeps its own state of it and
swaps it in, under a lock, only for the selection: runs in threads side by side (a Dask
worker) or other users of ``random`` then cannot change each other's numbers.
"""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from deap import base, creator, tools

from ikbench.arm import Arm
from ikbench.fitness import Objective, Scores
from ikbench.trajectory import Trajectory

_RANDOM_LOCK = threading.Lock()


class _DeapRandom:
    """A private stream of the global ``random`` module for DEAP's operators."""

    def __init__(self, seed: int) -> None:
        self._random = random.Random(seed)

    def run(self, tool: Callable[..., list], *args: Any, **kwargs: Any) -> list:
        """Call a DEAP tool that draws from ``random`` on this stream."""
        with _RANDOM_LOCK:
            saved = random.getstate()
            random.setstate(self._random.getstate())
            try:
                return tool(*args, **kwargs)
            finally:
                self._random.setstate(random.getstate())
                random.setstate(saved)

    def tournament(self, population: list, tournsize: int = 3) -> list:
        """DEAP's tournament selection of ``len(population)`` individuals, on this stream."""
        return self.run(tools.selTournament, population, k=len(population), tournsize=tournsize)

    def tournament_indices(self, weighted: np.ndarray, tournsize: int = 3) -> np.ndarray:
        """Exactly what :meth:`tournament` selects (the same draws from the same stream), as indices.

        ``weighted`` ``(P,)`` is each individual's fitness times its DEAP weight. DEAP's
        ``selTournament`` draws each entrant by ``random.choice``, i.e. ``getrandbits(k)`` with
        k = P.bit_length(), redrawn while >= P; each such call takes one 32-bit word of the
        Mersenne Twister, its top k bits. Here the words come in bulk, the accepted ones are
        picked in numpy, and the stream is advanced by exactly the words DEAP would have used.
        The winner is the first entrant of highest weighted fitness, as ``max`` picks it.
        """
        n = len(weighted)
        bits, need = n.bit_length(), n * tournsize
        state = self._random.getstate()
        words = 2 * need
        while True:
            raw = self._random.getrandbits(32 * words).to_bytes(4 * words, "little")
            drawn = np.frombuffer(raw, dtype="<u4") >> np.uint32(32 - bits)
            accepted = np.flatnonzero(drawn < n)
            if len(accepted) >= need:
                break
            self._random.setstate(state)
            words *= 2
        used = int(accepted[need - 1]) + 1
        self._random.setstate(state)
        self._random.getrandbits(32 * used)  # advance by exactly the words DEAP would draw
        entrants = drawn[accepted[:need]].astype(np.intp).reshape(n, tournsize)
        return entrants[np.arange(n), np.argmax(weighted[entrants], axis=1)]


class Solver(Protocol):
    """What the loop needs of a GA: genomes in, sampled trajectories out."""

    name: str

    def initialize(self, rng: np.random.Generator) -> np.ndarray: ...
    def vary(self, parents: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...
    def final(self, genome: np.ndarray) -> np.ndarray: ...
    def trajectories(self, genome: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
    def samples(self, genome: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
    def representation(self, individual: np.ndarray) -> Trajectory: ...


def _deap_types(weight: float) -> tuple[type, type]:
    """DEAP fitness and individual classes for one optimisation sense (created once)."""
    suffix = "Max" if weight > 0 else "Min"
    if not hasattr(creator, f"IkFitness{suffix}"):
        creator.create(f"IkFitness{suffix}", base.Fitness, weights=(weight,))
        creator.create(f"IkIndividual{suffix}", list, fitness=getattr(creator, f"IkFitness{suffix}"))
    return getattr(creator, f"IkFitness{suffix}"), getattr(creator, f"IkIndividual{suffix}")


@dataclass
class Best:
    """The best individual of a generation, with both energies (on the run's evaluation grid)."""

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
        return dict(self.__dict__)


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


def run_ga(
    solver: Solver,
    objective: Objective,
    arm: Arm,
    generations: int,
    seed: int,
    on_generation: Callable[[Generation, Best], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    polish: Callable[[np.ndarray], tuple[np.ndarray, int]] | None = None,
    polish_every: int = 0,
    niches: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Outcome:
    """Evolve for ``generations`` generations after the initial population.

    Each generation: tournament of 3, variation, the elite (best so far) replacing
    the first offspring, one batched evaluation. ``on_generation`` sees every
    generation (0 = the initial population); ``should_stop`` is asked after each and
    ends the run early as "interrupted".

    Memetic (Lamarckian) search: every ``polish_every`` generations and at the last,
    ``polish(genome)`` refines the generation's best and returns it with the trajectories
    it evaluated; the result replaces that individual if its fitness is better (so a
    polish never makes the elite worse). With ``niches`` (labels ``(P,)`` of a genome's
    individuals), the initial population's best of each niche is polished too, so that every
    region the labels name is searched before selection narrows the population. Its
    evaluations count in ``evaluations`` and in ``polish_evaluations``.
    """
    deap_random = _DeapRandom(seed)
    rng = np.random.default_rng(seed)
    _, individual_type = _deap_types(objective.weight)
    hall = tools.HallOfFame(1, similar=lambda a, b: np.array_equal(a.genome, b.genome))
    logbook = tools.Logbook()
    logbook.header = ["gen", "evals", "best", "mean", "worst", "error", "energy"]

    t0 = time.perf_counter()
    genome = solver.initialize(rng)
    evaluations = polish_evaluations = 0
    status = "completed"
    done = 0
    best: Best | None = None
    best_genome = np.empty(0)
    weighted = np.empty(0)
    for gen in range(generations + 1):
        if gen > 0:
            chosen = deap_random.tournament_indices(weighted, tournsize=3)  # DEAP's selTournament, exactly
            genome = solver.vary(genome[chosen], rng)
            genome[0] = hall[0].genome
        scores = objective.evaluate(arm, solver.final(genome), *solver.trajectories(genome))
        evaluations += len(genome)
        if polish is not None and polish_every > 0:
            for k in _to_polish(gen, generations, polish_every, genome, scores, objective, niches):
                cost = _polish_into(genome, scores, k, polish, solver, objective, arm)
                polish_evaluations += cost
                evaluations += cost
        weighted = objective.weight * scores.fitness
        k = int(np.argmax(weighted))  # the first of the best, as DEAP's HallOfFame.update meets it
        elite = individual_type([k])
        elite.fitness.values = (float(scores.fitness[k]),)
        elite.genome = genome[k].copy()
        hall.update([elite])  # only the generation's best can enter a hall of one
        if best is None or best.fitness != float(scores.fitness[k]) or not np.array_equal(best_genome, genome[k]):
            # a new best (the elite kept its place: the same record, no need to build it again)
            best = best_of(solver, objective, arm, genome[k], scores.fitness[k], scores.error[k], scores.energy[k])
            best_genome = genome[k].copy()
        done = gen
        record = generation_record(gen, evaluations, best, scores.fitness, objective, t0, scores)
        if report(record, best, logbook, on_generation, should_stop) and gen < generations:
            status = "interrupted"
            break
    assert best is not None
    return Outcome(status, best, done, evaluations, time.perf_counter() - t0, logbook, polish_evaluations)


def _to_polish(
    gen: int,
    generations: int,
    every: int,
    genome: np.ndarray,
    scores: Scores,
    objective: Objective,
    niches: Callable[[np.ndarray], np.ndarray] | None,
) -> list[int]:
    """The individuals a generation polishes: the best every ``every`` generations and at the
    last; at generation 0 the best of each niche (if ``niches`` labels them); else none."""
    if gen > 0 and (gen % every == 0 or gen == generations):
        return [objective.best_index(scores.fitness)]
    if gen == 0 and niches is not None:
        labels = niches(genome)
        groups = (np.flatnonzero(labels == label) for label in np.unique(labels))
        return [int(members[objective.best_index(scores.fitness[members])]) for members in groups]
    return []


def _polish_into(
    genome: np.ndarray,
    scores: Scores,
    k: int,
    polish: Callable[[np.ndarray], tuple[np.ndarray, int]],
    solver: Solver,
    objective: Objective,
    arm: Arm,
) -> int:
    """Polish individual ``k``; the result replaces it (genome and scores, in place) only if its
    fitness is better. Returns the trajectories evaluated (the polish's and the re-scoring)."""
    candidate, cost = polish(genome[k])
    one = candidate[None]
    error = objective.error_of(arm, solver.final(one))
    energy = objective.energy_of(arm, *solver.trajectories(one))
    fitness = objective.combine(error, energy, (scores.sigma_error, scores.sigma_energy))
    if (fitness[0] > scores.fitness[k]) if objective.maximise else (fitness[0] < scores.fitness[k]):
        genome[k] = candidate
        scores.fitness[k], scores.error[k], scores.energy[k] = fitness[0], error[0], energy[0]
    return cost + 1


def generation_record(
    index: int,
    evaluations: int,
    best: Best,
    fitness: np.ndarray,
    objective: Objective,
    started: float,
    scores: Scores | None = None,
) -> Generation:
    """A generation's figures: its best, the population's mean and worst ``fitness``, the sigmas used."""
    return Generation(
        index=index,
        evaluations=evaluations,
        best_fitness=best.fitness,
        mean_fitness=float(fitness.mean()),
        worst_fitness=float(fitness.min() if objective.maximise else fitness.max()),
        best_error=best.error,
        best_energy=best.energy,
        best_simple_energy=best.simple_energy,
        best_torque_rms=best.torque_rms,
        elapsed_s=time.perf_counter() - started,
        sigma_error=scores.sigma_error if scores is not None else objective.sigma_error,
        sigma_energy=scores.sigma_energy if scores is not None else objective.sigma_energy,
    )


def report(
    record: Generation,
    best: Best,
    logbook: tools.Logbook,
    on_generation: Callable[[Generation, Best], None] | None,
    should_stop: Callable[[], bool] | None,
) -> bool:
    """Log a generation (DEAP's logbook, the callback); True when the run should stop after it."""
    logbook.record(
        gen=record.index,
        evals=record.evaluations,
        best=record.best_fitness,
        mean=record.mean_fitness,
        worst=record.worst_fitness,
        error=record.best_error,
        energy=record.best_energy,
    )
    if on_generation is not None:
        on_generation(record, best)
    return should_stop is not None and should_stop()


def best_of(
    solver: Solver, objective: Objective, arm: Arm, genome: np.ndarray, fitness: float, error: float, energy: float
) -> Best:
    """The :class:`Best` record of one genome and its scores."""
    simple, rms = objective.energies(arm, *solver.trajectories(genome[None]))
    q, qd, qdd = solver.samples(genome)
    return Best(
        trajectory=solver.representation(genome),
        q=q.copy(),
        qd=qd.copy(),
        qdd=qdd.copy(),
        fitness=float(fitness),
        error=float(error),
        energy=float(energy),
        simple_energy=float(simple[0]),
        torque_rms=float(rms[0]),
    )
