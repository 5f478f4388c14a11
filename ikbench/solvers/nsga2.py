"""NSGA-II over the CGA's representation and operators: the error-energy trade-off as a front.

Two objectives, both minimised: the error e (m^2) and the run's energy. The selection is DEAP's,
to the individual and its order: ``selTournamentDCD`` for the parents
(:meth:`~ikbench.solvers.base.DeapRandom.tournament_dcd_indices`, on the run's stream of ``random``)
and ``selNSGA2`` for the (mu + lambda) survivors (:func:`select_nsga2`), both in numpy over the whole
population: with two objectives a non-dominated sort needs no pairwise loop in Python, and the
population needs no DEAP fitness object per individual. The CGA supplies initialisation and
variation. Each generation's
first front is reported with its hypervolume against a reference point fixed from the
initial population, which never decreases (the survivors are elitist). The run's best
trajectory is the front member of least energy among those that reach the target
(:data:`~ikbench.problem.REACHED_M`; the one nearest the target if none does).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ikbench.encoding import SplineEncoding
from ikbench.errors import InputError
from ikbench.fitness import Objective, Scores
from ikbench.problem import REACHED_M, Problem
from ikbench.solvers.base import DeapRandom, Entry, Step
from ikbench.solvers.cga import CGAVariation, VariationParams

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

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


def _groups(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Individuals ``(n, 2)`` grouped by equal fitness, as DEAP's ``sortNondominated`` groups them: the
    distinct fitnesses ``(u, 2)`` in the order of their first individual, and each individual's group."""
    _, first, group = np.unique(values + 0.0, axis=0, return_index=True, return_inverse=True)  # + 0.0: -0 is 0
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return values[first[order]], rank[group.ravel()]


def sort_nondominated(values: np.ndarray, k: int, first_front_only: bool = False) -> list[np.ndarray]:
    """DEAP's ``sortNondominated`` of individuals with objective values ``(n, 2)`` (both minimised): the
    fronts as index arrays, each in DEAP's order, until ``k`` individuals are sorted.

    DEAP ranks distinct fitnesses (in the order of their first individual) and lists each one's
    individuals together. Its first front is the non-dominated fitnesses in that order; each next
    front is built as it visits the current front's members in order and, for each, the fitnesses
    it dominates in order, adding one when its last dominator is visited: so in order of (the
    position of its last dominator in the current front, its own rank).
    """
    if k == 0 or len(values) == 0:
        return []
    fits, group = _groups(values)
    by_group = np.argsort(group, kind="stable")
    sizes = np.bincount(group, minlength=len(fits))
    starts = np.concatenate([[0], np.cumsum(sizes)])
    e, f = fits[:, 0], fits[:, 1]
    # [p, d]: p dominates d (the fitnesses are distinct, so "no worse in both" and not itself)
    dominates = (e[:, None] <= e[None, :]) & (f[:, None] <= f[None, :])
    np.fill_diagonal(dominates, False)
    remaining = dominates.sum(0)  # dominators of each fitness not yet in a front
    current = np.flatnonzero(remaining == 0)
    fronts = [current]
    done, wanted = int(sizes[current].sum()), min(len(values), k)
    while not first_front_only and done < wanted:
        by_current = dominates[current]  # (|current|, u)
        remaining = remaining - by_current.sum(0)
        fresh = np.flatnonzero((remaining == 0) & by_current.any(0))
        # the position in the current front of each fresh fitness's last dominator there
        last = len(current) - 1 - np.argmax(by_current[::-1][:, fresh], axis=0)
        current = fresh[np.lexsort((fresh, last))]
        fronts.append(current)
        done += int(sizes[current].sum())
    return [np.concatenate([by_group[starts[g] : starts[g + 1]] for g in front]) for front in fronts]


