"""The transcribed problem and its local solver: samples as decision variables, exact gradients, SLSQP.

Decision variables: the samples q_1..q_{N-1} (q_0 is the start), joined by the same cubic
spline as the CGA; the effector at the target is an equality constraint (exact reach), the
joint limits are bounds, and the energy on the evaluation grid is the objective.

Gradients are exact. Every energy is a sum over grid points of a pointwise function of
(q, qd, qdd), and q, qd, qdd on the grid are linear in the samples (the matrices of
:class:`~ikbench.trajectory.EvaluationGrid`). So the gradient is the chain rule through those
matrices of the energy's own pullback (:meth:`~ikbench.problem.Energy.objective`: one batched
reverse pass, exact to round-off). The torque RMS is smooth (its square is minimised); the
simple energy's |x| is smoothed and the smoothing tightened in steps (continuation); the true
value is reported.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import solve_triangular
from scipy.optimize import LinearConstraint, NonlinearConstraint, minimize

from ikbench.arm import torque_rms_of
from ikbench.errors import InputError
from ikbench.evaluation import BudgetExhausted, Evaluations
from ikbench.problem import Problem
from ikbench.trajectory import EvaluationGrid, evaluation_grid

if TYPE_CHECKING:
    from ikbench.robot import AnyArm


class Transcription:
    """The transcribed problem on any arm of n joints: x = samples q_1..q_{N-1} flattened ``(n (N - 1),)``."""

    def __init__(self, arm: AnyArm, problem: Problem, counter: Evaluations | None = None) -> None:
        self.arm, self.problem, self.joints = arm, problem, arm.joints
        self.counter = counter if counter is not None else Evaluations()  # every objective() is claimed from it
        self.energy_kind = problem.energy_kind
        self.start = np.asarray(problem.start, dtype=float)
        self.target = np.asarray(problem.target, dtype=float)
        self.grid: EvaluationGrid = evaluation_grid(
            problem.samples, problem.duration, problem.boundary, problem.quadrature
        )
        self.lower = np.tile(arm.lower, problem.samples - 1)
        self.upper = np.tile(arm.upper, problem.samples - 1)
        self.last_x: np.ndarray | None = None  # the point objective() scored last
        # the reach constraint in the directions the effector moves in (a planar chain's plane): a row whose
        # Jacobian is zero everywhere would make SLSQP's subproblem singular
        self.rows = np.arange(3) if arm.closed_form else arm.moving_directions  # type: ignore[union-attr]
        if len(self.rows) < 3:
            fixed = np.setdiff1d(np.arange(3), self.rows)
            off = np.abs(arm.effector(self.start)[fixed] - self.target[fixed])
            if off.max() > 1e-9:
                raise InputError(
                    f"target {list(problem.target)} m is off the plane the effector of {arm.name} moves in"
                )

    @property
    def evaluations(self) -> int:
        """Trajectories its counter holds (a value with its gradient counts as one)."""
        return self.counter.spent

    # -- layout -------------------------------------------------------------------
    def samples_of(self, x: np.ndarray) -> np.ndarray:
        """The samples ``(..., N, n)`` of decision vectors ``(..., n (N - 1))``."""
        x = np.asarray(x, dtype=float)
        body = x.reshape(*x.shape[:-1], self.problem.samples - 1, self.joints)
        head = np.broadcast_to(self.start, (*x.shape[:-1], 1, self.joints))
        return np.concatenate([head, body], axis=-2)

    def x_of(self, samples: np.ndarray) -> np.ndarray:
        """Decision vectors of samples ``(..., N, 4)`` (the first sample dropped)."""
        return np.asarray(samples)[..., 1:, :].reshape(*np.shape(samples)[:-2], -1)

    def on_grid(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd on the evaluation grid of samples ``(..., N, 4)``."""
        return self.grid.apply(samples)

    # -- figures --------------------------------------------------------------------
    def energies(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Simple energy and torque RMS (N m) on the grid of samples ``(..., N, 4)`` (batched)."""
        q, qd, qdd = self.on_grid(samples)
        tau = self.arm.torques_unchecked(q, qd, qdd)
        return self.arm.simple_energy_unchecked(q, qd), torque_rms_of(tau, self.grid.weights)

    def energy(self, samples: np.ndarray) -> np.ndarray:
        """The problem's energy of samples ``(..., N, 4)``."""
        return self.energy_kind.value(self.arm, *self.on_grid(samples), self.grid.weights)

    def error(self, samples: np.ndarray) -> np.ndarray:
        """e (m^2) of samples ``(..., N, 4)``."""
        d = self.arm.effector(samples[..., -1, :]) - self.target
        return (d * d).sum(-1)

    # -- objective and constraint with exact gradients ------------------------------
    def _chain(self, gq: np.ndarray, gqd: np.ndarray, gqdd: np.ndarray | None) -> np.ndarray:
        """Gradient in x from gradients in q, qd, qdd at the grid points ``(M, 4)``."""
        return gradient_in_x(self.grid, gq, gqd, gqdd)

    def torque_jacobian(self, samples: np.ndarray) -> np.ndarray:
        """d r / d samples ``(n M, n N)`` of the residuals r = sqrt(w_k) tau_k (tau_RMS^2 = r . r)."""
        g, n = self.grid, self.joints
        q, qd, qdd = (np.broadcast_to(a, (n, *a.shape)) for a in self.on_grid(samples))
        _, pull = self.arm.torques_vjp(q, qd, qdd)
        # the pullbacks of each output's unit vector, the n in one broadcast call: (M, n out, n in)
        units = np.broadcast_to(np.eye(n)[:, None, :], (n, len(g.t), n))
        return residual_jacobian(g, *(np.moveaxis(j, 0, -2) for j in pull(units)))

    def objective(self, x: np.ndarray, width: float | None) -> tuple[float, np.ndarray]:
        """The energy's objective (:meth:`~ikbench.problem.Energy.objective`) and its gradient in x."""
        self.counter.claim(1)  # BudgetExhausted past its budget (or its cap): nothing scored
        self.last_x = x
        q, qd, qdd = self.on_grid(self.samples_of(x))
        value, gradients = self.energy_kind.objective(self.arm, q, qd, qdd, self.grid.weights, width)
        return value, self._chain(*gradients)

    def reach(self, x: np.ndarray) -> np.ndarray:
        """Effector minus target (m) at the last sample (the last n entries of x), ``(3,)``; ``(2,)`` on a
        planar chain, the directions its effector moves in."""
        miss = self.arm.effector_unchecked(np.asarray(x, dtype=float)[-self.joints :]) - self.target
        return miss if len(self.rows) == 3 else miss[self.rows]

    def reach_jacobian(self, x: np.ndarray) -> np.ndarray:
        """d reach / d x ``(3, n (N - 1))``: only the last sample's n angles enter."""
        jac = np.zeros((len(self.rows), len(self.lower)))
        last = np.asarray(x, dtype=float)[-self.joints :]
        jac[:, -self.joints :] = self.arm.effector_jacobian(last)[self.rows]
        return jac


def gradient_in_x(grid: EvaluationGrid, gq: np.ndarray, gqd: np.ndarray, gqdd: np.ndarray | None) -> np.ndarray:
    """The gradient in x (the samples after the start, flattened) of gradients in q, qd, qdd at the grid's
    points ``(M, n)``: through the spline's linear maps from the samples."""
    total = grid.b0.T @ gq + grid.b1.T @ gqd
    if gqdd is not None:
        total = total + grid.b2.T @ gqdd
    return total[1:].ravel()


def residual_jacobian(grid: EvaluationGrid, jq: np.ndarray, jqd: np.ndarray, jqdd: np.ndarray) -> np.ndarray:
    """d r / d samples ``(n M, n N)`` of the residuals r = sqrt(w_k) tau_k, from each grid point's torque
    derivatives in q, qd and qdd ``(M, n out, n in)`` and the spline's linear maps from the samples."""
    m, n = jq.shape[0], jq.shape[1]
    root_w = np.sqrt(grid.weights)[:, None, None, None]
    jac = root_w * (
        np.einsum("kij,kn->kinj", jq, grid.b0)
        + np.einsum("kij,kn->kinj", jqd, grid.b1)
        + np.einsum("kij,kn->kinj", jqdd, grid.b2)
    )
    return jac.reshape(n * m, n * grid.b0.shape[1])


@dataclass
class LocalResult:
    """One start refined by SLSQP."""

    samples: np.ndarray  # (N, 4) rad
    energy: float
    violation: float  # |effector - target| (m)
    success: bool
    iterations: int
    message: str
    evaluations: int = 0  # trajectories it evaluated (a value with its gradient counts as one)


def _preconditioner(tr: Transcription, x0: np.ndarray, scale: float) -> np.ndarray:
    """P ``(n, n)`` such that in y, x = x0 + P y, the Gauss-Newton Hessian of tau_RMS^2 / ``scale``
    at x0 is the identity (up to a relative 1e-6 floor for directions of no curvature).

    SLSQP's quasi-Newton model starts from the identity; the samples' Hessian is dominated by
    the accelerations (the spline's second derivative, ~1 / h^2), so in x it needs ~2x more
    iterations to learn the curvature (measured: 200 -> 90 on the default problem).
    """
    jac = tr.torque_jacobian(tr.samples_of(x0))[:, tr.joints :]  # the start is fixed
    h = 2.0 * (jac.T @ jac) / scale
    h += 1e-6 * float(np.trace(h)) / len(h) * np.eye(len(h))
    upper = np.linalg.cholesky(h).T  # h = upper^T upper
    return solve_triangular(upper, np.eye(len(h)))


# A chain's refinement runs in rounds of this many SLSQP iterations, each preconditioned afresh at the last
# round's point, until one converges or max_iterations are spent: along a hyper-redundant chain's path the
# curvature changes too much for one preconditioner (planar-10, N = 10: 500 iterations end 1.8e-5 m from
# the target at 0.7660 N m; rounds of 150 converge in 470 to 0.7427). The 4-DOF arm's refinements are one
# round (its shipped optima are those).
CHAIN_ROUND = 150
CHAIN_ITERATIONS = 3  # a chain's refinement may take this many times max_iterations, in rounds


def refine(
    tr: Transcription,
    samples0: np.ndarray,
    max_iterations: int = 500,
    tolerance: float = 1e-12,
    epsilon: float | None = None,
    precondition: bool | None = None,
) -> LocalResult:
    """SLSQP from samples ``(N, n)``: least energy subject to exact reach (or to e <= ``epsilon`` m^2,
    the epsilon-constraint of a front), within the limits; on a chain, the torque RMS in rounds (:data:`CHAIN_ROUND`).

    A least-squares energy (the torque RMS) is solved in preconditioned variables if
    ``precondition`` (default: on a quadrature grid; :func:`_preconditioner`, the joint limits
    then are linear inequalities); a smoothed one (the simple energy) in the samples themselves,
    once per smoothing width (continuation), each stage from the previous result.
    """
    settings = (tolerance, epsilon, precondition)
    if tr.arm.closed_form or not tr.energy_kind.least_squares:  # rounds renew a preconditioner: none here
        return _one_round(tr, samples0, max_iterations, settings)
    spent, total = 0, CHAIN_ITERATIONS * max_iterations
    while True:
        result = _one_round(tr, samples0, min(CHAIN_ROUND, total - spent), settings)
        stalled = result.iterations == 0 or result.message == "evaluation limit reached"
        spent += result.iterations
        result.iterations = spent
        if result.success or stalled or spent >= total:
            return result
        samples0 = result.samples


def _one_round(
    tr: Transcription, samples0: np.ndarray, max_iterations: int, settings: tuple[float, float | None, bool | None]
) -> LocalResult:
    """One SLSQP solve of :func:`refine` (its tolerance, epsilon and precondition in ``settings``)."""
    tolerance, epsilon, precondition = settings
    kind = tr.energy_kind
    if precondition is None:
        # Measured: half the iterations on a quadrature grid; at the samples the aliased optima's
        # basins are narrow, and the preconditioned path from the coarse optimum that leads to
        # 36.40 on the default rest problem ends at 36.62 instead.
        precondition = tr.problem.quadrature > 0
    precondition = precondition and kind.least_squares
    x0 = np.clip(tr.x_of(samples0), tr.lower, tr.upper)
    iterations, success, message = 0, True, ""
    # The objective is scaled to ~1 at the start.
    if kind.least_squares:
        scale = max(tr.objective(x0, None)[0], 1e-12)
    else:
        scale = max(float(tr.energy(tr.samples_of(x0))), 1e-9)
    widths = kind.widths(scale, tr.arm)
    p = _preconditioner(tr, x0, scale) if precondition else np.eye(len(x0))
    x = x0

    def of(y: np.ndarray) -> np.ndarray:
        return x + p @ y

    if epsilon is None:
        constraint = NonlinearConstraint(
            lambda y: tr.reach(of(y)), 0.0, 0.0, jac=lambda y: tr.reach_jacobian(of(y)) @ p
        )
    else:
        constraint = NonlinearConstraint(
            lambda y: np.array([float(tr.reach(of(y)) @ tr.reach(of(y)))]),
            -np.inf,
            epsilon,
            jac=lambda y: (2.0 * tr.reach(of(y)) @ tr.reach_jacobian(of(y)) @ p)[None, :],
        )

    def scaled(y: np.ndarray, width: float | None) -> tuple[float, np.ndarray]:
        value, grad = tr.objective(of(y), width)
        return value / scale, (grad @ p) / scale

    for width in widths:
        # the limits: bounds in the samples; linear inequalities in preconditioned variables
        limits = LinearConstraint(p, tr.lower - x, tr.upper - x)
        try:
            res = minimize(
                partial(scaled, width=width),
                np.zeros_like(x),
                jac=True,
                method="SLSQP",
                bounds=None if precondition else list(zip(tr.lower - x, tr.upper - x, strict=True)),
                constraints=[constraint, limits] if precondition else [constraint],
                options={"maxiter": max_iterations, "ftol": tolerance},
            )
        except BudgetExhausted:  # the last point scored stands (a polish keeps it only if it is better)
            assert tr.last_x is not None
            x = np.clip(tr.last_x, tr.lower, tr.upper)
            success, message = False, "evaluation limit reached"
            break
        x = np.clip(of(res.x), tr.lower, tr.upper)
        iterations += int(res.nit)
        success, message = bool(res.success), str(res.message)
    samples = tr.samples_of(x)
    return LocalResult(
        samples=samples,
        energy=float(tr.energy(samples)),
        violation=float(np.linalg.norm(tr.reach(x))),
        success=success,
        iterations=iterations,
        message=message,
    )
