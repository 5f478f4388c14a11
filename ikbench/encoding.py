"""Genome encodings: how a solver's genome becomes the trajectories the fitness scores.

An encoding is what every algorithm searching the same representation shares; how the
genomes are varied is the algorithm's (:mod:`ikbench.solvers`). Trajectories follow the
public convention ``(..., samples, n)`` (n joints: 4 on the report's arm), radians; a genome keeps
its own layout. The ``4`` in the shapes below is the report's arm's n.

- :class:`SplineEncoding`: the genome is the samples themselves ``(P, N, 4)``, joined by the
  cubic spline (clamped for ``rest``); the start sample and theta_1's final sample are fixed (on a
  chain, the start sample alone).
  With exact reach the final sample is not a free gene: one more row ``[u, 0, 0, 0]`` after the
  N samples holds u in [0, 1], which places it on the target's IK set
  (:class:`~ikbench.inverse.ReachMap`), so every genome reaches the target to round-off. The
  same genomes as box-bounded vectors (:meth:`SplineEncoding.box`, for CMA-ES or any black-box
  optimiser): the interior samples and the end (u, or theta_2..theta_4 of the final sample).
- :class:`PolynomialEncoding`: the genome is the coefficients a_h1..a_hNT of (27) ``(P, N_T, 4)``
  (a_h0 = theta_h(0) fixed), regularised (31)-(32) to stay in the limits and, for ``rest``,
  projected onto a_h1 = 0, qd_h(T) = 0.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

from ikbench.errors import InputError
from ikbench.inverse import ReachMap
from ikbench.operators import regularize, repair
from ikbench.problem import Problem
from ikbench.trajectory import (
    PolynomialTrajectory,
    SplineTrajectory,
    Trajectory,
    blend,
    evaluation_grid,
    evaluation_nodes,
    polynomial_basis,
    rest_projection,
    time_grid,
)

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

REACHES = ("penalty", "exact")


class Encoding(Protocol):
    """What the driver needs of a genome: its final configurations and its trajectories."""

    problem: Problem

    def final(self, genome: np.ndarray) -> np.ndarray: ...
    def trajectories(self, genome: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
    def samples(self, genome: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
    def representation(self, individual: np.ndarray) -> Trajectory: ...


def check_reach(reach: str, arm: AnyArm) -> None:
    """InputError if ``reach`` is exact on an arm without the 4-DOF arm's closed-form IK set (a chain)."""
    if reach == "exact" and not arm.closed_form:
        raise InputError(f"reach = exact needs the 4-DOF arm's closed-form IK set; on {arm.name} use reach = penalty")


