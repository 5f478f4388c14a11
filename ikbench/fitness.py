"""Fitness (21)-(24) of a whole population of sampled trajectories, in one batched call.

f = (1 - lambda) f_error + lambda f_energy, with e = |r_target - r(theta(T))|^2 (m^2) and
"energy" the simple energy (20) or the torque RMS (18), evaluated on the run's evaluation
grid (the samples, or Gauss-Legendre nodes: :class:`ikbench.trajectory.EvaluationGrid`):

- ``mse`` (22), minimised: f_error = e, f_energy = E.
- ``inverse`` (23), maximised: f_error = 1/(1+e), f_energy = 1/(1+E).
- ``correntropy`` (24), maximised: f_error = exp(-e/(2 s1^2)), f_energy = exp(-E^2/(2 s2^2)).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ikbench.arm import integral_rms, torque_rms_of
from ikbench.problem import ENERGIES, Energy
from ikbench.trajectory import Trajectory

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

FITNESSES = ("mse", "inverse", "correntropy")
MAXIMISED = {"mse": False, "inverse": True, "correntropy": True}


@dataclass(frozen=True)
class Scores:
    """Per-individual figures, each ``(P,)``."""

    fitness: np.ndarray
    error: np.ndarray  # e, m^2
    energy: np.ndarray  # the energy that was optimised
    sigma_error: float = float("nan")  # sigma_1 used by (24) (Silverman's rule, or the fixed value)
    sigma_energy: float = float("nan")  # sigma_2 used by (24)


def silverman(values: np.ndarray) -> float:
    """Silverman's rule of thumb for a kernel width: 0.9 min(std, IQR / 1.34) n^(-1/5).

    Falls back to the standard deviation when the IQR is 0, and to a tiny positive width
    for a population whose values are all equal.
    """
    values = np.asarray(values, dtype=float)
    std = float(values.std(ddof=1)) if len(values) > 1 else 0.0
    q75, q25 = np.percentile(values, [75.0, 25.0])
    spread = min(std, (q75 - q25) / 1.34) if q75 > q25 else std
    return max(0.9 * spread * len(values) ** (-0.2), 1e-12)


@dataclass(frozen=True)
class Objective:
    """What a run optimises: the fitness form, the energy, lambda, the sigmas and the target."""

    fitness: str
    energy: str
    lambda_: float
    target: np.ndarray  # (3,) m
    sigma_error: float = 5.0
    sigma_energy: float = 100.0
    grid_weights: np.ndarray | None = None  # (M,) the evaluation grid's weights; None: the samples' plain mean
    silverman_error: bool = False  # sigma_1 from the population's errors each generation (Silverman's rule)
    silverman_energy: bool = False  # sigma_2 from the population's energies
    energy_only: bool = False  # exact reach: every individual reaches, the fitness is the energy term alone

    @property
    def maximise(self) -> bool:
        """True when a larger fitness is better."""
        return MAXIMISED[self.fitness]

    @property
    def sign(self) -> float:
        """+1 when maximised, -1 when minimised (DEAP's fitness weight): ``sign * fitness`` is larger for better."""
        return 1.0 if self.maximise else -1.0

    @property
    def energy_kind(self) -> Energy:
        """The energy object of :attr:`energy`."""
        return ENERGIES[self.energy]

    def combine(self, error: np.ndarray, energy: np.ndarray, sigmas: tuple[float, float] | None = None) -> np.ndarray:
        """f from e and E by (21) with (22), (23) or (24); ``sigmas`` (sigma_1, sigma_2) override the fixed ones.

        With ``energy_only`` (exact reach) f is the energy term alone: E, 1/(1+E) or exp(-E^2/(2 sigma_2^2)).
        """
        lam = 1.0 if self.energy_only else self.lambda_
        s1, s2 = sigmas if sigmas is not None else (self.sigma_error, self.sigma_energy)
        if self.fitness == "mse":
            return (1 - lam) * error + lam * energy
        if self.fitness == "inverse":
            return (1 - lam) / (1 + error) + lam / (1 + energy)
        if self.fitness == "correntropy":
            return (1 - lam) * np.exp(-error / (2 * s1 * s1)) + lam * np.exp(-(energy**2) / (2 * s2 * s2))
        raise ValueError(f"fitness must be one of {', '.join(MAXIMISED)}, got {self.fitness!r}")

    # The solvers' arrays are well-formed by construction: the arm's unchecked inner functions
    # save the per-call checks in the GA's hot loop (they were a tenth of its time).
    def energies(
        self, arm: AnyArm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, optimised: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Simple energy (20) and torque RMS (18, N m) of trajectories on the grid ``(P, M, 4)`` -> ``(P,)`` each.

        ``optimised`` ``(P,)``: their optimised energy (:meth:`energy_of`) if already known, which is then
        not computed again (a new best's is its batch's: the same numbers).
        """
        field = self.energy_kind.field
        simple = optimised if optimised is not None and field == "simple_energy" else arm.simple_energy_unchecked(q, qd)
        rms = (
            optimised
            if optimised is not None and field == "torque_rms"
            else torque_rms_of(arm.torques_unchecked(q, qd, qdd), self.grid_weights)
        )
        return simple, rms

    def energy_of(self, arm: AnyArm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """The optimised energy of trajectories on the grid ``(P, M, 4)`` -> ``(P,)``."""
        return self.energy_kind.value(arm, q, qd, qdd, self.grid_weights)

    def error_of(self, arm: AnyArm, final: np.ndarray) -> np.ndarray:
        """e = |r_target - r(theta(T))|^2 (m^2) of final configurations ``(P, 4)`` -> ``(P,)``."""
        diff = arm.effector_unchecked(final) - self.target
        return (diff * diff).sum(-1)

    def evaluate(self, arm: AnyArm, final: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> Scores:
        """Scores of a population: final configurations ``(P, 4)`` rad, trajectories on the grid ``(P, M, 4)``."""
        error = self.error_of(arm, final)
        energy = self.energy_of(arm, q, qd, qdd)
        s1 = silverman(error) if self.silverman_error else self.sigma_error
        s2 = silverman(energy) if self.silverman_energy else self.sigma_energy
        return Scores(self.combine(error, energy, (s1, s2)), error, energy, s1, s2)

    def best_index(self, fitness: np.ndarray) -> int:
        """Index of the best value in ``fitness``."""
        return int(np.argmax(fitness) if self.maximise else np.argmin(fitness))


DENSE_STEP_S = 1e-3  # the dense grid of torque_rms_dense (SPEC: a 1 ms grid)


def dense_torque_rms(arm: AnyArm, trajectory: Trajectory, step: float = DENSE_STEP_S) -> float:
    """Torque RMS (N m) of q(t) on a ``step`` grid over [0, T], integral form by the trapezoidal rule.

    What the arm really needs between the samples: the figure to set beside any energy
    evaluated at the samples, where an optimiser can hide motion.
    """
    n = max(2, round(trajectory.duration / step) + 1)
    t = np.linspace(0.0, trajectory.duration, n)
    return integral_rms(t, arm.torques(*trajectory.evaluate(t)))
