"""CMA-ES (Hansen's ``cma`` package) over the CGA's representation: the peer GAs are measured against.

The search vector is the interior samples q_1..q_{N-2} (rad) and the end: with
``reach = "exact"`` the exact-reach gene u in [0, 1] (the final sample on the target's IK
set), otherwise theta_2..theta_4 of the final sample (theta_1 ends at atan2(y, x) as in
the CGA). Every coordinate is bounded by its joint limits (``cma``'s boundary handling).
Each iteration asks for the whole population and scores it in one batched call; the
budget is the GA's: ``population`` x (``generations`` + 1) evaluations.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import cma
import numpy as np
from deap import tools

from ikbench.arm import Arm
from ikbench.fitness import Objective
from ikbench.solvers.cga import CGA
from ikbench.solvers.loop import Best, Generation, Outcome, best_of, generation_record, report
from ikbench.trajectory import blend, time_grid

SIGMA0 = 0.01  # initial step (rad; u shares it). Measured: 0.3 and 0.05 spend the budget shrinking the noise


class CMAESMap:
    """Between CMA-ES's search vectors ``(P, D)`` and the CGA's genomes."""

    def __init__(self, solver: CGA) -> None:
        self.solver = solver
        n = solver.n
        self.exact = solver.reach_map is not None
        inner_lo, inner_hi = np.tile(solver.lower, n - 2), np.tile(solver.upper, n - 2)
        end_lo = np.zeros(1) if self.exact else solver.lower[1:]
        end_hi = np.ones(1) if self.exact else solver.upper[1:]
        self.lower = np.concatenate([inner_lo, end_lo])
        self.upper = np.concatenate([inner_hi, end_hi])

    def genomes(self, x: np.ndarray) -> np.ndarray:
        """The genomes of search vectors ``(P, D)``."""
        s, n = self.solver, self.solver.n
        p = len(x)
        samples = np.empty((p, n, 4))
        samples[:, 0] = s.start
        samples[:, 1:-1] = x[:, : 4 * (n - 2)].reshape(p, n - 2, 4)
        if self.exact:
            return s._reached(samples, x[:, -1])
        samples[:, -1, 0] = s.values[-1, 0]
        samples[:, -1, 1:] = x[:, -3:]
        return s._repair(samples)

    def start(self) -> np.ndarray:
        """The initial mean: the interpolated motion to the middle of the IK set (exact) or of the limits."""
        s, n = self.solver, self.solver.n
        t = time_grid(n, s.cfg.duration)
        if self.exact:
            assert s.reach_map is not None
            final = s.reach_map.final(np.array([0.5]))
            samples = blend(s.start, final, t, s.cfg.boundary)[0]
            return np.concatenate([samples[1:-1].ravel(), [0.5]])
        final = np.concatenate([[s.values[-1, 0]], 0.5 * (s.lower[1:] + s.upper[1:])])
        samples = blend(s.start, final[None], t, s.cfg.boundary)[0]
        return np.concatenate([samples[1:-1].ravel(), final[1:]])


def run_cmaes(
    solver: CGA,
    objective: Objective,
    arm: Arm,
    generations: int,
    seed: int,
    population: int,
    on_generation: Callable[[Generation, Best], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> Outcome:
    """CMA-ES for ``generations`` + 1 iterations of ``population`` candidates; the best ever is the result."""
    space = CMAESMap(solver)
    options = {
        "bounds": [space.lower.tolist(), space.upper.tolist()],
        "popsize": population,
        "seed": int(seed) % (2**32 - 1) + 1,  # cma takes 0 as "random": shift by one
        "verbose": -9,
        "maxiter": generations + 1,
    }
    es = cma.CMAEvolutionStrategy(np.clip(space.start(), space.lower, space.upper), SIGMA0, options)
    sign = -1.0 if objective.maximise else 1.0  # cma minimises
    logbook = tools.Logbook()
    t0 = time.perf_counter()
    evaluations, status, done = 0, "completed", 0
    best: Best | None = None
    for gen in range(generations + 1):
        x = np.asarray(es.ask())
        genome = space.genomes(x)
        scores = objective.evaluate(arm, solver.final(genome), *solver.trajectories(genome))
        es.tell(list(x), (sign * scores.fitness).tolist())
        evaluations += len(genome)
        k = objective.best_index(scores.fitness)
        if best is None or sign * scores.fitness[k] < sign * best.fitness:
            best = best_of(solver, objective, arm, genome[k], scores.fitness[k], scores.error[k], scores.energy[k])
        done = gen
        record = generation_record(gen, evaluations, best, scores.fitness, objective, t0, scores)
        if report(record, best, logbook, on_generation, should_stop) and gen < generations:
            status = "interrupted"
            break
    assert best is not None
    return Outcome(status, best, done, evaluations, time.perf_counter() - t0, logbook)
