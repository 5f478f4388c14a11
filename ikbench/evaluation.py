"""What a search evaluates, counted in one place: the evaluated problem, its budget and its stop.

An :class:`EvaluatedProblem` binds what is solved (the arm, the :class:`~ikbench.problem.Problem`,
the :class:`~ikbench.fitness.Objective` and an encoding of candidates) to one
:class:`Evaluations` counter that holds the budget in evaluations, the observers that watch the
search, and the request to stop. Every evaluation of a candidate trajectory is claimed from that
counter before it is computed (one atomic step: threads that share a problem never spend past its
budget), whoever makes it: the driver's batch, the memetic polish's SLSQP steps, the reference
optimiser's refinements, a suite instance's caller.

A run ends for one :data:`STOP_REASONS` reason and records it: ``budget`` (the counter is spent, or
the next generation would spend past it), ``generations`` (as many as asked), ``target`` (an
observer saw the precision it was waiting for), ``interrupted`` (a signal, or the caller), or
``converged`` (the algorithm has nothing left to try: the reference optimiser's search is done).
"""

from __future__ import annotations

import bisect
import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ikbench.errors import InputError

if TYPE_CHECKING:
    from ikbench.encoding import Encoding
    from ikbench.fitness import Objective, Scores
    from ikbench.problem import Problem
    from ikbench.robot import AnyArm

REPORT_BUDGET = 15_300  # the report's evaluations: population 300 x (50 generations + 1)
MAX_BUDGET = 10_000_000  # a run's anytime record is held in memory
STOP_REASONS = ("budget", "generations", "target", "interrupted", "converged")


class BudgetExhausted(RuntimeError):
    """An evaluation past the budget: nothing of it was computed."""


class Interrupted(BudgetExhausted):
    """An evaluation asked after the search was asked to stop (a signal): nothing of it was computed.
    A BudgetExhausted, so that an optimiser that ends on its budget ends on a stop too."""


def check_budget(budget: object) -> int:
    """``budget`` as an int; InputError unless it is a whole number of evaluations in [1, :data:`MAX_BUDGET`]."""
    if isinstance(budget, bool) or not isinstance(budget, int | np.integer) or not 1 <= budget <= MAX_BUDGET:
        raise InputError(
            f"budget must be a whole number of evaluations in [1, {MAX_BUDGET:,}] (a run's anytime record is held "
            f"in memory), got {budget!r}"
        )
    return int(budget)


class Evaluations:
    """The one count of a search's evaluations and its budget (None: no cap).

    :meth:`claim` checks and counts in one atomic step. :meth:`capped` narrows the budget for a
    while (a refinement given what is left of a generation's allowance); :meth:`charge` counts what
    was spent elsewhere (a worker process's refinement), already computed, so never refused.
    """

    def __init__(self, budget: int | None = None) -> None:
        # a budget set by a user is checked where it is set (check_budget); an algorithm's own accounting,
        # population x (generations + 1), may pass MAX_BUDGET
        if budget is not None and (isinstance(budget, bool) or not isinstance(budget, int | np.integer) or budget < 0):
            raise InputError(f"a budget is a whole number of evaluations >= 0, got {budget!r}")
        self.budget = None if budget is None else int(budget)
        self._spent = 0
        self._caps: list[int] = []
        self._lock = threading.Lock()
        self.interrupt: Callable[[], bool] | None = None  # true: every claim from now on is refused
        self.interrupted = False

    @property
    def spent(self) -> int:
        """Evaluations counted so far."""
        return self._spent

    @property
    def limit(self) -> int | None:
        """The count no claim may pass: the budget, or a tighter cap in force."""
        limits = [*([] if self.budget is None else [self.budget]), *self._caps]
        return min(limits) if limits else None

    @property
    def remaining(self) -> int | None:
        """Evaluations left before :attr:`limit` (None: no limit)."""
        limit = self.limit
        return None if limit is None else max(limit - self._spent, 0)

    @property
    def exhausted(self) -> bool:
        """Whether the budget is spent (a cap in force does not count)."""
        return self.budget is not None and self._spent >= self.budget

    def claim(self, n: int = 1) -> int:
        """Count ``n`` evaluations about to be computed; the count before them. BudgetExhausted (nothing
        counted) if they would pass :attr:`limit`."""
        if self.interrupted or (self.interrupt is not None and self.interrupt()):
            self.interrupted = True
            raise Interrupted(f"asked to stop after {self._spent} evaluation(s)")
        with self._lock:
            limit = self.limit
            if limit is not None and self._spent + n > limit:
                raise BudgetExhausted(f"{n} evaluation(s) asked, {max(limit - self._spent, 0)} left of {limit}")
            first = self._spent
            self._spent += n
            return first

    def charge(self, n: int) -> None:
        """Count ``n`` evaluations already computed elsewhere (a worker process's)."""
        with self._lock:
            self._spent += n

    @contextmanager
    def capped(self, allowance: int | None) -> Iterator[Evaluations]:
        """Within the block, at most ``allowance`` more evaluations (None: no further cap)."""
        if allowance is None:
            yield self
            return
        cap = self._spent + max(int(allowance), 0)
        self._caps.append(cap)
        try:
            yield self
        finally:
            self._caps.remove(cap)


