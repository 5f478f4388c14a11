"""Trajectories q(t) on [0, T]: the time grid, derivative operators and representations.

Convention: sampled trajectories are shaped ``(..., samples, 4)`` (radians, seconds);
sample k is at t_k = k T / (N - 1), sample 0 the start configuration.

Two representations rebuild q(t) exactly:

- :class:`SplineTrajectory` (the CGA): the samples joined by a cubic spline. At the
  sample times qd and qdd are linear in the samples, so they are two fixed N x N
  matrices (:func:`spline_operators`) applied to a whole population at once.
- :class:`PolynomialTrajectory` (the polynomial GA): q_h(t) = sum_m a_hm t^m (27).

``boundary`` selects the end conditions: ``"free"`` (the report's: not-a-knot spline,
unconstrained polynomial) or ``"rest"`` (qd(0) = qd(T) = 0: clamped spline).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
from scipy.interpolate import CubicSpline

from ikbench.arm import as_array

Boundary = Literal["free", "rest"]
BOUNDARIES: tuple[str, ...] = ("free", "rest")
_BC_TYPE = {"free": "not-a-knot", "rest": "clamped"}


def time_grid(samples: int, duration: float) -> np.ndarray:
    """Sample times t_k = k T / (N - 1) (s), shape ``(samples,)``."""
    if samples < 2:
        raise ValueError(f"samples must be >= 2, got {samples}")
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration}")
    return np.linspace(0.0, float(duration), int(samples))


def _bc(boundary: str) -> str:
    if boundary not in _BC_TYPE:
        raise ValueError(f"boundary must be one of {', '.join(BOUNDARIES)}, got {boundary!r}")
    return _BC_TYPE[boundary]


@lru_cache(maxsize=32)
def _spline_operators(samples: int, duration: float, boundary: str) -> tuple[np.ndarray, np.ndarray]:
    t = time_grid(samples, duration)
    basis = CubicSpline(t, np.eye(samples), axis=0, bc_type=_bc(boundary))
    d1, d2 = basis(t, 1), basis(t, 2)
    d1.setflags(write=False)
    d2.setflags(write=False)
    return d1, d2


def spline_operators(samples: int, duration: float, boundary: str = "free") -> tuple[np.ndarray, np.ndarray]:
    """Matrices (D1, D2), each ``(samples, samples)``, with qd = D1 @ q and qdd = D2 @ q.

    They give the exact first and second derivatives, at the sample times, of the cubic
    spline through the samples (1/s and 1/s^2). ``D1 @ q`` applies one along the samples
    axis of ``q`` ``(..., N, 4)``.
    """
    return _spline_operators(int(samples), float(duration), boundary)


@dataclass(frozen=True)
class SplineTrajectory:
    """q(t) as a cubic spline through samples ``(N, 4)`` rad over [0, duration] s."""

    samples: np.ndarray
    duration: float
    boundary: str = "free"

    kind = "spline"

    def __post_init__(self) -> None:
        object.__setattr__(self, "samples", as_array(self.samples, "samples", (None, 4)))
        _bc(self.boundary)
        time_grid(len(self.samples), self.duration)
        if self.samples.ndim != 2:
            raise ValueError(f"samples: expected shape (N, 4), got {self.samples.shape}")

    def evaluate(self, t: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd at times ``t`` (s): each ``(len(t), 4)``."""
        spline = CubicSpline(
            time_grid(len(self.samples), self.duration), self.samples, axis=0, bc_type=_bc(self.boundary)
        )
        t = np.asarray(t, dtype=float)
        return spline(t), spline(t, 1), spline(t, 2)

    def to_dict(self) -> dict:
        """JSON-ready representation (radians, seconds)."""
        return {
            "kind": self.kind,
            "boundary": self.boundary,
            "duration": self.duration,
            "samples": self.samples.tolist(),
        }


def polynomial_basis(t: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Matrices V0, V1, V2 ``(len(t), degree + 1)``: t^m and its first two derivatives."""
    t = np.asarray(t, dtype=float)[:, None]
    m = np.arange(degree + 1, dtype=float)
    v0 = t**m
    v1 = np.zeros_like(v0)
    v2 = np.zeros_like(v0)
    v1[:, 1:] = m[1:] * v0[:, :-1]
    v2[:, 2:] = m[2:] * (m[2:] - 1) * v0[:, :-2]
    return v0, v1, v2


@dataclass(frozen=True)
class PolynomialTrajectory:
    """q_h(t) = sum_m a_hm t^m (27), t in seconds; ``coefficients`` ``(N_T + 1, 4)``."""

    coefficients: np.ndarray
    duration: float
    boundary: str = "free"

    kind = "polynomial"

    def __post_init__(self) -> None:
        object.__setattr__(self, "coefficients", as_array(self.coefficients, "coefficients", (None, 4)))
        _bc(self.boundary)
        time_grid(2, self.duration)

    def evaluate(self, t: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd at times ``t`` (s): each ``(len(t), 4)``."""
        v0, v1, v2 = polynomial_basis(np.atleast_1d(np.asarray(t, dtype=float)), len(self.coefficients) - 1)
        return v0 @ self.coefficients, v1 @ self.coefficients, v2 @ self.coefficients

    def to_dict(self) -> dict:
        """JSON-ready representation (radians, seconds)."""
        return {
            "kind": self.kind,
            "boundary": self.boundary,
            "duration": self.duration,
            "coefficients": self.coefficients.tolist(),
        }


Trajectory = SplineTrajectory | PolynomialTrajectory


def trajectory_from_dict(d: dict) -> Trajectory:
    """Rebuild a trajectory from :meth:`to_dict` output (as stored in a run log)."""
    kind = d.get("kind")
    if kind == "spline":
        return SplineTrajectory(np.asarray(d["samples"]), float(d["duration"]), d.get("boundary", "free"))
    if kind == "polynomial":
        return PolynomialTrajectory(np.asarray(d["coefficients"]), float(d["duration"]), d.get("boundary", "free"))
    raise ValueError(f"trajectory kind must be 'spline' or 'polynomial', got {kind!r}")