def crowding_distances(values: np.ndarray) -> np.ndarray:
    """DEAP's ``assignCrowdingDist`` of one front's values ``(n, 2)``, to the bit: per objective, in turn, a
    stable sort (the second from the first's order), the ends infinite, the inner points' neighbour gap
    over twice the objective's range added."""
    n, objectives = values.shape
    distances = np.zeros(n)
    order = np.arange(n)
    for i in range(objectives):
        order = order[np.argsort(values[order, i], kind="stable")]
        distances[order[0]] = distances[order[-1]] = np.inf
        low, high = values[order[0], i], values[order[-1], i]
        if high == low:
            continue
        norm = objectives * float(high - low)
        distances[order[1:-1]] += (values[order[2:], i] - values[order[:-2], i]) / norm
    return distances


def select_nsga2(values: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """DEAP's ``selNSGA2`` of ``k`` of the individuals with objective values ``(n, 2)``: the chosen
    indices, in DEAP's order, and each one's crowding distance as DEAP sets it (within its front);
    and the first front of the chosen (positions among them, in DEAP's order)."""
    fronts = sort_nondominated(values, k)
    chosen: list[np.ndarray] = []
    distances: list[np.ndarray] = []
    for j, front in enumerate(fronts):
        crowding = crowding_distances(values[front])
        if j == len(fronts) - 1:  # DEAP sorts the last front by crowding (sorted(..., reverse=True): stable)
            order = np.argsort(-crowding, kind="stable")[: k - sum(len(c) for c in chosen)]
            front, crowding = front[order], crowding[order]
        chosen.append(front)
        distances.append(crowding)
    survivors = np.concatenate(chosen)
    if len(fronts) > 1:
        # the whole first front survived, first and in its order, and dominates every other survivor
        first = np.arange(len(fronts[0]))
    else:  # the first front cut to its k most crowded-out: its members are no longer in DEAP's order
        first = sort_nondominated(values[survivors], k, first_front_only=True)[0]
    return survivors, np.concatenate(distances), first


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

    def __init__(self, params: NSGA2Params, problem: Problem, arm: AnyArm, objective: Objective, seed: int) -> None:
        self.encoding = SplineEncoding(problem, arm)
        self.variation = CGAVariation(params, self.encoding)
        self.objective = objective
        self._random = DeapRandom(seed)
        # the survivors: genomes, objective values (error, energy) and crowding distances, in DEAP's order
        self._genomes = np.empty((0, self.encoding.n, self.encoding.joints))
        self._values = np.empty((0, 2))
        self._crowding = np.empty(0)
        self._reference = (0.0, 0.0)
        self._index = 0

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        if not len(self._values):
            return self.variation.initialize(rng)
        # DEAP's selTournamentDCD (weights -1, -1), on the run's stream of ``random``
        parents = self._random.tournament_dcd_indices(-self._values, self._crowding, len(self._values))
        return self.variation.vary(self._genomes[parents], rng)

    def tell(self, genomes: np.ndarray, scores: Scores) -> Step:
        values = np.stack([scores.error, scores.energy], axis=1)
        if not len(self._values):
            self._reference = (
                float(scores.error.max()) * REFERENCE_MARGIN,
                float(scores.energy.max()) * REFERENCE_MARGIN,
            )
            k = len(values)
        else:
            k = len(self._values)
            genomes, values = np.concatenate([self._genomes, genomes]), np.concatenate([self._values, values])
        chosen, self._crowding, front = select_nsga2(values, k)
        self._genomes, self._values = genomes[chosen], values[chosen]
        values = self._values
        points = values[front]
        near = points[:, 0] <= REACHED_M**2
        pick = int(np.argmin(np.where(near, points[:, 1], np.inf))) if near.any() else int(np.argmin(points[:, 0]))
        e, f = (float(v) for v in values[front[pick]])
        record = FrontRecord(
            self._index, points[:, 0], points[:, 1], hypervolume_2d(points, self._reference), self._reference
        )
        self._index += 1
        return Step(
            genome=self._genomes[int(front[pick])].copy(),
            fitness=float(self.objective.combine(np.array([e]), np.array([f]))[0]),
            error=e,
            energy=f,
            population_fitness=self.objective.combine(values[:, 0], values[:, 1]),
            sigma_error=self.objective.sigma_error,
            sigma_energy=self.objective.sigma_energy,
            front=record,
        )


ENTRY = Entry(NAME, NSGA2Params, NSGA2, "NSGA-II (DEAP) on the CGA's genomes: the error-energy front", REFUSES)