class Observer:
    """Watches a search from outside (attached to its :class:`EvaluatedProblem`); every method is optional.

    ``start`` before the first evaluation, ``evaluated`` after each batch, ``generation`` after each
    generation's record (0 = the initial batch), ``front`` a multi-objective algorithm's first front
    just before that record, ``end`` once with the result. An observer may ask the search to stop
    (:meth:`EvaluatedProblem.request_stop`); the driver ends after the generation under way.
    """

    def start(self, problem: EvaluatedProblem) -> None:
        """Before the first evaluation."""

    def evaluated(self, first: int, genomes: np.ndarray, scores: Scores) -> None:
        """After each batch evaluated: the evaluations spent before it, its genomes, their scores."""

    def generation(self, record: Any, best: Any) -> None:
        """After each generation: its record and the best so far."""

    def front(self, front: Any) -> None:
        """A multi-objective algorithm's first front, just before the generation's record."""

    def end(self, result: Any) -> None:
        """Once, with the run's result (or the driver's outcome, for a search without a log)."""


@dataclass
class EvaluatedProblem:
    """A problem on an arm, scored by ``objective`` through ``encoding``, every evaluation claimed from
    ``evaluations``, watched by ``observers``."""

    arm: AnyArm
    problem: Problem
    objective: Objective
    encoding: Encoding
    evaluations: Evaluations = field(default_factory=Evaluations)
    observers: list[Observer] = field(default_factory=list)
    stop_request: str | None = None  # the reason a observer or the caller asked the search to stop

    def evaluate(self, genomes: np.ndarray) -> Scores:
        """The scores of a batch of genomes, claimed first (BudgetExhausted: nothing was evaluated)."""
        first = self.evaluations.claim(len(genomes))
        scores = self.score(genomes)
        for observer in self.observers:
            observer.evaluated(first, genomes, scores)
        return scores

    def score(self, genomes: np.ndarray) -> Scores:
        """The scores of genomes whose evaluations are already claimed (or are not evaluations: the best's
        figures once more)."""
        e = self.encoding
        return self.objective.evaluate(self.arm, e.final(genomes), *e.trajectories(genomes))

    def attach(self, observer: Observer) -> EvaluatedProblem:
        """Add ``observer`` (the search calls it); this problem."""
        self.observers.append(observer)
        return self

    def request_stop(self, reason: str) -> None:
        """Ask the search to stop after the generation under way, for ``reason`` (one of :data:`STOP_REASONS`)."""
        if reason not in STOP_REASONS:
            raise InputError(f"a stop reason is one of {', '.join(STOP_REASONS)}, got {reason!r}")
        if self.stop_request is None:
            self.stop_request = reason

    @property
    def target(self) -> np.ndarray:
        """The target (3,) m: the objective's (one copy, the problem's)."""
        return self.objective.target


