"""Fitness (21)-(24) of a whole population of sampled trajectories, in one batched call.

f = (1 - lambda) f_error + lambda f_energy, with e = |r_target - r(theta(T))|^2 (m^2) and
"energy" the simple energy (20) or the torque RMS (18):

- ``mse`` (22), minimised: f_error = e, f_energy = E.
- ``inverse`` (23), maximised: f_error = 1/(1+e), f_energy = 1/(1+E).
- ``correntropy`` (24), maximised: f_error = exp(-e/(2 s1^2)), f_energy = exp(-E^2/(2 s2^2)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ikbench.arm import Arm

MAXIMISED = {"mse": False, "inverse": True, "correntropy": True}


@dataclass(frozen=True)
class Scores:
    """Per-individual figures, each ``(P,)``."""

    fitness: np.ndarray
    error: np.ndarray  # e, m^2
    energy: np.ndarray  # the energy that was optimised


@dataclass(frozen=True)
class Objective:
    """What a run optimises: the fitness form, the energy, lambda, the sigmas and the target."""

    fitness: str
    energy: str
    lambda_: float
    target: np.ndarray  # (3,) m
    sigma_error: float = 5.0
    sigma_energy: float = 100.0

    @property
    def maximise(self) -> bool:
        """True when a larger fitness is better."""
        return MAXIMISED[self.fitness]

    @property
    def weight(self) -> float:
        """DEAP fitness weight: +1 maximise, -1 minimise."""
        return 1.0 if self.maximise else -1.0

    def combine(self, error: np.ndarray, energy: np.ndarray) -> np.ndarray:
        """f from e and E by (21) with (22), (23) or (24)."""
        lam = self.lambda_
        if self.fitness == "mse":
            return (1 - lam) * error + lam * energy
        if self.fitness == "inverse":
            return (1 - lam) / (1 + error) + lam / (1 + energy)
        if self.fitness == "correntropy":
            return (1 - lam) * np.exp(-error / (2 * self.sigma_error**2)) + lam * np.exp(
                -(energy**2) / (2 * self.sigma_energy**2)
            )
        raise ValueError(f"fitness must be one of {', '.join(MAXIMISED)}, got {self.fitness!r}")

    def energy_of(self, arm: Arm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """The optimised energy of trajectories ``(P, N, 4)`` -> ``(P,)``."""
        if self.energy == "simple":
            return arm.simple_energy(q, qd)
        if self.energy == "torque-rms":
            return arm.torque_rms(q, qd, qdd)
        raise ValueError(f"energy must be 'simple' or 'torque-rms', got {self.energy!r}")

    def evaluate(self, arm: Arm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> Scores:
        """Scores of a population of trajectories ``(P, N, 4)`` (rad, rad/s, rad/s^2)."""
        diff = arm.effector(q[..., -1, :]) - self.target
        error = (diff * diff).sum(-1)
        energy = self.energy_of(arm, q, qd, qdd)
        return Scores(self.combine(error, energy), error, energy)

    def best_index(self, fitness: np.ndarray) -> int:
        """Index of the best value in ``fitness``."""
        return int(np.argmax(fitness) if self.maximise else np.argmin(fitness))
