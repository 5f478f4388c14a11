"""The polynomial GA (report 3.2.2): genomes are the coefficients a_h1..a_hNT of (27).

With ``boundary = "rest"`` every genome is kept on the plane a_h1 = 0, qd_h(T) = 0 by
:func:`~ikbench.trajectory.rest_projection` after initialisation and after every
operator (before regularisation, which only scales and so keeps it): the end
conditions hold by the representation, not by a penalty.
"""

from __future__ import annotations

import numpy as np

from ikbench.arm import Arm
from ikbench.config import RunConfig
from ikbench.operators import gaussian_mutation, regularize, sbx_crossover
from ikbench.trajectory import PolynomialTrajectory, grid_times, polynomial_basis, rest_projection, time_grid


class PolynomialGA:
    """Genome ``(P, N_T, 4)``: coefficient m (1..N_T) of t^m (t in s) for each joint."""

    name = "poly"

    def __init__(self, cfg: RunConfig, arm: Arm) -> None:
        self.cfg = cfg
        self.lower, self.upper = arm.lower, arm.upper
        self.start = cfg.start_rad
        self.rest = cfg.boundary == "rest"
        v0, v1, v2 = polynomial_basis(time_grid(cfg.samples, cfg.duration), cfg.coefficients)
        self.v0, self.v1, self.v2 = v0[:, 1:], v1[:, 1:], v2[:, 1:]  # a_h0 = theta_h(0) is fixed
        t, _ = grid_times(cfg.samples, cfg.duration, cfg.quadrature)
        self.g0, self.g1, self.g2 = (b[:, 1:] for b in polynomial_basis(t, cfg.coefficients))

    def _regularize(self, genome: np.ndarray) -> np.ndarray:
        if self.rest:
            genome = rest_projection(genome, self.cfg.duration)
        return regularize(genome, self.start, self.v0, self.lower, self.upper)

    def initialize(self, rng: np.random.Generator) -> np.ndarray:
        """Coefficients uniform in [-1, 1], regularised (31)-(32)."""
        genome = rng.uniform(-1.0, 1.0, (self.cfg.population, self.cfg.coefficients, 4))
        return self._regularize(genome)

    def vary(self, parents: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """SBX then Gaussian mutation on the genes, each followed by regularisation."""
        shape = parents.shape
        flat = sbx_crossover(rng, parents.reshape(shape[0], -1), self.cfg.pci, self.cfg.pcc, self.cfg.eta)
        children = self._regularize(flat.reshape(shape))
        flat = gaussian_mutation(rng, children.reshape(shape[0], -1), self.cfg.pmi, self.cfg.pmc, self.cfg.sigma_mut)
        return self._regularize(flat.reshape(shape))

    def final(self, genome: np.ndarray) -> np.ndarray:
        """Final configurations ``(P, 4)`` rad."""
        return self.start + self.v0[-1] @ genome

    def trajectories(self, genome: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd on the evaluation grid, each ``(P, M, 4)``."""
        return self.start + self.g0 @ genome, self.g1 @ genome, self.g2 @ genome

    def samples(self, genome: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd at the sample times, each ``(..., N, 4)``."""
        return self.start + self.v0 @ genome, self.v1 @ genome, self.v2 @ genome

    def representation(self, individual: np.ndarray) -> PolynomialTrajectory:
        """The trajectory of one genome ``(N_T, 4)``: coefficients ``(N_T + 1, 4)``, a_0 = start."""
        coefficients = np.vstack([self.start[None, :], individual])
        return PolynomialTrajectory(coefficients, self.cfg.duration, self.cfg.boundary)
