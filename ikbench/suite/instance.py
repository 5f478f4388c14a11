"""One instance of the suite as an optimiser sees it: a vectorised objective on a box, a budget, E*.

Three formulations of the same instance (the same problem, the same E*):

- ``exact``: box bounds only. x = the interior samples q_1..q_{N-2} (rad) and one gene u in [0, 1]
  that places the final sample on the target's IK set (:class:`~ikbench.encoding.SplineEncoding`
  with exact reach), so every x reaches the target and f(x) is the torque RMS (N m). Any
  box-constrained black-box optimiser applies as it is. Outside the box, f is f of the nearest
  point in it.
- ``constrained``: x = the samples q_1..q_{N-1} (rad, within the joint limits), f(x) the torque RMS
  and the reach an equality constraint c(x) = effector - target = 0 (m), with f's gradient
  (:meth:`Instance.gradient`) and c's Jacobian (:meth:`Instance.constraint_jacobian`), for SLSQP,
  IPOPT or a constrained evolutionary algorithm.
- ``report``: the report's penalty fitness (21) with (22), lambda = 0.001, over the CGA's genome as
  a box vector (the interior samples and theta_2..theta_4 of the final sample).

Every call counts its rows against the budget (default the report's 15,300 evaluations; a call
past it raises :class:`BudgetExhausted` and evaluates nothing). The instance keeps the best
*reaching* point so far (within 1 micrometre of the target for ``exact`` and ``constrained``,
1 mm for ``report``) and its precision f / E* - 1. A gradient, a constraint or a Jacobian costs
what an evaluation costs: nothing at a point of the last evaluated batch (that evaluation computed
what they need; a value and its gradient together cost one, as reverse-mode differentiation gives
both), one evaluation at any other point (after which the other derivatives there are paid for), and
refused there once the budget is spent.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ikbench.encoding import Encoding, SplineEncoding
from ikbench.errors import InputError
from ikbench.evaluation import (
    REPORT_BUDGET,
    Anytime,
    BudgetExhausted,
    EvaluatedProblem,
    Evaluations,
    Improvement,
    Interrupted,
    Observer,
    check_budget,
)
from ikbench.fitness import Objective, Scores
from ikbench.inverse import ik_solutions
from ikbench.problem import FEASIBLE_M, REACHED_M
from ikbench.robot import load_arm
from ikbench.suite.instances import CHAIN_SUITE, InstanceSpec, optimum, spec
from ikbench.suite.record import write_instance_log
from ikbench.summary import RunSummary
from ikbench.trajectory import blend, evaluation_nodes, time_grid

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

FORMULATIONS = ("exact", "constrained", "report")
CHUNK_ROWS = 4096  # rows evaluated at once: a large batch's memory stays bounded
PAID_ROWS = 4096  # of the last batch, the points whose derivatives are then free
REPORT_LAMBDA = 0.001  # the report's default weight of the energy in (21)
REACH_TOLERANCE_M = {"exact": FEASIBLE_M, "constrained": FEASIBLE_M, "report": REACHED_M}


def formulation_on(formulation: str, spec: InstanceSpec) -> str:
    """The formulation a contender of ``formulation`` solves on ``spec``: a box-bounded contender's exact
    reach is the 4-DOF arm's closed form, so on a chain it solves the report's penalty formulation."""
    return "report" if formulation == "exact" and spec.suite == CHAIN_SUITE else formulation


def beats_optimum(energy: float | None, known: float | None, formulation: str) -> bool:
    """Whether ``energy`` (N m), reached in ``formulation``, is a new best known below the shipped E*
    ``known``: only where reaching is held to 1 micrometre (E* is an upper bound on the optimum; the
    report formulation's 1 mm allows less energy than the problem does)."""
    if energy is None or not known:
        return False
    return REACH_TOLERANCE_M[formulation] <= FEASIBLE_M and energy < known * (1.0 - 1e-9)


class Instance:
    """One suite instance in one formulation: call it on a batch ``X`` ``(P, d)`` for f ``(P,)``."""

    def __init__(
        self,
        key: str | int | InstanceSpec = 0,
        formulation: str = "exact",
        budget: int = REPORT_BUDGET,
        arm: AnyArm | None = None,
    ) -> None:
        if formulation not in FORMULATIONS:
            raise InputError(f"formulation must be one of {', '.join(FORMULATIONS)}, got {formulation!r}")
        self.counter = Evaluations(check_budget(budget))  # every evaluation, claimed atomically (threads share it)
        self._paid: set[bytes] = set()  # the points whose derivatives are paid for (the last batch's)
        self.anytime = Anytime()
        self.spec = key if isinstance(key, InstanceSpec) else spec(key)
        self.formulation = formulation
        self.arm = arm or load_arm(self.spec.model)
        if formulation == "exact" and not self.arm.closed_form:
            raise InputError(
                f"instance {self.spec.id} is on {self.arm.name}: its formulations are constrained and report "
                "(exact reach by one gene is the 4-DOF arm's closed-form IK set)"
            )
        self.problem = self.spec.problem()
        self.optimum: float | None = optimum(self.spec.id)  # E*, N m (None: not shipped)
        self.target = np.asarray(self.problem.target, dtype=float)
        self.tolerance = REACH_TOLERANCE_M[formulation]
        p = self.problem
        self._weights = evaluation_nodes(p.samples, p.duration, p.quadrature)[1]
        reach = "exact" if formulation != "report" and self.arm.closed_form else "penalty"
        self.encoding = SplineEncoding(p, self.arm, reach)  # x <-> genome
        if formulation == "constrained":
            from ikbench.optimize import Transcription

            self._tr = Transcription(self.arm, p)
            self.lower, self.upper = self._tr.lower.copy(), self._tr.upper.copy()
            self.x0 = self._tr.x_of(self._reaching_samples())
        else:
            self.lower, self.upper = self.encoding.box()
            self.x0 = np.clip(self.encoding.middle_vector(), self.lower, self.upper)
        if formulation == "report":  # the exact formulation's middle, which reaches: x0 reaches in every formulation
            if self.arm.closed_form:
                exact = Instance(self.spec, "exact", 1, self.arm)
                self.x0 = np.clip(self.x_of(exact.samples_of(exact.x0)[None])[0], self.lower, self.upper)
            else:
                self.x0 = np.clip(self.x_of(self._reaching_samples()[None])[0], self.lower, self.upper)
        self.objective = Objective("mse", p.energy, REPORT_LAMBDA, self.target, grid_weights=self._weights)  # f

    def _reaching_samples(self) -> np.ndarray:
        """Samples ``(N, n)`` that reach: the start blended to the middle of the target's IK set (4-DOF arm) or
        to its numerical IK solution nearest the start (a chain)."""
        p = self.problem
        if self.arm.closed_form:
            assert self.encoding.reach_map is not None  # the exact encoding's: the start ends on the IK set
            final = self.encoding.reach_map.final(np.array([0.5]))
        else:
            final = ik_solutions(self.arm, self.target, np.asarray(p.start)).q[:1]
        return blend(np.asarray(p.start, dtype=float), final, time_grid(p.samples, p.duration), p.boundary)[0]

    # -- what an optimiser reads ---------------------------------------------------------
    @property
    def id(self) -> str:
        """The instance's id in its suite (``ikb-phys-1/00``)."""
        return self.spec.id

    @property
    def dimension(self) -> int:
        """d, the length of x."""
        return len(self.lower)

    @property
    def budget(self) -> int:
        """The evaluations this instance allows."""
        assert self.counter.budget is not None
        return self.counter.budget

    @property
    def evaluations(self) -> int:
        """Evaluations spent."""
        return self.counter.spent

    @property
    def remaining(self) -> int:
        """Evaluations left in the budget."""
        return self.budget - self.evaluations

    @property
    def improvements(self) -> list[Improvement]:
        """The anytime record: each evaluation at which the best reaching point improved."""
        return self.anytime.improvements

    @property
    def calls(self) -> int:
        """Batches evaluated."""
        return self.anytime.calls

    @property
    def best_energy(self) -> float:
        """The least torque RMS (N m) of a reaching point so far (inf: none yet)."""
        return self.improvements[-1].energy if self.improvements else math.inf

    @property
    def best_x(self) -> np.ndarray | None:
        """The best reaching point so far, ``(d,)`` (None: none yet)."""
        return self.improvements[-1].x.copy() if self.improvements else None

    def precision(self, energy: float | None = None) -> float:
        """f / E* - 1 of ``energy`` (default: the best so far); negative: better than the best known."""
        if self.optimum is None:
            raise InputError(f"instance {self.id} has no shipped optimum (run ikbench suite verify)")
        e = self.best_energy if energy is None else energy
        return e / self.optimum - 1.0

    @property
    def new_best_known(self) -> bool:
        """Whether the best so far beats the shipped E* (reaching to 1 micrometre: E* is an upper bound)."""
        return bool(self.improvements) and beats_optimum(self.best_energy, self.optimum, self.formulation)

    # -- evaluation ----------------------------------------------------------------------
    def checked(self, X: ArrayLike) -> np.ndarray:
        """``X`` as a batch ``(P, d)`` of finite points (ValueError naming its shape otherwise); nothing counted."""
        x = np.asarray(X, dtype=float)
        single = x.ndim == 1
        x = np.atleast_2d(x)
        if x.ndim != 2 or x.shape[1] != self.dimension:
            raise ValueError(f"X must be (P, {self.dimension}) or ({self.dimension},), got shape {np.shape(X)}")
        if not np.isfinite(x).all():
            raise ValueError("X has NaN or infinite entries")
        return x[0:1] if single else x

    def _claim(self, rows: int) -> int:
        """The evaluations spent before a batch of ``rows``, counted (BudgetExhausted: nothing counted)."""
        try:
            return self.counter.claim(rows)
        except Interrupted:
            raise
        except BudgetExhausted:
            raise BudgetExhausted(
                f"{self.id}: {rows} evaluations asked, {self.remaining} left of the budget of {self.budget}"
            ) from None

    def _energies(self, x: np.ndarray, distances: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """f, the torque RMS and (if ``distances``, or where reaching is not by construction) the distance to
        the target (m) of a checked batch. The encodings' repair clips to the box."""
        if self.formulation == "constrained":
            samples = self._tr.samples_of(x)
            q, qd, qdd = self._tr.on_grid(samples)
            energy = self.objective.energy_of(self.arm, q, qd, qdd)
            return energy, energy, np.sqrt(self._tr.error(samples))
        genomes = self.encoding.from_vectors(x)
        final = self.encoding.final(genomes)
        if self.formulation == "exact":
            energy = self.objective.energy_of(self.arm, *self.encoding.trajectories(genomes))
            distance = np.sqrt(self.objective.error_of(self.arm, final)) if distances else None
            return energy, energy, distance
        scores = self.objective.evaluate(self.arm, final, *self.encoding.trajectories(genomes))
        return scores.fitness, scores.energy, np.sqrt(scores.error)

    def _score(self, X: ArrayLike, distances: bool) -> tuple[np.ndarray, np.ndarray | None]:
        x = self.checked(X)
        first = self._claim(len(x))
        parts = [self._energies(x[k : k + CHUNK_ROWS], distances) for k in range(0, len(x), CHUNK_ROWS)]
        f, energy = np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
        distance = None if parts[0][2] is None else np.concatenate([p[2] for p in parts if p[2] is not None])
        # exact: every point reaches by construction (to round-off)
        ok = np.ones(len(x), dtype=bool) if distance is None else distance <= self.tolerance
        if self.formulation == "constrained":
            ok &= ((x >= self.lower - 1e-9) & (x <= self.upper + 1e-9)).all(axis=1)
        self.anytime.offer(first, x, f, energy, ok)
        if self.formulation == "constrained":  # what a derivative at these points needs was computed here
            self._paid = {row.tobytes() for row in x[:PAID_ROWS]}
        return f, distance

    def evaluate(self, X: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """f ``(P,)`` and the distance of each point's effector to the target ``(P,)`` (m), counted."""
        f, distance = self._score(X, distances=True)
        assert distance is not None
        return f, distance

    def __call__(self, X: ArrayLike) -> np.ndarray | float:
        """f of a batch ``(P, d)`` -> ``(P,)``, or of one point ``(d,)`` -> a float."""
        f, _ = self._score(X, distances=False)
        return float(f[0]) if np.ndim(X) == 1 else f

    def x_of(self, samples: np.ndarray) -> np.ndarray:
        """The points ``(K, d)`` of trajectories' samples ``(K, N, 4)`` rad (their first sample the start)."""
        samples = np.asarray(samples, dtype=float).reshape(-1, self.problem.samples, self.arm.joints)
        if self.formulation == "constrained":
            return self._tr.x_of(samples)
        return self.encoding.to_vectors(np.stack([self.encoding.genome_of(one) for one in samples]))

    def evaluated(self, objective: Objective, encoding: Encoding) -> EvaluatedProblem:
        """This instance's problem as an algorithm of ikbench evaluates it (its own ``objective`` over
        ``encoding``'s genomes): every evaluation claimed from this instance's counter and recorded in its
        anytime record as a point of this formulation, exactly as a call would be."""
        exact = getattr(encoding, "exact", None)
        if not isinstance(encoding, SplineEncoding) or exact != (self.formulation == "exact"):
            raise InputError(f"{type(encoding).__name__} (exact reach {exact}) does not solve {self.formulation!r}")
        problem = EvaluatedProblem(self.arm, self.problem, objective, encoding, self.counter)
        return problem.attach(_Recorder(self, encoding))

    # -- the constrained formulation's derivatives ---------------------------------------
    def _constrained(self, what: str) -> None:
        if self.formulation != "constrained":
            raise InputError(f"{what} is the constrained formulation's; this instance is {self.formulation!r}")

    def _paid_point(self, x: ArrayLike, what: str) -> np.ndarray:
        """One checked point ``(d,)`` for a derivative or a constraint, paid for: free at a point of the last
        evaluated batch or the last paid point (the evaluation computed what it needs), else one evaluation
        claimed (BudgetExhausted once the budget is spent)."""
        self._constrained(what)
        x = np.asarray(x, dtype=float)
        if x.shape != (self.dimension,):
            raise ValueError(f"{what}: x must be one point ({self.dimension},), got shape {x.shape}")
        if not np.isfinite(x).all():
            raise ValueError(f"{what}: x has NaN or infinite entries")
        key = x.tobytes()
        if key not in self._paid:
            if self.counter.exhausted:
                raise BudgetExhausted(f"{self.id}: {what} at a new point asked after the budget of {self.budget}")
            self._claim(1)
            self._paid = {key}
        return x

    def gradient(self, x: ArrayLike) -> np.ndarray:
        """df/dx ``(d,)`` of the torque RMS at one point: free at a point of the last evaluated batch, else
        one evaluation (a value and its gradient together cost one, as reverse-mode differentiation gives)."""
        x = self._paid_point(x, "gradient")
        square, grad = self._tr.objective(x, None)  # of tau_RMS^2
        return grad / (2.0 * math.sqrt(max(square, 1e-300)))

    def constraint(self, x: ArrayLike) -> np.ndarray:
        """c(x) = effector - target ``(3,)`` m at the final sample (0 when reached); paid as :meth:`gradient`."""
        return self._tr.reach(self._paid_point(x, "constraint"))

    def constraint_jacobian(self, x: ArrayLike) -> np.ndarray:
        """dc/dx ``(3, d)``; paid as :meth:`gradient`."""
        return self._tr.reach_jacobian(self._paid_point(x, "constraint_jacobian"))

    # -- the result ----------------------------------------------------------------------
    def samples_of(self, x: np.ndarray) -> np.ndarray:
        """The trajectory's samples ``(N, 4)`` rad of one point."""
        x = np.asarray(x, dtype=float)[None]
        if self.formulation == "constrained":
            return self._tr.samples_of(x)[0]
        return self.encoding.sample_rows(self.encoding.from_vectors(x))[0]

    def trace(self) -> list[tuple[int, float]]:
        """The anytime record: (evaluations, best torque RMS) at each improvement."""
        return [(m.evaluations, m.energy) for m in self.improvements]

    def write_log(self, out_dir: str | Path, optimizer: str, seed: int = 0) -> RunSummary:
        """The run's ``run.mcap`` in ``out_dir`` (as evolve writes it: config, history, result, playback),
        so ``ikbench validate`` checks the best point in MuJoCo; the summary."""
        return write_instance_log(self, out_dir, optimizer, seed)


class _Recorder(Observer):
    """Offers each batch an ikbench algorithm evaluates on an instance to the instance's anytime record."""

    def __init__(self, instance: Instance, encoding: SplineEncoding) -> None:
        self.instance, self.encoding = instance, encoding

    def evaluated(self, first: int, genomes: np.ndarray, scores: Scores) -> None:
        inst = self.instance
        x = self.encoding.to_vectors(genomes)
        reached = np.ones(len(x), dtype=bool) if inst.formulation == "exact" else scores.error <= inst.tolerance**2
        f = scores.energy if inst.formulation == "exact" else scores.fitness
        inst.anytime.offer(first, x, f, scores.energy, reached)
