"""What an algorithm is: its parameters (a frozen dataclass with defaults) and an ask/tell interface.

An algorithm proposes genomes (``ask``), the driver (:mod:`ikbench.solvers.driver`) scores them
in one batched call, and the algorithm learns from the scores (``tell``), naming the individual it
would return now (its :class:`Step`). Everything else of a run (the best so far, the generation
records, the memetic polish, the budget, stopping, the observers) is the driver's.

Parameters are settings people write (``population = 300`` in a TOML file, ``--population``): each
field's metadata holds its description (``doc``, with units) and, for a choice, its allowed
values (``choices``); :meth:`Params.check` refuses values out of range with
:class:`~ikbench.errors.InputError`, naming the value and what is allowed.
"""

from __future__ import annotations

import random
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from ikbench.encoding import Encoding
from ikbench.errors import InputError
from ikbench.fitness import Scores
from ikbench.problem import Problem


def setting(default: Any, doc: str, choices: tuple[str, ...] = ()) -> Any:
    """A parameter field: its default, its description (with units) and, for text, its allowed values."""
    return field(default=default, metadata={"doc": doc, "choices": choices})


def probability(name: str, value: float) -> None:
    """InputError unless ``value`` is in [0, 1]."""
    if not 0.0 <= value <= 1.0:
        raise InputError(f"{name} is a probability and must be in [0, 1], got {value}")


def at_least(name: str, value: float, low: float, note: str = "") -> None:
    """InputError unless ``value`` >= ``low``."""
    if value < low:
        raise InputError(f"{name} must be >= {low:g}{note}, got {value}")


def at_most(name: str, value: float, high: float, why: str) -> None:
    """InputError unless ``value`` <= ``high`` (``why``: what the bound protects)."""
    if value > high:
        raise InputError(f"{name} must be <= {high:g} ({why}), got {value:g}")


MAX_POPULATION = 100_000  # individuals: a population's trajectories are held in memory at once
MAX_GENERATIONS = 100_000  # the log keeps a record and a best per generation


@dataclass(frozen=True)
class Params:
    """Every algorithm's parameters: the population (a batch per generation) and the generations."""

    population: int = setting(300, "individuals per generation")
    generations: int = setting(50, "generations of variation (0 for the optimiser)")

    def check(self, problem: Problem) -> None:
        """InputError for a value out of range (subclasses add their own checks)."""
        at_least("population", self.population, 2)
        at_most("population", self.population, MAX_POPULATION, "a generation is held in memory")
        at_least("generations", self.generations, 1)
        at_most("generations", self.generations, MAX_GENERATIONS, "the log keeps every generation")

    def budget(self) -> int | None:
        """The evaluations a run may spend when its config sets no ``budget``: the report's accounting,
        population x (generations + 1), a memetic polish's evaluations within it (None: no cap)."""
        return self.population * (self.generations + 1)

    def run_generations(self) -> int:
        """The most generations the driver runs (the budget may end the run first)."""
        return self.generations


@dataclass(frozen=True)
class Step:
    """What an algorithm says after a ``tell``: the individual it would return now and the population's
    figures for the generation's record."""

    genome: np.ndarray  # its pick: one genome
    fitness: float
    error: float  # m^2
    energy: float  # the optimised energy
    population_fitness: np.ndarray  # (P,) the fitness of the population the record describes
    sigma_error: float  # sigma_1 of (24) used
    sigma_energy: float  # sigma_2 of (24) used
    front: Any = None  # a multi-objective algorithm's first front (its own record type), for the observers


@dataclass(frozen=True)
class Entry:
    """A registered algorithm: its name, parameters and the class built from (params, problem, arm,
    objective, seed); a line for the command line's help; the settings it refuses and why."""

    name: str
    params: type[Params]
    factory: Callable[..., Algorithm]
    summary: str
    refuses: dict[str, str] = field(default_factory=dict)


class Algorithm(Protocol):
    """An ask/tell search over an encoding's genomes."""

    name: ClassVar[str]
    # True when every told batch holds the best found so far (an elite), so that the step's pick is the
    # run's best; False: the driver keeps the best ever by fitness.
    elitist: ClassVar[bool]

    @property
    def encoding(self) -> Encoding:
        """How the genomes become trajectories."""
        ...

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """The genomes to score next ``(P, ...)``."""
        ...

    def tell(self, genomes: np.ndarray, scores: Scores) -> Step:
        """Learn from the scores of the genomes just asked for."""
        ...


_RANDOM_LOCK = threading.Lock()
_ONE_BY_ONE = 32  # a tournament's last entrants are drawn one at a time: cheaper than numpy's calls for them
_WORD = np.dtype("<u4")  # a Mersenne Twister word, as getrandbits(32 k).to_bytes(4 k, "little") lays them out


