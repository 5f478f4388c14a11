"""The reference optimum of a chain's motion (issue 34, a first step): rest-to-rest least torque RMS on any
arm of :mod:`ikbench.chain`, by the same SLSQP refinement as the 4-DOF arm's (:func:`refine`, exact
gradients by the chain's hand-written reverse pass, Gauss-Newton preconditioning), from starts that end on
IK solutions found numerically (:meth:`~ikbench.chain.Chain.inverse`), since no closed form exists.

The problem: samples ``(N, n)`` of a cubic spline from ``start`` (fixed) over ``duration`` s, at rest at
both ends, the torque RMS on ``quadrature`` Gauss nodes a segment, the last sample's effector on the target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ikbench.arm import torque_rms_of
from ikbench.chain import Chain
from ikbench.errors import InputError
from ikbench.optimize.transcription import LocalResult, gradient_in_x, refine, residual_jacobian
from ikbench.problem import ENERGIES
from ikbench.trajectory import blend, evaluation_grid, time_grid


@dataclass(frozen=True)
class ChainProblem:
    """What is solved on a chain: from ``start`` ``(n,)`` rad to the effector at ``target`` (m)."""

    start: tuple[float, ...]
    target: tuple[float, float, float]
    samples: int = 20
    duration: float = 1.0
    quadrature: int = 4
    boundary: str = "rest"


class ChainTranscription:
    """The samples after the start as the variables x ``((N - 1) n,)``, the torque RMS's square with its
    gradient, the reach constraint with its Jacobian: what :func:`refine` needs of a transcription."""

    def __init__(self, chain: Chain, problem: ChainProblem) -> None:
        start = np.asarray(problem.start, dtype=float)
        if start.shape != (chain.joints,):
            raise InputError(f"start has {start.size} angles; the chain has {chain.joints} joints")
        if ((start < chain.lower - 1e-9) | (start > chain.upper + 1e-9)).any():
            raise InputError(f"start {np.round(start, 4).tolist()} rad is outside the chain's joint limits")
        self.arm, self.problem, self.start, self.joints = chain, problem, start, chain.joints
        self.target = np.asarray(problem.target, dtype=float)
        self.energy_kind = ENERGIES["torque-rms"]
        self.grid = evaluation_grid(problem.samples, problem.duration, problem.boundary, problem.quadrature)
        self.lower = np.tile(chain.lower, problem.samples - 1)
        self.upper = np.tile(chain.upper, problem.samples - 1)
        self.last_x: np.ndarray | None = None
        # the directions the effector can move in (a planar chain's is a plane): a constraint row whose
        # Jacobian is zero everywhere would make SLSQP's subproblem singular
        probe = np.random.default_rng(0).uniform(
            np.maximum(chain.lower, -np.pi), np.minimum(chain.upper, np.pi), (16, chain.joints)
        )
        self.rows = np.flatnonzero(np.abs(chain.jacobian(probe)).max(axis=(0, 2)) > 1e-12)
        fixed = np.setdiff1d(np.arange(3), self.rows)
        if len(fixed) and np.abs(chain.effector(start)[fixed] - self.target[fixed]).max() > 1e-9:
            raise InputError(f"target {list(problem.target)} m is off the surface the chain's effector moves on")

    def samples_of(self, x: np.ndarray) -> np.ndarray:
        """The samples ``(..., N, n)`` of x, the start first."""
        body = np.asarray(x).reshape(*np.shape(x)[:-1], self.problem.samples - 1, self.joints)
        head = np.broadcast_to(self.start, (*body.shape[:-2], 1, self.joints))
        return np.concatenate([head, body], axis=-2)

    def x_of(self, samples: np.ndarray) -> np.ndarray:
        """x of samples ``(..., N, n)``."""
        samples = np.asarray(samples, dtype=float)
        return samples[..., 1:, :].reshape(*samples.shape[:-2], -1)

    def on_grid(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.grid.apply(samples)

    def energy(self, samples: np.ndarray) -> np.ndarray:
        """The torque RMS (N m) of samples ``(..., N, n)``."""
        return torque_rms_of(self.arm.torques(*self.on_grid(samples)), self.grid.weights)

    def objective(self, x: np.ndarray, width: float | None) -> tuple[float, np.ndarray]:
        """tau_RMS^2 and its gradient in x (the torque RMS's objective, :class:`~ikbench.problem.TorqueRMS`)."""
        self.last_x = np.array(x, dtype=float)
        q, qd, qdd = self.on_grid(self.samples_of(x))
        value, gradients = self.energy_kind.objective(self.arm, q, qd, qdd, self.grid.weights, width)  # type: ignore[arg-type]
        return value, gradient_in_x(self.grid, *gradients)

    def torque_jacobian(self, samples: np.ndarray) -> np.ndarray:
        """d r / d samples ``(n M, n N)`` of the residuals r = sqrt(w_k) tau_k (tau_RMS^2 = r . r)."""
        g, n = self.grid, self.joints
        q, qd, qdd = (np.broadcast_to(a, (n, *a.shape)) for a in self.on_grid(samples))
        _, pull = self.arm.torques_vjp(q, qd, qdd)  # each output joint's unit vector at every point at once
        units = np.broadcast_to(np.eye(n)[:, None, :], (n, len(g.t), n))
        return residual_jacobian(g, *(np.moveaxis(j, 0, -2) for j in pull(units)))  # (M, n out, n in) each

    def reach(self, x: np.ndarray) -> np.ndarray:
        """Effector - target m at the last sample, in the directions the effector moves in."""
        return (self.arm.effector(np.asarray(x, dtype=float)[-self.joints :]) - self.target)[self.rows]

    def reach_jacobian(self, x: np.ndarray) -> np.ndarray:
        """d reach / dx ``(r, (N - 1) n)``, r the directions the effector moves in (3, or 2 for a planar chain)."""
        jac = np.zeros((len(self.rows), len(x)))
        jac[:, -self.joints :] = self.arm.jacobian(np.asarray(x, dtype=float)[-self.joints :])[self.rows]
        return jac


def chain_optimum(chain: Chain, problem: ChainProblem, starts: int = 8, seed: int = 0) -> LocalResult:
    """The least torque RMS found by refining ``starts`` motions: smooth blends from the start to distinct
    IK solutions of the target (numerical, from random configurations within the limits). InputError
    when no IK solution reaches the target."""
    tr = ChainTranscription(chain, problem)
    rng = np.random.default_rng(seed)
    guesses = np.vstack(
        [
            tr.start,
            rng.uniform(np.maximum(chain.lower, -np.pi), np.minimum(chain.upper, np.pi), (4 * starts, chain.joints)),
        ]
    )
    finals, reached = chain.inverse(tr.target, guesses)
    finals = finals[reached]
    if not len(finals):
        raise InputError(f"target {list(problem.target)} m: no configuration within the limits reaches it")
    distinct: list[np.ndarray] = []
    for f in finals:  # nearest the start first, then distinct ones
        if all(np.abs(f - d).max() > 1e-3 for d in distinct):
            distinct.append(f)
    distinct.sort(key=lambda f: float(np.abs(f - tr.start).sum()))
    t = time_grid(problem.samples, problem.duration)
    results = [refine(tr, blend(tr.start, f[None], t, problem.boundary)[0]) for f in distinct[:starts]]
    feasible = [r for r in results if r.violation <= 1e-6] or results
    return min(feasible, key=lambda r: r.energy)
