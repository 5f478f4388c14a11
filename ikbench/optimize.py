"""The reference optimum of a problem (``ikbench optimize``): direct transcription + SLSQP, many starts.

Problem: start q_0, target, duration T, N samples, boundary and energy (and the
evaluation grid). Decision variables: the samples q_1..q_{N-1} (q_0 is the start),
joined by the same cubic spline as the CGA; the effector at the target is an equality
constraint (exact reach), the joint limits are bounds, and the energy on the
evaluation grid is the objective.

Gradients are exact. Every energy is a sum over grid points of a pointwise function of
(q, qd, qdd), and q, qd, qdd on the grid are linear in the samples (the matrices of
:class:`~ikbench.trajectory.EvaluationGrid`). So the gradient is the chain rule through
those matrices of pointwise gradients: for the torques, their pullback written by hand
(:meth:`~ikbench.arm.Arm.torques_vjp`), and for the simple energy, of the links' speeds
(:meth:`~ikbench.arm.Arm.speeds_squared_vjp`): one batched reverse pass each, exact to round-off.
The torque RMS is smooth (its square is minimised); the simple energy's |x| is smoothed as
sqrt(x^2 + eps^2) and eps tightened in steps (continuation); the true value is reported.

The problem is multimodal, so the search is global and coarse-to-fine (:data:`SEARCH_PLAN`).
Starts: closed-form IK configurations spread over the redundancy, both elbows and both base
branches, blended from q_0 (linear for ``free``, smoothstep for ``rest``), and as many again
with random smooth detours on top. They are refined on the same problem with fewer samples (6,
and 8: a tenth of the cost per start, basins like the full problem's), and the best distinct
coarse optima, re-sampled, are refined on the full problem; the best feasible result is E*,
and the number of distinct local optima the search met is reported with it. The refinements
can run on worker processes (``workers``), each one a core.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, field
from functools import partial
from typing import NamedTuple

import numpy as np
from scipy.linalg import solve_triangular
from scipy.optimize import LinearConstraint, NonlinearConstraint, minimize
from threadpoolctl import threadpool_limits

from ikbench.arm import Arm
from ikbench.config import DEFAULT_STARTS
from ikbench.inverse import IKSet, ik_set
from ikbench.trajectory import EvaluationGrid, SplineTrajectory, blend, evaluation_grid, time_grid
from ikbench.workers import process_pool

REACH_TOLERANCE_M = 1e-6  # a result counts as feasible within 1 micrometre (e <= 1e-12 m^2)
DETOUR_HARMONICS = 6
_EPS_SCHEDULE = (1e-1, 1e-2, 1e-3, 1e-4, 1e-6)  # simple energy: smoothing of |x|, relative to the scale


@dataclass(frozen=True)
class Problem:
    """What defines one reference optimum (radians, metres, seconds)."""

    start: tuple[float, ...]  # (4,) rad
    target: tuple[float, ...]  # (3,) m
    samples: int = 20
    duration: float = 1.0
    boundary: str = "free"
    energy: str = "simple"
    quadrature: int = 0

    def to_dict(self) -> dict:
        """Every field, JSON-ready (start in degrees, as people read it)."""
        return {
            "start_deg": [float(np.degrees(a)) for a in self.start],
            "target": list(self.target),
            "samples": self.samples,
            "duration": self.duration,
            "boundary": self.boundary,
            "energy": self.energy,
            "quadrature": self.quadrature,
        }


class Transcription:
    """The transcribed problem: x = samples q_1..q_{N-1} flattened ``(4 (N - 1),)``."""

    def __init__(self, arm: Arm, problem: Problem) -> None:
        self.arm, self.problem = arm, problem
        self.start = np.asarray(problem.start, dtype=float)
        self.target = np.asarray(problem.target, dtype=float)
        self.grid: EvaluationGrid = evaluation_grid(
            problem.samples, problem.duration, problem.boundary, problem.quadrature
        )
        self.lower = np.tile(arm.lower, problem.samples - 1)
        self.upper = np.tile(arm.upper, problem.samples - 1)
        self.evaluations = 0  # trajectories scored (a value with its gradient counts as one)

    # -- layout -------------------------------------------------------------------
    def samples_of(self, x: np.ndarray) -> np.ndarray:
        """The samples ``(..., N, 4)`` of decision vectors ``(..., 4 (N - 1))``."""
        x = np.asarray(x, dtype=float)
        body = x.reshape(*x.shape[:-1], self.problem.samples - 1, 4)
        head = np.broadcast_to(self.start, (*x.shape[:-1], 1, 4))
        return np.concatenate([head, body], axis=-2)

    def x_of(self, samples: np.ndarray) -> np.ndarray:
        """Decision vectors of samples ``(..., N, 4)`` (the first sample dropped)."""
        return np.asarray(samples)[..., 1:, :].reshape(*np.shape(samples)[:-2], -1)

    def on_grid(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd on the evaluation grid of samples ``(..., N, 4)``."""
        g = self.grid
        return g.b0 @ samples, g.b1 @ samples, g.b2 @ samples

    # -- figures --------------------------------------------------------------------
    def energies(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Simple energy and torque RMS (N m) on the grid of samples ``(..., N, 4)`` (batched)."""
        q, qd, qdd = self.on_grid(samples)
        return self.arm.simple_energy(q, qd), self.arm.torque_rms(q, qd, qdd, self.grid.weights)

    def energy(self, samples: np.ndarray) -> np.ndarray:
        """The problem's energy of samples ``(..., N, 4)``."""
        simple, rms = self.energies(samples)
        return simple if self.problem.energy == "simple" else rms

    def error(self, samples: np.ndarray) -> np.ndarray:
        """e (m^2) of samples ``(..., N, 4)``."""
        d = self.arm.effector(samples[..., -1, :]) - self.target
        return (d * d).sum(-1)

    # -- objective and constraint with exact gradients ------------------------------
    def _chain(self, gq: np.ndarray, gqd: np.ndarray, gqdd: np.ndarray | None) -> np.ndarray:
        """Gradient in x from gradients in q, qd, qdd at the grid points ``(M, 4)``."""
        g = self.grid
        total = g.b0.T @ gq + g.b1.T @ gqd
        if gqdd is not None:
            total = total + g.b2.T @ gqdd
        return total[1:].ravel()

    def torque_jacobian(self, samples: np.ndarray) -> np.ndarray:
        """d r / d samples ``(4 M, 4 N)`` of the residuals r = sqrt(w_k) tau_k (tau_RMS^2 = r . r)."""
        g = self.grid
        _, pull = self.arm.torques_vjp(*self.on_grid(samples))
        # the pullbacks of each output's unit vector, the four in one broadcast call: (M, 4 out, 4 in)
        units = np.broadcast_to(np.eye(4)[:, None, :], (4, len(g.t), 4))
        jq, jqd, jqdd = (np.moveaxis(j, 0, -2) for j in pull(units))
        root_w = np.sqrt(g.weights)[:, None, None, None]
        jac = root_w * (
            np.einsum("kij,kn->kinj", jq, g.b0)
            + np.einsum("kij,kn->kinj", jqd, g.b1)
            + np.einsum("kij,kn->kinj", jqdd, g.b2)
        )
        return jac.reshape(4 * len(g.t), 4 * self.problem.samples)

    def torque_objective(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """tau_RMS^2 = sum_k w_k |tau_k|^2 (N^2 m^2) and its gradient in x."""
        self.evaluations += 1
        q, qd, qdd = self.on_grid(self.samples_of(x))
        tau, pull = self.arm.torques_vjp(q, qd, qdd)
        w = self.grid.weights
        grad = self._chain(*pull(2.0 * w[:, None] * tau))  # d f / d tau_k = 2 w_k tau_k
        return float(w @ (tau * tau).sum(-1)), grad

    def simple_objective(self, x: np.ndarray, eps: float) -> tuple[float, np.ndarray]:
        """The simple energy with |d| smoothed to sqrt(d^2 + eps^2), and its gradient in x."""
        self.evaluations += 1
        q, qd, _ = self.on_grid(self.samples_of(x))
        arm, m = self.arm, self.arm.masses[1:]
        v2, pull = arm.speeds_squared_vjp(q, qd)  # v2 (M, 3)
        d = np.diff(v2, axis=0)
        root = np.sqrt(d * d + eps * eps)
        slope = m * d / root  # d E / d d, (M-1, 3)
        gv = np.zeros_like(v2)
        gv[:-1] -= slope
        gv[1:] += slope
        return float((m * root).sum()), self._chain(*pull(gv), None)

    def reach(self, x: np.ndarray) -> np.ndarray:
        """Effector minus target (m) at the last sample (the last four entries of x), ``(3,)``."""
        return self.arm._effector(np.asarray(x, dtype=float)[-4:]) - self.target

    def reach_jacobian(self, x: np.ndarray) -> np.ndarray:
        """d reach / d x ``(3, 4 (N - 1))``: only the last sample's four angles enter."""
        jac = np.zeros((3, len(self.lower)))
        jac[:, -4:] = self.arm.effector_jacobian(np.asarray(x, dtype=float)[-4:])
        return jac


@dataclass
class LocalResult:
    """One start refined by SLSQP."""

    samples: np.ndarray  # (N, 4) rad
    energy: float
    violation: float  # |effector - target| (m)
    success: bool
    iterations: int
    message: str


def _preconditioner(tr: Transcription, x0: np.ndarray, scale: float) -> np.ndarray:
    """P ``(n, n)`` such that in y, x = x0 + P y, the Gauss-Newton Hessian of tau_RMS^2 / ``scale``
    at x0 is the identity (up to a relative 1e-6 floor for directions of no curvature).

    SLSQP's quasi-Newton model starts from the identity; the samples' Hessian is dominated by
    the accelerations (the spline's second derivative, ~1 / h^2), so in x it needs ~2x more
    iterations to learn the curvature (measured: 200 -> 90 on the default problem).
    """
    jac = tr.torque_jacobian(tr.samples_of(x0))[:, 4:]
    h = 2.0 * (jac.T @ jac) / scale
    h += 1e-6 * float(np.trace(h)) / len(h) * np.eye(len(h))
    upper = np.linalg.cholesky(h).T  # h = upper^T upper
    return solve_triangular(upper, np.eye(len(h)))


def refine(
    tr: Transcription,
    samples0: np.ndarray,
    max_iterations: int = 500,
    tolerance: float = 1e-12,
    epsilon: float | None = None,
    precondition: bool | None = None,
) -> LocalResult:
    """SLSQP from samples ``(N, 4)``: least energy subject to exact reach (or to e <= ``epsilon`` m^2,
    the epsilon-constraint of a front), within the limits.

    The torque RMS is solved in preconditioned variables if ``precondition`` (default: on a
    quadrature grid; :func:`_preconditioner`, the joint limits then are linear inequalities); the
    simple energy in the samples themselves, once per smoothing width eps of its |x|
    (continuation), each stage from the previous result.
    """
    if precondition is None:
        # Measured: half the iterations on a quadrature grid; at the samples the aliased optima's
        # basins are narrow, and the preconditioned path from the coarse optimum that leads to
        # 36.40 on the default rest problem ends at 36.62 instead.
        precondition = tr.problem.quadrature > 0
    x0 = np.clip(tr.x_of(samples0), tr.lower, tr.upper)
    iterations, success, message = 0, True, ""
    # The objective is scaled to ~1 at the start.
    if tr.problem.energy == "torque-rms":
        scale = max(tr.torque_objective(x0)[0], 1e-12)
        widths: tuple[float | None, ...] = (None,)
        p = _preconditioner(tr, x0, scale) if precondition else np.eye(len(x0))
    else:
        scale = max(float(tr.energy(tr.samples_of(x0))), 1e-9)
        m_total = float(tr.arm.masses[1:].sum())
        widths = tuple(e * scale / m_total for e in _EPS_SCHEDULE)
        p = np.eye(len(x0))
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

    def scaled(y: np.ndarray, eps: float | None) -> tuple[float, np.ndarray]:
        z = of(y)
        value, grad = tr.torque_objective(z) if eps is None else tr.simple_objective(z, eps)
        return value / scale, (grad @ p) / scale

    for eps in widths:
        # the limits: bounds in the samples; linear inequalities in preconditioned variables
        preconditioned = eps is None and precondition
        limits = LinearConstraint(p, tr.lower - x, tr.upper - x)
        res = minimize(
            partial(scaled, eps=eps),
            np.zeros_like(x),
            jac=True,
            method="SLSQP",
            bounds=None if preconditioned else list(zip(tr.lower - x, tr.upper - x, strict=True)),
            constraints=[constraint, limits] if preconditioned else [constraint],
            options={"maxiter": max_iterations, "ftol": tolerance},
        )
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


FRONT_EPSILONS = tuple(10.0 ** np.arange(-8.0, 0.5, 1.0))  # m^2: e bounds of the reference front


def reference_front(arm: Arm, optimum: Optimum, epsilons: tuple[float, ...] = FRONT_EPSILONS) -> list[dict[str, float]]:
    """The error-energy front by the epsilon-constraint method: least energy subject to e <= epsilon.

    Each epsilon, from the smallest, starts from the previous one's result (the first from
    the exact-reach optimum, feasible for all); returns ``{"epsilon", "error", "energy"}`` for each.
    """
    tr = Transcription(arm, optimum.problem)
    samples = optimum.samples
    out: list[dict[str, float]] = []
    for epsilon in (float(e) for e in sorted(epsilons)):
        result = refine(tr, samples, epsilon=epsilon)
        error = float(tr.error(result.samples))
        if error <= epsilon * (1 + 1e-6) and result.energy <= (out[-1]["energy"] if out else np.inf) + 1e-9:
            samples = result.samples
            out.append({"epsilon": epsilon, "error": error, "energy": result.energy})
        else:  # did not improve on the tighter bound's point, which is feasible here too
            previous = out[-1] if out else {"error": optimum.error, "energy": optimum.energy}
            out.append({"epsilon": epsilon, "error": previous["error"], "energy": previous["energy"]})
    return out


def spread(ik: IKSet, count: int) -> np.ndarray:
    """Indices of ``count`` configurations spread over an IK set (every branch and elbow, phi evenly)."""
    if len(ik.q) == 0 or count <= 0:
        return np.empty(0, int)
    groups = [np.flatnonzero((ik.branch == b) & (ik.elbow == e)) for b in (0, 1) for e in (1.0, -1.0)]
    groups = [g for g in groups if len(g)]
    per = max(1, count // len(groups))
    picks = [g[np.linspace(0, len(g) - 1, min(per, len(g))).round().astype(int)] for g in groups]
    return np.unique(np.concatenate(picks))[:count] if count < sum(map(len, picks)) else np.concatenate(picks)


def start_set(tr: Transcription, ik: IKSet, count: int, rng: np.random.Generator) -> np.ndarray:
    """Initial samples ``(K, N, 4)``: IK blends spread over the redundancy, then blends with random detours."""
    t = time_grid(tr.problem.samples, tr.problem.duration)
    n_blend = max(1, count // 2)
    blends = blend(tr.start, ik.q[spread(ik, n_blend)], t, tr.problem.boundary)
    extra = count - len(blends)
    if extra <= 0:
        return blends[:count]
    finals = ik.q[rng.integers(0, len(ik.q), extra)]
    base = blend(tr.start, finals, t, tr.problem.boundary)
    s = (t - t[0]) / (t[-1] - t[0])
    # smooth detours that vanish at both ends: sum_k A_k sin(k pi s), A_k ~ N(0, 1 rad) / k, k = 1..6
    k = np.arange(1, DETOUR_HARMONICS + 1)
    amplitude = rng.normal(0.0, 1.0, (extra, len(k), 4)) / k[None, :, None]
    detour = np.einsum("nk,ekj->enj", np.sin(np.pi * np.outer(s, k)), amplitude)
    starts = np.clip(base + detour, tr.arm.lower, tr.arm.upper)
    starts[:, 0] = tr.start
    starts[:, -1] = finals
    return np.concatenate([blends, starts])


@dataclass
class Baseline:
    """The trivial baseline: the best IK configuration reached by joint-space interpolation."""

    samples: np.ndarray
    energy: float
    simple_energy: float
    torque_rms: float
    error: float

    def to_dict(self) -> dict:
        return {
            "energy": self.energy,
            "simple_energy": self.simple_energy,
            "torque_rms": self.torque_rms,
            "error": self.error,
            "distance_mm": float(np.sqrt(self.error) * 1000.0),
        }


def baseline(tr: Transcription, ik: IKSet) -> Baseline:
    """Every IK configuration blended from the start (one batched call); the least energy wins."""
    t = time_grid(tr.problem.samples, tr.problem.duration)
    candidates = blend(tr.start, ik.q, t, tr.problem.boundary)
    simple, rms = tr.energies(candidates)
    energy = simple if tr.problem.energy == "simple" else rms
    k = int(np.argmin(energy))
    return Baseline(candidates[k], float(energy[k]), float(simple[k]), float(rms[k]), float(tr.error(candidates[k])))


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
    starts: int  # refinements run: the coarse phases' and the full problem's
    local_optima: int  # distinct feasible local optima, summed over the resolutions
    iterations: int
    evaluations: int
    elapsed_s: float
    baseline: Baseline
    energies: list[float] = field(default_factory=list)  # every start's result (feasible ones), sorted
    interrupted: bool = False  # the search was stopped before its last start

    @property
    def trajectory(self) -> SplineTrajectory:
        return SplineTrajectory(self.samples, self.problem.duration, self.problem.boundary)

    def search(self) -> dict:
        """How it was searched and how closely it meets the reach constraint (JSON-ready)."""
        return {
            "constraint_violation": self.constraint_violation,
            "starts": self.starts,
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


# The search: at each coarse resolution (samples), ``fraction`` x ``starts`` starts refined and the
# ``top`` best distinct optima re-sampled (same spline) as starts of the full problem. Measured on the
# ten torque-RMS problems of docs/solution-quality.md: every one of them reaches the best value
# known (from 96 full-resolution starts, or better), where one resolution alone misses some
# (6 samples: the default free problem at the samples; 8: the default rest problem at the samples).
SEARCH_PLAN: tuple[tuple[int, float, int], ...] = ((6, 1.0, 4), (8, 1.0 / 3.0, 2))
COARSE_ITERATIONS = 150  # SLSQP iterations of a coarse refinement (measured: 100 loses a basin, 150 does not)
COARSE_TOLERANCE = 1e-12  # SLSQP's ftol in the coarse phases
# The coarse phases run unpreconditioned: their basins are the ones measured above (preconditioned,
# SLSQP takes other paths and two of the ten problems end in worse basins).
COARSE_PRECONDITION = False


@dataclass(frozen=True)
class Phase:
    """One coarse resolution of the search: ``count`` starts on ``samples`` samples, ``top`` kept."""

    samples: int
    count: int
    top: int


def search_plan(problem: Problem, starts: int) -> list[Phase]:
    """The coarse phases for ``starts`` (a resolution not coarser than the problem is the problem's own)."""
    return [Phase(min(n, problem.samples), max(1, round(fraction * starts)), top) for n, fraction, top in SEARCH_PLAN]


def search_size(problem: Problem, starts: int) -> int:
    """The most refinements :func:`optimize` runs (coarse starts and full-resolution refinements)."""
    return sum(p.count + p.top for p in search_plan(problem, starts))


_WORKER_TRANSCRIPTIONS: dict[Problem, Transcription] = {}
_WORKER_ARM: list[Arm] = []


def _worker_setup(xml: str) -> None:
    _WORKER_ARM[:] = [Arm.from_xml(xml)]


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
        return result, tr.evaluations - before


def _refine_task(job: Job) -> tuple[LocalResult, int]:
    """One refinement in a worker process."""
    tr = _WORKER_TRANSCRIPTIONS.get(job.problem)
    if tr is None:
        tr = _WORKER_TRANSCRIPTIONS[job.problem] = Transcription(_WORKER_ARM[0], job.problem)
    return job.run(tr)


class _Refiner:
    """Runs refinements in this process (``workers`` 1) or on a pool of worker processes; jobs added
    by a result run before those still waiting (a phase's full-problem refinements as soon as it ends)."""

    def __init__(self, arm: Arm, workers: int) -> None:
        self.arm, self.workers = arm, workers
        self.pool = process_pool(workers, _worker_setup, arm.xml) if workers > 1 else None
        self.local: dict[Problem, Transcription] = {}
        self.evaluations = 0
        self.interrupted = False

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)

    def _finished(
        self,
        j: int,
        result: LocalResult,
        cost: int,
        out: list[LocalResult | None],
        queue: list[tuple[int, Job]],
        on_result: Callable[[int, LocalResult], list[Job]],
    ) -> None:
        """Job ``j`` is done: keep its result, count its evaluations, queue the jobs it adds first."""
        out[j] = result
        self.evaluations += cost
        extras = on_result(j, result)
        queue[:0] = [(len(out) + k, extra) for k, extra in enumerate(extras)]
        out.extend([None] * len(extras))

    def run(
        self,
        jobs: list[Job],
        on_result: Callable[[int, LocalResult], list[Job]],
        should_stop: Callable[[], bool] | None,
    ) -> list[LocalResult | None]:
        """Refine every job; ``on_result(j, result)`` sees each as it ends and returns jobs to
        add (numbered on from the last). Returns the results by job number.

        Once ``should_stop()`` is true no job starts any more (those not run are None).
        """
        out: list[LocalResult | None] = [None] * len(jobs)
        if self.pool is None:
            queue = list(enumerate(jobs))
            while queue and not self.interrupted:
                j, job = queue.pop(0)
                tr = self.local.get(job.problem)
                if tr is None:
                    tr = self.local[job.problem] = Transcription(self.arm, job.problem)
                result, cost = job.run(tr)
                self._finished(j, result, cost, out, queue, on_result)
                if should_stop is not None and should_stop():
                    self.interrupted = True
            return out
        # Jobs are handed out as workers free up (a few queued ahead), so that added jobs can go first.
        waiting = list(enumerate(jobs))
        pending: dict[Future, int] = {}
        while waiting or pending:
            while waiting and len(pending) < 2 * self.workers and not self.interrupted:
                j, job = waiting.pop(0)
                pending[self.pool.submit(_refine_task, job)] = j
            if not pending:
                break
            finished, _ = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
            for future in finished:
                result, cost = future.result()
                self._finished(pending.pop(future), result, cost, out, waiting, on_result)
            if should_stop is not None and should_stop():
                self.interrupted = True
                waiting.clear()
        return out


def _distinct_best(results: list[LocalResult], top: int) -> list[LocalResult]:
    """The ``top`` best feasible results of distinct energy (relative 1e-4)."""
    chosen: list[LocalResult] = []
    for r in sorted((r for r in results if r.violation <= REACH_TOLERANCE_M), key=lambda r: r.energy):
        if all(abs(r.energy - c.energy) > 1e-4 * max(c.energy, 1e-12) for c in chosen):
            chosen.append(r)
        if len(chosen) == top:
            break
    return chosen


def optimize(
    arm: Arm,
    problem: Problem,
    starts: int = DEFAULT_STARTS,
    seed: int = 0,
    on_start: Callable[[int, LocalResult], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    workers: int = 1,
) -> Optimum:
    """The reference optimum E* of ``problem``: the best of its SLSQP refinements.

    A coarse-to-fine search (:data:`SEARCH_PLAN`): at each coarse resolution, starts from
    :func:`start_set` (``starts`` of them at the first) are refined on the coarse problem, and
    the best distinct coarse optima, re-sampled, are refined on the full problem. The coarse
    problems are a tenth of the cost per start and keep the full problem's basins, so many
    more starts fit. ``workers`` > 1 runs the refinements on that many processes.
    ``on_start(i, result)`` sees each refinement (coarse ones too; ``result.samples`` tells
    the resolution); ``should_stop`` is asked after each and ends the search early (the best
    so far is returned).
    """
    t0 = time.perf_counter()
    tr = Transcription(arm, problem)
    ik = ik_set(arm, tr.target, tr.start[0])
    if len(ik.q) == 0:
        raise ValueError(f"no configuration within the joint limits reaches the target {list(problem.target)}")
    base = baseline(tr, ik)
    plan = search_plan(problem, starts)
    jobs: list[Job] = []
    phase_of: list[int] = []
    # The finer coarse phase first: its optima go on to the full problem while the other runs.
    for i in reversed(range(len(plan))):
        coarse = Problem(**{**problem.__dict__, "samples": plan[i].samples})
        for s0 in start_set(Transcription(arm, coarse), ik, plan[i].count, np.random.default_rng([seed, 1, i])):
            jobs.append(Job(coarse, s0, COARSE_ITERATIONS, COARSE_TOLERANCE, COARSE_PRECONDITION))
            phase_of.append(i)
    by_phase: list[list[LocalResult]] = [[] for _ in plan]
    t = time_grid(problem.samples, problem.duration)
    counter = [0]

    def seen(j: int, result: LocalResult) -> list[Job]:
        """Log a result; when a coarse phase is complete, its best distinct optima as full-problem jobs."""
        if on_start is not None:
            on_start(counter[0], result)
        counter[0] += 1
        if j >= len(phase_of):
            return []
        i = phase_of[j]
        by_phase[i].append(result)
        if len(by_phase[i]) < plan[i].count:
            return []
        return [
            Job(
                problem,
                SplineTrajectory(r.samples, problem.duration, problem.boundary).evaluate(t)[0],
                500,
                1e-12,
                None,
            )
            for r in _distinct_best(by_phase[i], plan[i].top)
        ]

    refiner = _Refiner(arm, workers)
    # One BLAS thread: the matrices are small (measured: no gain from more), and idle BLAS threads
    # spin on the cores that worker processes, or other runs, need.
    blas = threadpool_limits(1)
    try:
        every = refiner.run(jobs, seen, should_stop)
    finally:
        refiner.close()
        blas.restore_original_limits()
    coarse_optima = sum(distinct([r.energy for r in mine if r.violation <= REACH_TOLERANCE_M]) for mine in by_phase)
    results = [r for r in every[len(jobs) :] if r is not None]
    coarse_results = [r for r in every[: len(jobs)] if r is not None]
    if not results:  # stopped before any full-resolution refinement: the baseline, unrefined
        results = [LocalResult(base.samples, base.energy, float(np.sqrt(base.error)), False, 0, "search stopped early")]
    feasible = [r for r in results if r.violation <= REACH_TOLERANCE_M]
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
        starts=counter[0],
        local_optima=coarse_optima + distinct([r.energy for r in feasible]),
        iterations=sum(r.iterations for r in [*results, *coarse_results]),
        evaluations=refiner.evaluations + tr.evaluations,
        elapsed_s=time.perf_counter() - t0,
        baseline=base,
        energies=sorted(r.energy for r in feasible),
        interrupted=refiner.interrupted,
    )
