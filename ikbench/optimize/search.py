"""The reference optimum of a problem (``ikbench optimize``): a global, coarse-to-fine multi-start search.

The problem is multimodal, so the search is global and coarse-to-fine (:data:`SEARCH_PLAN`).
Starts (:mod:`ikbench.optimize.starts`) are refined (:func:`~ikbench.optimize.transcription.refine`)
on the same problem with fewer samples (6, and 8: a tenth of the cost per start, basins like the
full problem's), and the best distinct coarse optima, re-sampled, are refined on the full
problem, beside closed-form IK blends refined on the full problem directly (:data:`DIRECT_STARTS`);
the best feasible result is E*, and the number of distinct local optima the search met is
reported with it. The refinements can run on worker processes (``workers``), each one a core.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from threadpoolctl import threadpool_limits

from ikbench.errors import InputError
from ikbench.evaluation import Evaluations
from ikbench.inverse import ik_solutions
from ikbench.optimize import DEFAULT_STARTS
from ikbench.optimize.starts import KICKS_PER_JOINT, Baseline, baseline, ik_blends, limit_kicks, start_set
from ikbench.optimize.transcription import LocalResult, Transcription, refine
from ikbench.problem import FEASIBLE_M, Problem
from ikbench.robot import arm_from_xml
from ikbench.trajectory import SplineTrajectory, time_grid
from ikbench.workers import schedule

if TYPE_CHECKING:
    from ikbench.robot import AnyArm


@dataclass
class Optimum:
    """The reference optimum of a problem and how it was searched."""

    problem: Problem
    samples: np.ndarray  # (N, 4) rad
    energy: float  # E*, on the problem's evaluation grid
    simple_energy: float
    torque_rms: float
    error: float  # m^2
    status: str  # "converged" | "not converged" | "infeasible"
    constraint_violation: float  # m
    refinements: int  # SLSQP refinements run: the coarse phases' starts and the full problem's
    local_optima: int  # distinct feasible local optima, summed over the resolutions
    iterations: int
    evaluations: int
    elapsed_s: float
    baseline: Baseline
    interrupted: bool = False  # the search was stopped before its last start

    @property
    def trajectory(self) -> SplineTrajectory:
        return SplineTrajectory(self.samples, self.problem.duration, self.problem.boundary)

    def search(self) -> dict:
        """How it was searched and how closely it meets the reach constraint (JSON-ready; ``starts``
        counts every refinement)."""
        return {
            "constraint_violation": self.constraint_violation,
            "starts": self.refinements,
            "local_optima": self.local_optima,
            "iterations": self.iterations,
            "baseline": self.baseline.to_dict(),
        }


def distinct(values: list[float], rtol: float = 1e-4) -> int:
    """The number of distinct values (within ``rtol``) in ``values``."""
    out: list[float] = []
    for v in sorted(values):
        if not out or abs(v - out[-1]) > rtol * max(abs(out[-1]), 1e-12):
            out.append(v)
    return len(out)


# At each coarse resolution (samples), ``fraction`` x ``starts`` starts refined and the ``top`` best
# distinct optima re-sampled (same spline) as starts of the full problem. With both resolutions the
# search reaches the best value known on each of the ten torque-RMS problems of
# docs/solution-quality.md, where either alone misses some.
SEARCH_PLAN: tuple[tuple[int, float, int], ...] = ((6, 1.0, 4), (8, 1.0 / 3.0, 2))
COARSE_ITERATIONS = 150  # SLSQP iterations of a coarse refinement (100 loses a basin: docs/solution-quality.md)
COARSE_TOLERANCE = 1e-12  # SLSQP's ftol in the coarse phases
FULL_ITERATIONS = 500  # SLSQP iterations of a full-problem refinement
# The coarse phases run unpreconditioned: preconditioned, SLSQP takes other paths and two of the ten
# problems end in worse basins.
COARSE_PRECONDITION = False
# Closed-form IK blends (one per base branch and elbow) refined on the full problem directly as well:
# where the coarse problems alias (at the samples, quadrature 0) their basins can all miss the one an
# IK start leads to (rest, target (2, 0.5, 1), quadrature 0: 37.29 by the coarse phases, 35.08 direct).
DIRECT_STARTS = 4
# Last, the best full-resolution optimum is refined again from limit kicks (:func:`~ikbench.optimize.
# starts.limit_kicks`: each joint's first KICK_SPAN samples at each of its limits). At the samples
# (quadrature 0) an optimum can whip a joint to its limit between the first samples, which no coarse
# problem represents: rest, (2, 0.5, 1), quadrature 0: 35.080 without, 34.919 from joint 4 kicked to
# +90 degrees. On the physical benchmark they reach basins the seed's starts missed (suite instances
# 08 and 22 at seed 0: 43.137 -> 42.847 and 32.873 -> 32.848, the shipped E*), for about 1.5-3 s more.
KICK_SPAN = 2


@dataclass(frozen=True)
class Phase:
    """One coarse resolution of the search: ``count`` starts on ``samples`` samples, ``top`` kept."""

    samples: int
    count: int
    top: int


def search_plan(problem: Problem, starts: int) -> list[Phase]:
    """The coarse phases for ``starts`` (a resolution not coarser than the problem is the problem's own)."""
    return [Phase(min(n, problem.samples), max(1, round(fraction * starts)), top) for n, fraction, top in SEARCH_PLAN]


def search_size(problem: Problem, starts: int, kicks: bool = True) -> int:
    """The most refinements :func:`optimize` runs (coarse starts and full-resolution refinements; ``kicks``:
    the 4-DOF arm's limit kicks, which a chain's search skips)."""
    kicked = KICKS_PER_JOINT * len(problem.start) if kicks else 0
    return sum(p.count + p.top for p in search_plan(problem, starts)) + DIRECT_STARTS + kicked


class Job(NamedTuple):
    """One refinement: SLSQP on ``problem`` from ``samples`` (see :func:`refine`)."""

    problem: Problem
    samples: np.ndarray
    iterations: int
    tolerance: float
    precondition: bool | None  # None: refine's default (on a quadrature grid)

    def run(self, tr: Transcription) -> tuple[LocalResult, int]:
        """The result and the trajectories it evaluated."""
        before = tr.evaluations
        result = refine(
            tr, self.samples, max_iterations=self.iterations, tolerance=self.tolerance, precondition=self.precondition
        )
        result.evaluations = tr.evaluations - before
        return result, result.evaluations


class _Transcriptions:
    """One transcription per problem, made on first use, on one arm."""

    def __init__(self, arm: AnyArm) -> None:
        self.arm, self.by_problem = arm, dict[Problem, Transcription]()
        self.allowance: int | None = None  # trajectories the next refinement may evaluate (None: any)

    def run(self, job: Job) -> tuple[LocalResult, int]:
        tr = self.by_problem.get(job.problem)
        if tr is None:
            tr = self.by_problem[job.problem] = Transcription(self.arm, job.problem)
        with tr.counter.capped(self.allowance):
            return job.run(tr)


_WORKER: list[_Transcriptions] = []  # a worker process's own


def _worker_setup(xml: str, model: str) -> None:
    _WORKER[:] = [_Transcriptions(arm_from_xml(xml, model))]


def _refine_task(job: Job) -> tuple[LocalResult, int]:
    """One refinement in a worker process."""
    return _WORKER[0].run(job)


def _distinct_best(results: list[LocalResult], top: int) -> list[LocalResult]:
    """The ``top`` best feasible results of distinct energy (relative 1e-4)."""
    chosen: list[LocalResult] = []
    for r in sorted((r for r in results if r.violation <= FEASIBLE_M), key=lambda r: r.energy):
        if all(abs(r.energy - c.energy) > 1e-4 * max(c.energy, 1e-12) for c in chosen):
            chosen.append(r)
        if len(chosen) == top:
            break
    return chosen


def optimize(
    arm: AnyArm,
    problem: Problem,
    starts: int = DEFAULT_STARTS,
    seed: int = 0,
    on_start: Callable[[int, LocalResult], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    workers: int = 1,
    budget: int | None = None,
    evaluations: Evaluations | None = None,
) -> Optimum:
    """The reference optimum E* of ``problem``: the best of its SLSQP refinements.

    At each coarse resolution of :data:`SEARCH_PLAN`, starts from :func:`start_set` (``starts`` of
    them at the first) are refined on the coarse problem, and the best distinct coarse optima,
    re-sampled, are refined on the full problem. ``workers`` > 1 runs the refinements on that many
    processes. ``on_start(i, result)`` sees each refinement (coarse ones too; ``result.samples``
    tells the resolution); ``should_stop`` is asked after each and ends the search early (the best
    so far is returned). ``budget`` caps the trajectories evaluated: no refinement starts once it
    is spent and, on one worker, the refinement under way ends at it (on more, those running finish).
    ``evaluations``: the counter to count them in (a suite instance's, with its budget; default a new
    one with ``budget``). Each refinement runs on its own transcription and is charged to it when done.
    """
    t0 = time.perf_counter()
    counter = evaluations if evaluations is not None else Evaluations(budget)
    tr = Transcription(arm, problem, counter)
    ik = ik_solutions(arm, tr.target, tr.start)
    if len(ik.q) == 0:
        raise InputError(f"no configuration within the joint limits reaches the target {list(problem.target)}")
    base = baseline(tr, ik)
    plan = search_plan(problem, starts)
    jobs: list[Job] = []
    phase_of: list[int] = []
    # The finer coarse phase first: its optima go on to the full problem while the other runs.
    for i in reversed(range(len(plan))):
        coarse = problem.resampled(plan[i].samples)
        for s0 in start_set(Transcription(arm, coarse), ik, plan[i].count, np.random.default_rng([seed, 1, i])):
            jobs.append(Job(coarse, s0, COARSE_ITERATIONS, COARSE_TOLERANCE, COARSE_PRECONDITION))
            phase_of.append(i)
    n_coarse = len(jobs)
    jobs += [Job(problem, s0, FULL_ITERATIONS, 1e-12, None) for s0 in ik_blends(tr, ik, DIRECT_STARTS)]
    by_phase: list[list[LocalResult]] = [[] for _ in plan]
    t = time_grid(problem.samples, problem.duration)
    done = [0]

    full: list[LocalResult] = []
    scheduled, kicked = [len(jobs)], [False]

    def seen(j: int, outcome: tuple[LocalResult, int]) -> list[Job]:
        """Log a result; when a coarse phase is complete, its best distinct optima as full-problem jobs;
        when every job is done, the limit kicks of the best full-problem optimum (once)."""
        result, cost = outcome
        counter.charge(cost)
        if on_start is not None:
            on_start(done[0], result)
        done[0] += 1
        extra: list[Job] = []
        if j >= len(phase_of):
            full.append(result)
        else:
            i = phase_of[j]
            by_phase[i].append(result)
            if len(by_phase[i]) == plan[i].count:
                extra = [
                    Job(
                        problem,
                        SplineTrajectory(r.samples, problem.duration, problem.boundary).evaluate(t)[0],
                        FULL_ITERATIONS,
                        1e-12,
                        None,
                    )
                    for r in _distinct_best(by_phase[i], plan[i].top)
                ]
        scheduled[0] += len(extra)
        if done[0] == scheduled[0] and not kicked[0]:  # nothing else to run: the kicks
            kicked[0] = True
            best = min((r for r in full if r.violation <= FEASIBLE_M), key=lambda r: r.energy, default=None)
            # the kicks find the 4-DOF arm's whips to a limit; on a chain, 2 n more long refinements: skipped
            if best is not None and arm.closed_form:
                kicks = limit_kicks(best.samples, arm.lower, arm.upper, KICK_SPAN)
                extra = [Job(problem, s0, FULL_ITERATIONS, 1e-12, None) for s0 in kicks]
                scheduled[0] += len(extra)
        return extra

    runner = _Transcriptions(arm)

    def left() -> int | None:
        return counter.remaining

    def local(job: Job) -> tuple[LocalResult, int]:
        runner.allowance = left()
        return runner.run(job)

    def stop() -> bool:
        spent = (remaining := left()) is not None and remaining <= 0
        return spent or (should_stop is not None and should_stop())

    # One BLAS thread: the matrices are small, and idle BLAS threads spin on the cores that worker
    # processes, or other runs, need.
    blas = threadpool_limits(1)
    try:
        every, stopped = schedule(jobs, local, _refine_task, seen, stop, workers, _worker_setup, (arm.xml, arm.name))
    finally:
        blas.restore_original_limits()
    interrupted = stopped and should_stop is not None and should_stop()
    coarse_optima = sum(distinct([r.energy for r in mine if r.violation <= FEASIBLE_M]) for mine in by_phase)
    results = [r for r, _ in (o for o in every[n_coarse:] if o is not None)]
    coarse_results = [r for r, _ in (o for o in every[:n_coarse] if o is not None)]
    if not results:  # stopped before any full-resolution refinement: the baseline, unrefined
        results = [LocalResult(base.samples, base.energy, float(np.sqrt(base.error)), False, 0, "search stopped early")]
    feasible = [r for r in results if r.violation <= FEASIBLE_M]
    pool = feasible or results
    best = min(pool, key=lambda r: r.energy if feasible else r.violation)
    simple, rms = (float(v) for v in tr.energies(best.samples))
    status = "infeasible" if not feasible else ("converged" if best.success else "not converged")
    return Optimum(
        problem=problem,
        samples=best.samples,
        energy=best.energy,
        simple_energy=simple,
        torque_rms=rms,
        error=float(tr.error(best.samples)),
        status=status,
        constraint_violation=best.violation,
        refinements=done[0],
        local_optima=coarse_optima + distinct([r.energy for r in feasible]),
        iterations=sum(r.iterations for r in [*results, *coarse_results]),
        evaluations=counter.spent,
        elapsed_s=time.perf_counter() - t0,
        baseline=base,
        interrupted=interrupted,
    )
