"""The continuous GA (report 2.3, 3.2.1): genomes are the sampled trajectories themselves."""

from __future__ import annotations

import numpy as np

from ikbench.arm import Arm
from ikbench.config import RunConfig
from ikbench.inverse import base_angles
from ikbench.operators import cga_crossover, cga_initialize, cga_mutate, repair
from ikbench.trajectory import SplineTrajectory, evaluation_grid


class CGA:
    """Genome ``(P, N, 4)`` rad; q(t) a cubic spline through the samples (clamped for ``rest``)."""

    name = "cga"

    def __init__(self, cfg: RunConfig, arm: Arm) -> None:
        self.cfg = cfg
        self.lower, self.upper = arm.lower, arm.upper
        self.start = cfg.start_rad
        n = cfg.samples
        self.grid = evaluation_grid(n, cfg.duration, cfg.boundary, cfg.quadrature)
        self._samples = evaluation_grid(n, cfg.duration, cfg.boundary, 0)
        self.fixed = np.zeros((n, 4), dtype=bool)
        self.fixed[0] = True
        self.fixed[-1, 0] = True
        self.values = np.zeros((n, 4))
        self.values[0] = self.start
        self.values[-1, 0] = base_angles(np.asarray(cfg.target, dtype=float), self.start[0])[0]  # atan2(y, x)

    def _repair(self, genome: np.ndarray) -> np.ndarray:
        return repair(genome, self.lower, self.upper, self.fixed, self.values)

    def initialize(self, rng: np.random.Generator) -> np.ndarray:
        """The initial population, smooth curves (6) or (7) within the limits."""
        free_final = np.array([False, True, True, True])
        genome = cga_initialize(
            rng,
            self.cfg.population,
            self.start,
            self.values[-1],
            free_final,
            self.lower,
            self.upper,
            self.cfg.samples,
            self.cfg.init,
        )
        return self._repair(genome)

    def vary(self, parents: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Crossover (8)-(10) then mutation (11)-(13), each followed by saturation (26)."""
        children = self._repair(cga_crossover(rng, parents, self.cfg.pci, self.cfg.pcc))
        return self._repair(cga_mutate(rng, children, self.cfg.pmi, self.cfg.pmc))

    def final(self, genome: np.ndarray) -> np.ndarray:
        """Final configurations ``(P, 4)`` rad."""
        return genome[..., -1, :]

    def trajectories(self, genome: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd on the evaluation grid, each ``(P, M, 4)``."""
        g = self.grid
        return g.b0 @ genome if g.quadrature else genome, g.b1 @ genome, g.b2 @ genome

    def samples(self, genome: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd at the sample times, each ``(..., N, 4)``."""
        return genome, self._samples.b1 @ genome, self._samples.b2 @ genome

    def representation(self, individual: np.ndarray) -> SplineTrajectory:
        """The trajectory of one genome ``(N, 4)``."""
        return SplineTrajectory(individual.copy(), self.cfg.duration, self.cfg.boundary)