class StopAtEnergy(Observer):
    """Stops a search (reason ``target``) once its best reaches within ``tolerance_m`` of the target with an
    energy at or below ``energy`` (a precision f / E* - 1 reached: ``energy = E* (1 + precision)``)."""

    def __init__(self, energy: float, tolerance_m: float) -> None:
        self.energy, self.tolerance2 = float(energy), float(tolerance_m) ** 2
        self.problem: EvaluatedProblem | None = None

    def start(self, problem: EvaluatedProblem) -> None:
        self.problem = problem

    def generation(self, record: Any, best: Any) -> None:
        if self.problem is not None and best.error <= self.tolerance2 and best.energy <= self.energy:
            self.problem.request_stop("target")


@dataclass
class Improvement:
    """The best reaching point so far changed at this evaluation."""

    evaluations: int  # the evaluation's number, from 1 (it is the last of those spent when it was found)
    energy: float  # the problem's energy there (torque RMS, N m, on a suite instance)
    value: float  # f of the formulation there
    call: int  # the call (batch) it came in, from 1
    batch_mean: float  # f's mean over that batch
    batch_worst: float  # f's largest value in that batch
    elapsed_s: float  # since the record was started
    x: np.ndarray = field(repr=False)


class Anytime:
    """The anytime record of a search: each evaluation at which the least energy of a point that reaches the
    target improved, in evaluation order (batches offered from several threads, in any order, included)."""

    def __init__(self) -> None:
        self.improvements: list[Improvement] = []
        self.calls = 0
        self.started = time.perf_counter()
        self._lock = threading.Lock()

    @property
    def best_energy(self) -> float:
        """The least energy so far (inf: none reached yet)."""
        return self.improvements[-1].energy if self.improvements else math.inf

    def offer(self, first: int, x: np.ndarray, f: np.ndarray, energy: np.ndarray, reached: np.ndarray) -> None:
        """A batch of evaluations ``first + 1 .. first + P``: points ``x`` ``(P, d)``, f and the energy ``(P,)``,
        and which reach the target; every row whose reaching energy improves on every earlier evaluation's
        is recorded at its own number (a batch's earlier improvements as well as its best)."""
        with self._lock:
            self.calls += 1
            if not reached.any():
                return
            at = bisect.bisect_left([m.evaluations for m in self.improvements], first + 1)
            before = self.improvements[at - 1].energy if at else math.inf  # the best before this batch
            e = np.where(reached, energy, math.inf)
            running = np.minimum.accumulate(np.concatenate([[before], e]))[:-1]
            elapsed = time.perf_counter() - self.started
            mean, worst = float(f.mean()), float(f.max())
            found = [
                Improvement(
                    first + int(i) + 1, float(e[i]), float(f[i]), self.calls, mean, worst, elapsed, np.array(x[i])
                )
                for i in np.flatnonzero(e < running)
            ]
            if at == len(self.improvements):  # the usual case: after every recorded one, each improves in turn
                self.improvements.extend(found)
                return
            for one in found:  # a batch from another thread that came late
                self._insert(one)

    def _insert(self, found: Improvement) -> None:
        """Put ``found`` in the record (evaluation numbers increasing, energies decreasing) unless an earlier
        evaluation was as good; the later ones it beats no longer improve and are dropped."""
        at = bisect.bisect_left([m.evaluations for m in self.improvements], found.evaluations)
        if at and self.improvements[at - 1].energy <= found.energy:
            return
        same = self.improvements[at] if at < len(self.improvements) else None
        if same is not None and same.evaluations == found.evaluations and same.energy <= found.energy:
            return
        later = [m for m in self.improvements[at:] if m.energy < found.energy]
        self.improvements[at:] = [found, *later]
