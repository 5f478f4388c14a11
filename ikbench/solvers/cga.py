"""The continuous GA (report 2.3, 3.2.1): genomes are the sampled trajectories themselves.

With ``reach = "exact"`` the final sample is not a free gene: one more gene u in [0, 1]
places it on the target's inverse-kinematics set (:class:`~ikbench.inverse.ReachMap`),
so every individual reaches the target to round-off. The genome then has one extra row,
``[u, 0, 0, 0]`` after the N samples; u is crossed (SBX, the same pairs) and mutated
(Gaussian) with the rows, and the final sample is rebuilt from it after every operator.

The memetic variant (exact reach with ``polish``) starts from the reference optimiser's
kind of starts too: a few initial individuals are joint-space blends to both ends and the
middle of each arc of the IK set (the rest are the report's random curves), and the arcs
are the niches whose best the loop polishes at generation 0. Without these, the population
can miss a whole branch of the IK set (measured: the back branch of the low target).
"""

from __future__ import annotations

import numpy as np

from ikbench.arm import Arm
from ikbench.config import RunConfig
from ikbench.inverse import ReachMap, base_angles
from ikbench.operators import cga_crossover, cga_initialize, cga_mutate, gaussian_mutation, repair, sbx_crossover
from ikbench.trajectory import SplineTrajectory, blend, evaluation_grid, time_grid

REACH_GENE_SIGMA = 0.05  # Gaussian mutation of the exact-reach gene u (its range is [0, 1])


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
        self.n = n
        self.reach_map = ReachMap(arm, np.asarray(cfg.target), self.start[0]) if cfg.reach == "exact" else None

    def _repair(self, genome: np.ndarray) -> np.ndarray:
        return repair(genome, self.lower, self.upper, self.fixed, self.values)

    def _reached(self, samples: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Exact reach: the genome of samples ``(P, N, 4)`` whose final sample is rebuilt from ``u`` ``(P,)``."""
        assert self.reach_map is not None
        u = np.clip(u, 0.0, 1.0)
        out = np.empty((len(samples), self.n + 1, 4))
        out[:, : self.n] = self._repair(samples)
        out[:, self.n - 1] = self.reach_map.final(u)
        out[:, self.n] = 0.0
        out[:, self.n, 0] = u
        return out

    def initialize(self, rng: np.random.Generator) -> np.ndarray:
        """The initial population, smooth curves (6) or (7) within the limits."""
        if self.reach_map is not None:
            u = rng.uniform(0.0, 1.0, self.cfg.population)
            finals = self.reach_map.final(u)
            samples = cga_initialize(
                rng,
                self.cfg.population,
                self.start,
                finals,
                np.zeros(4, bool),
                self.lower,
                self.upper,
                self.cfg.samples,
                self.cfg.init,
            )
            if self.cfg.polish:
                self._seed_blends(samples, u)
            return self._reached(samples, u)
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

    def _seed_blends(self, samples: np.ndarray, u: np.ndarray) -> None:
        """The memetic variant's seeds, in place: the first individuals become joint-space blends
        (the reference optimiser's starts) to both ends and the middle of every arc of the IK set."""
        assert self.reach_map is not None
        seeds = self.reach_map.arc_points()[: len(u)]
        u[: len(seeds)] = seeds
        t = time_grid(self.n, self.cfg.duration)
        samples[: len(seeds)] = blend(self.start, self.reach_map.final(seeds), t, self.cfg.boundary)

    def vary(self, parents: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Crossover (8)-(10) then mutation (11)-(13), each followed by saturation (26)."""
        if self.reach_map is not None:
            cfg = self.cfg
            samples = self._repair(cga_crossover(rng, parents[:, : self.n], cfg.pci, cfg.pcc))
            u = sbx_crossover(rng, parents[:, self.n, :1], cfg.pci, cfg.pcc, cfg.eta)
            samples = cga_mutate(rng, self._reached(samples, u[:, 0])[:, : self.n], cfg.pmi, cfg.pmc)
            u = gaussian_mutation(rng, np.clip(u, 0.0, 1.0), cfg.pmi, cfg.pmc, REACH_GENE_SIGMA)
            return self._reached(samples, u[:, 0])
        children = self._repair(cga_crossover(rng, parents, self.cfg.pci, self.cfg.pcc))
        return self._repair(cga_mutate(rng, children, self.cfg.pmi, self.cfg.pmc))

    def _samples_of(self, genome: np.ndarray) -> np.ndarray:
        return genome[..., : self.n, :]

    def final(self, genome: np.ndarray) -> np.ndarray:
        """Final configurations ``(P, 4)`` rad."""
        return genome[..., self.n - 1, :]

    def trajectories(self, genome: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd on the evaluation grid, each ``(P, M, 4)``."""
        g, q = self.grid, self._samples_of(genome)
        return g.b0 @ q if g.quadrature else q, g.b1 @ q, g.b2 @ q

    def samples(self, genome: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd at the sample times, each ``(..., N, 4)``."""
        q = self._samples_of(genome)
        return q, self._samples.b1 @ q, self._samples.b2 @ q

    def genome_of(self, samples: np.ndarray) -> np.ndarray:
        """The genome ``(N, 4)`` (or ``(N + 1, 4)`` with exact reach) of samples at the target (a polish)."""
        if self.reach_map is None:
            return self._repair(samples[None])[0]
        return self._reached(samples[None], np.array([self.reach_map.gene(samples[-1])]))[0]

    def niches(self, genome: np.ndarray) -> np.ndarray:
        """Exact reach: the arc of the IK set each individual ends on, labels ``(P,)``."""
        assert self.reach_map is not None, "niches are the arcs of the exact-reach encoding"
        return self.reach_map.arc_of(genome[:, self.n, 0])

    def representation(self, individual: np.ndarray) -> SplineTrajectory:
        """The trajectory of one genome ``(N, 4)`` (``(N + 1, 4)`` with exact reach)."""
        return SplineTrajectory(self._samples_of(individual).copy(), self.cfg.duration, self.cfg.boundary)