class SplineEncoding:
    """Genome ``(P, N, 4)`` rad (``(P, N + 1, 4)`` with exact reach); q(t) a cubic spline through the samples."""

    def __init__(self, problem: Problem, arm: AnyArm, reach: str = "penalty") -> None:
        self.problem = problem
        self.lower, self.upper = arm.lower, arm.upper
        self.start = np.asarray(problem.start, dtype=float)
        self.target = np.asarray(problem.target, dtype=float)
        n = self.n = problem.samples
        joints = self.joints = arm.joints
        self.grid = evaluation_grid(n, problem.duration, problem.boundary, problem.quadrature)
        self._samples = evaluation_grid(n, problem.duration, problem.boundary, 0)
        self.fixed = np.zeros((n, joints), dtype=bool)
        self.fixed[0] = True
        self._lower_rows, self._upper_rows = np.tile(self.lower, (n, 1)), np.tile(self.upper, (n, 1))  # per sample
        self.values = np.zeros((n, joints))
        self.values[0] = self.start
        for j, angle in arm.final_fixed(self.target, self.start).items():  # the 4-DOF arm's base: atan2(y, x)
            self.fixed[-1, j], self.values[-1, j] = True, angle
        self._free_end = ~self.fixed[-1]  # the final sample's entries a search vector holds
        check_reach(reach, arm)
        self.reach_map = ReachMap(arm, self.target, self.start[0]) if reach == "exact" else None  # type: ignore[arg-type]

    @property
    def exact(self) -> bool:
        """Whether the final sample is on the target's IK set by construction."""
        return self.reach_map is not None

    def repair(self, genome: np.ndarray) -> np.ndarray:
        """Saturation (26) to the limits, the fixed entries restored."""
        return repair(genome, self._lower_rows, self._upper_rows, self.fixed, self.values)

    def reached(self, samples: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Exact reach: the genome of samples ``(P, N, 4)`` whose final sample is rebuilt from ``u`` ``(P,)``."""
        assert self.reach_map is not None
        u = np.clip(u, 0.0, 1.0)
        out = np.empty((len(samples), self.n + 1, self.joints))
        out[:, : self.n] = self.repair(samples)
        out[:, self.n - 1] = self.reach_map.final(u)
        out[:, self.n] = 0.0
        out[:, self.n, 0] = u
        return out

    def sample_rows(self, genome: np.ndarray) -> np.ndarray:
        """The samples ``(..., N, 4)`` of genomes (the exact-reach gene left out)."""
        return genome[..., : self.n, :]

    def final(self, genome: np.ndarray) -> np.ndarray:
        """Final configurations ``(P, 4)`` rad."""
        return genome[..., self.n - 1, :]

    def trajectories(self, genome: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd on the evaluation grid, each ``(P, M, 4)``."""
        return self.grid.apply(self.sample_rows(genome))

    def samples(self, genome: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd at the sample times, each ``(..., N, 4)``."""
        q = self.sample_rows(genome)
        return q, self._samples.b1 @ q, self._samples.b2 @ q

    def genome_of(self, samples: np.ndarray) -> np.ndarray:
        """The genome ``(N, 4)`` (or ``(N + 1, 4)`` with exact reach) of samples at the target (a polish)."""
        if self.reach_map is None:
            return self.repair(samples[None])[0]
        return self.reached(samples[None], np.array([self.reach_map.gene(samples[-1])]))[0]

    def niches(self, genome: np.ndarray) -> np.ndarray:
        """Exact reach: the arc of the IK set each individual ends on, labels ``(P,)``."""
        assert self.reach_map is not None, "niches are the arcs of the exact-reach encoding"
        return self.reach_map.arc_of(genome[:, self.n, 0])

    def arc_blends(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Exact reach: up to ``count`` joint-space blends (the reference optimiser's kind of start) to both
        ends and the middle of every arc of the IK set: their samples ``(K, N, 4)`` and genes u ``(K,)``."""
        assert self.reach_map is not None
        u = self.reach_map.arc_points()[:count]
        t = time_grid(self.n, self.problem.duration)
        return blend(self.start, self.reach_map.final(u), t, self.problem.boundary), u

    def representation(self, individual: np.ndarray) -> SplineTrajectory:
        """The trajectory of one genome ``(N, 4)`` (``(N + 1, 4)`` with exact reach)."""
        return SplineTrajectory(self.sample_rows(individual).copy(), self.problem.duration, self.problem.boundary)

    # -- the genomes as box-bounded vectors ---------------------------------------------
    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds ``(D,)`` of the search vector: the interior samples q_1..q_{N-2} (rad, in the joint
        limits) and the end (u in [0, 1] with exact reach, else the final sample's angles that the target does
        not fix: theta_2..theta_4 on the 4-DOF arm, every joint on a chain)."""
        n = self.n
        inner_lo, inner_hi = np.tile(self.lower, n - 2), np.tile(self.upper, n - 2)
        end_lo = np.zeros(1) if self.exact else self.lower[self._free_end]
        end_hi = np.ones(1) if self.exact else self.upper[self._free_end]
        return np.concatenate([inner_lo, end_lo]), np.concatenate([inner_hi, end_hi])

    def from_vectors(self, x: np.ndarray) -> np.ndarray:
        """The genomes of search vectors ``(P, D)``."""
        n, p, j = self.n, len(x), self.joints
        samples = np.empty((p, n, j))
        samples[:, 0] = self.start
        samples[:, 1:-1] = x[:, : j * (n - 2)].reshape(p, n - 2, j)
        if self.exact:
            return self.reached(samples, x[:, -1])
        samples[:, -1] = self.values[-1]
        samples[:, -1, self._free_end] = x[:, j * (n - 2) :]
        return self.repair(samples)

    def to_vectors(self, genome: np.ndarray) -> np.ndarray:
        """The search vectors ``(P, D)`` of genomes (the inverse of :meth:`from_vectors` on repaired genomes)."""
        n, p = self.n, len(genome)
        inner = genome[:, 1 : n - 1].reshape(p, self.joints * (n - 2))
        end = genome[:, n, :1] if self.exact else genome[:, n - 1, self._free_end]
        return np.concatenate([inner, end], axis=1)

    def middle_vector(self) -> np.ndarray:
        """A search vector ``(D,)``: the interpolated motion to the middle of the IK set (exact reach) or
        to the middle of the limits."""
        t = time_grid(self.n, self.problem.duration)
        if self.reach_map is not None:
            final = self.reach_map.final(np.array([0.5]))
            samples = blend(self.start, final, t, self.problem.boundary)[0]
            return np.concatenate([samples[1:-1].ravel(), [0.5]])
        final = np.where(self._free_end, 0.5 * (self.lower + self.upper), self.values[-1])
        samples = blend(self.start, final[None], t, self.problem.boundary)[0]
        return np.concatenate([samples[1:-1].ravel(), final[self._free_end]])


class PolynomialEncoding:
    """Genome ``(P, N_T, 4)``: coefficient m (1..N_T) of t^m (t in s) for each joint."""

    def __init__(self, problem: Problem, arm: AnyArm, coefficients: int) -> None:
        self.problem = problem
        self.coefficients = coefficients
        self.lower, self.upper = arm.lower, arm.upper
        self.start = np.asarray(problem.start, dtype=float)
        self.rest = problem.boundary == "rest"
        v0, v1, v2 = polynomial_basis(time_grid(problem.samples, problem.duration), coefficients)
        self.v0, self.v1, self.v2 = v0[:, 1:], v1[:, 1:], v2[:, 1:]  # a_h0 = theta_h(0) is fixed
        t, _ = evaluation_nodes(problem.samples, problem.duration, problem.quadrature)
        self.g0, self.g1, self.g2 = (b[:, 1:] for b in polynomial_basis(t, coefficients))

    def regularize(self, genome: np.ndarray) -> np.ndarray:
        """The end conditions of ``rest`` (if set), then regularisation (31)-(32) into the limits."""
        if self.rest:
            genome = rest_projection(genome, self.problem.duration)
        return regularize(genome, self.start, self.v0, self.lower, self.upper)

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
        return PolynomialTrajectory(coefficients, self.problem.duration, self.problem.boundary)