class DeapRandom:
    """A private stream of the global ``random`` module for DEAP's operators.

    DEAP draws from the global ``random`` module. Each run keeps its own state of it and swaps
    it in, under a lock, only for a DEAP call: runs in threads side by side (a Dask worker) or
    other users of ``random`` then cannot change each other's numbers.
    """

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
        from deap import tools  # here: checking a run's settings needs this module, not DEAP (0.1 s)

        return self.run(tools.selTournament, population, k=len(population), tournsize=tournsize)

    def tournament_indices(self, weighted: np.ndarray, tournsize: int = 3) -> np.ndarray:
        """Exactly what :meth:`tournament` selects (the same draws from the same stream), as indices.

        ``weighted`` ``(P,)`` is each individual's fitness times its DEAP weight. DEAP's
        ``selTournament`` draws each entrant by ``random.choice``, i.e. ``getrandbits(k)`` with
        k = P.bit_length(), redrawn while >= P; each such call takes one 32-bit word of the
        Mersenne Twister, its top k bits. Here the words come in bulk and the accepted ones are
        picked in numpy: as many words at a time as entrants are still missing, which DEAP would
        draw in any case (one word gives at most one entrant), so the stream ends where DEAP's
        does; the last few one by one, as DEAP draws them. The winner is the first entrant of
        highest weighted fitness, as ``max`` picks it.
        """
        n = len(weighted)
        bits, need = n.bit_length(), n * tournsize
        shift = np.uint32(32 - bits)
        accepted: list[np.ndarray] = []
        missing = need
        while missing > _ONE_BY_ONE:
            raw = self._random.getrandbits(32 * missing).to_bytes(4 * missing, "little")
            drawn = np.frombuffer(raw, dtype=_WORD) >> shift
            accepted.append(drawn[drawn < n])
            missing -= len(accepted[-1])
        last: list[int] = []
        while len(last) < missing:
            entrant = self._random.getrandbits(bits)
            if entrant < n:
                last.append(entrant)
        accepted.append(np.array(last, dtype=np.uint32))
        entrants = np.concatenate(accepted).astype(np.intp).reshape(n, tournsize)
        return entrants[np.arange(n), np.argmax(weighted[entrants], axis=1)]

    def tournament_dcd_indices(self, weighted: np.ndarray, crowding: np.ndarray, k: int) -> np.ndarray:
        """Exactly what DEAP's ``selTournamentDCD`` selects of individuals with weighted objective values
        ``weighted`` ``(n, m)`` (values times DEAP's weights) and crowding distances ``(n,)``, as indices.

        DEAP draws two permutations by ``random.sample``, then holds a tournament of each pair of
        consecutive entrants (0, 1), (2, 3) of the first, the same of the second, four at a time:
        the one that dominates wins, else the more crowded-out (larger distance), else a
        ``random.random() <= 0.5`` draw for the first. Here the permutations are the same draws
        (``sample`` picks by position alone), the tournaments are whole-array comparisons, and
        only the ties draw, in DEAP's order. ``k`` must be a multiple of 4, at most ``n``.
        """
        n = len(weighted)
        if k % 4 or k > n:
            raise ValueError(f"selTournamentDCD: k must be a multiple of 4 and at most {n}, got {k}")
        orders = np.array([self._random.sample(range(n), n), self._random.sample(range(n), n)])
        quads = np.arange(0, k, 4)
        first = np.stack([orders[0, quads], orders[0, quads + 2], orders[1, quads], orders[1, quads + 2]], 1).ravel()
        second = np.stack([orders[0, quads + 1], orders[0, quads + 3], orders[1, quads + 1], orders[1, quads + 3]], 1)
        second = second.ravel()
        wa, wb = weighted[first], weighted[second]
        # DEAP's ``dominates``: no objective worse, one better (a NaN is neither)
        a_dominates = ~(wa < wb).any(1) & (wa > wb).any(1)
        b_dominates = ~(wb < wa).any(1) & (wb > wa).any(1)
        ca, cb = crowding[first], crowding[second]
        a_wins = a_dominates | (~b_dominates & (ca > cb))
        b_wins = b_dominates | (~a_dominates & (ca < cb))
        winners = np.where(b_wins, second, first)
        for j in np.flatnonzero(~a_wins & ~b_wins):  # a tie: DEAP's draw, in its order
            if self._random.random() > 0.5:
                winners[j] = second[j]
        return winners


def batch_step(genomes: np.ndarray, scores: Scores, sign: float) -> Step:
    """The step of an algorithm whose pick is the batch's best: the first of the highest ``sign * fitness``."""
    k = int(np.argmax(sign * scores.fitness))
    return Step(
        genomes[k].copy(),
        float(scores.fitness[k]),
        float(scores.error[k]),
        float(scores.energy[k]),
        scores.fitness,
        scores.sigma_error,
        scores.sigma_energy,
    )
