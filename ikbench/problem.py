"""What is solved: the problem of one run, the energies it can minimise, and what "reached" means.

A :class:`Problem` is the start configuration, the target, the trajectory's time grid
(samples, duration), its boundary conditions, the energy and the evaluation grid. It is
what the reference optimum E* is the optimum of (:mod:`ikbench.optimize`), what a run is
graded on (:mod:`ikbench.grading`), and what a sweep's cells share.

The two energies are objects (:data:`ENERGIES`), not strings to switch on: each gives its
value on an evaluation grid, the objective the gradient optimiser minimises with its
pullback, and the summary field that reports it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ikbench.arm import torque_rms_of
from ikbench.errors import InputError

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

REACHED_M = 1e-3  # a result this close to the target reaches it (grading's "comparable", NSGA-II's pick)
FEASIBLE_M = 1e-6  # the reference optimiser's feasibility: the effector within 1 micrometre (e <= 1e-12 m^2)


def distance_mm(error: float) -> float:
    """The distance to the target (mm) of a position error e (m^2)."""
    return float(np.sqrt(error) * 1000.0)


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

    @property
    def energy_kind(self) -> Energy:
        """The energy object of :attr:`energy`."""
        return ENERGIES[self.energy]

    def resampled(self, samples: int) -> Problem:
        """The same problem on ``samples`` samples (the optimiser's coarse phases)."""
        return Problem(**{**self.__dict__, "samples": samples})


def check_joint_count(start: Sequence[float], joints: int, name: str) -> None:
    """InputError unless ``start`` has one angle for each of the ``joints`` joints of the arm ``name``."""
    if len(start) != joints:
        raise InputError(f"start has {len(start)} angle(s); the arm {name} has {joints} joints (one angle each)")


def check_problem(problem: Problem, arm: AnyArm, exact_reach: bool = False) -> None:
    """InputError unless the start has one angle per joint, within the joint limits, and the target is
    within reach (:meth:`~ikbench.arm.Arm.refuse_target`); with ``exact_reach`` (the optimiser, the
    exact-reach encoding) also unless a configuration within the limits puts the effector on the
    target (the 4-DOF arm's closed-form IK set, a chain's numerical IK)."""
    check_joint_count(problem.start, arm.joints, arm.name)
    lo, hi = np.degrees(arm.lower), np.degrees(arm.upper)
    start = np.degrees(np.asarray(problem.start, dtype=float))
    for i, (v, a, b) in enumerate(zip(start, lo, hi, strict=True)):
        if not a - 1e-9 <= v <= b + 1e-9:
            raise InputError(f"start angle {i + 1} = {v:.12g} deg is outside the joint limits [{a:g}, {b:g}] deg")
    target = np.asarray(problem.target, dtype=float)
    arm.refuse_target(target)
    if exact_reach:
        from ikbench.inverse import ik_solutions

        if not len(ik_solutions(arm, target, np.asarray(problem.start)).q):
            raise InputError(
                f"target {list(problem.target)} m cannot be reached exactly: no configuration within the joint "
                "limits puts the effector there (reach penalty lets the GA approach it)"
            )


# The gradient of an energy's objective in q, qd and qdd at the grid points (qdd None: it does not enter).
Gradients = tuple[np.ndarray, np.ndarray, np.ndarray | None]


class Energy:
    """One energy a run can minimise: its value on a grid, its optimiser objective and that objective's
    gradient (a reverse pass through the batched model)."""

    name: str  # the setting's value ("simple", "torque-rms")
    field: str  # the summary and log field that reports it
    label: str  # for figure axes
    least_squares: bool  # the objective is a sum of squares (a Gauss-Newton preconditioner applies)

    def value(
        self, arm: AnyArm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, weights: np.ndarray | None
    ) -> np.ndarray:
        """The energy of trajectories on a grid ``(..., M, 4)`` -> ``(...)``; ``weights`` ``(M,)`` the grid's
        (None: the plain mean over the points)."""
        raise NotImplementedError

    def objective(
        self, arm: AnyArm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, weights: np.ndarray, width: float | None
    ) -> tuple[float, Gradients]:
        """What the optimiser minimises for one trajectory on its grid ``(M, 4)``, and its gradients."""
        raise NotImplementedError

    def widths(self, scale: float, arm: AnyArm) -> tuple[float | None, ...]:
        """The continuation of the objective's smoothing (None: not smoothed), from the start's ``scale``."""
        return (None,)


class TorqueRMS(Energy):
    """The torque RMS (18), N m; the optimiser minimises its square sum_k w_k |tau_k|^2."""

    name, field, label, least_squares = "torque-rms", "torque_rms", "torque RMS [N m]", True

    def value(
        self, arm: AnyArm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, weights: np.ndarray | None
    ) -> np.ndarray:
        return torque_rms_of(arm.torques_unchecked(q, qd, qdd), weights)

    def objective(
        self, arm: AnyArm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, weights: np.ndarray, width: float | None
    ) -> tuple[float, Gradients]:
        tau, pull = arm.torques_vjp(q, qd, qdd)
        gradients = pull(2.0 * weights[:, None] * tau)  # d f / d tau_k = 2 w_k tau_k
        return float(weights @ (tau * tau).sum(-1)), gradients


# Smoothing widths of the simple energy's |x|, relative to its scale per unit of moving mass.
_SMOOTHING = (1e-1, 1e-2, 1e-3, 1e-4, 1e-6)


class SimpleEnergy(Energy):
    """The simple energy (20); the optimiser minimises it with |d| smoothed to sqrt(d^2 + width^2), the
    width tightened in steps (continuation)."""

    name, field, label, least_squares = "simple", "simple_energy", "simple energy", False

    def value(
        self, arm: AnyArm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, weights: np.ndarray | None
    ) -> np.ndarray:
        return arm.simple_energy_unchecked(q, qd)

    def objective(
        self, arm: AnyArm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, weights: np.ndarray, width: float | None
    ) -> tuple[float, Gradients]:
        assert width is not None, "the simple energy's objective is smoothed"
        m = arm.end_masses
        v2, pull = arm.speeds_squared_vjp(q, qd)  # v2 (M, links whose end moves)
        d = np.diff(v2, axis=0)
        root = np.sqrt(d * d + width * width)
        slope = m * d / root  # d E / d d, (M-1, 3)
        gv = np.zeros_like(v2)
        gv[:-1] -= slope
        gv[1:] += slope
        gq, gqd = pull(gv)
        return float((m * root).sum()), (gq, gqd, None)

    def widths(self, scale: float, arm: AnyArm) -> tuple[float | None, ...]:
        m_total = float(arm.end_masses.sum())
        return tuple(e * scale / m_total for e in _SMOOTHING)


ENERGIES: dict[str, Energy] = {e.name: e for e in (SimpleEnergy(), TorqueRMS())}
