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

from ikbench.arm import as_array

BOUNDARIES: tuple[str, ...] = ("free", "rest")
_BC_TYPE: dict[str, Literal["not-a-knot", "clamped"]] = {"free": "not-a-knot", "rest": "clamped"}


def time_grid(samples: int, duration: float) -> np.ndarray:
    """Sample times t_k = k T / (N - 1) (s), shape ``(samples,)``, read-only (made once per grid)."""
    if samples < 2:
        raise ValueError(f"samples must be >= 2, got {samples}")
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration}")
    return _times(int(samples), float(duration))


@lru_cache(maxsize=64)
def _times(samples: int, duration: float) -> np.ndarray:
    # np.linspace costs more than what most callers do with its times (a trajectory checks its grid and
    # writes its knots for every new best of a run)
    t = np.linspace(0.0, duration, samples)
    t.flags.writeable = False
    return t


def _bc(boundary: str) -> Literal["not-a-knot", "clamped"]:
    if boundary not in _BC_TYPE:
        raise ValueError(f"boundary must be one of {', '.join(BOUNDARIES)}, got {boundary!r}")
    return _BC_TYPE[boundary]


def spline_basis(t_knots: np.ndarray, t: np.ndarray, boundary: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Matrices (B0, B1, B2), each ``(len(t), N)``: q, qd, qdd at times ``t`` (s) of the cubic spline
    through N samples at the increasing knot times ``t_knots`` (s), as ``B @ samples``.

    The spline is linear in the samples, so each matrix is the spline of the identity. End
    conditions: ``free`` not-a-knot (with 2 or 3 knots the line or parabola through them),
    ``rest`` clamped (qd = 0 at both ends); the same equations as SciPy's ``CubicSpline``.
    """
    x = np.asarray(t_knots, dtype=float)
    t = np.asarray(t, dtype=float)
    n = len(x)
    dx = np.diff(x)
    eye = np.eye(n)
    secant = (eye[1:] - eye[:-1]) / dx[:, None]  # (N - 1, N): each segment's slope, as a map of the samples
    a = np.zeros((n, n))
    rhs = np.zeros((n, n))
    for i in range(1, n - 1):  # continuity of qdd at the interior knots, in the knot slopes
        a[i, i - 1 : i + 2] = dx[i], 2.0 * (dx[i - 1] + dx[i]), dx[i - 1]
        rhs[i] = 3.0 * (dx[i] * secant[i - 1] + dx[i - 1] * secant[i])
    if _bc(boundary) == "clamped":
        a[0, 0] = a[-1, -1] = 1.0
    elif n == 2:  # not-a-knot on one segment: the line
        a[0, 0] = a[1, 1] = 1.0
        rhs[0] = rhs[1] = secant[0]
    elif n == 3:  # not-a-knot on two segments: the parabola
        curvature = (secant[1] - secant[0]) / (x[2] - x[0])
        a = eye
        rhs = np.stack([secant[0] - dx[0] * curvature, secant[0] + dx[0] * curvature, secant[1] + dx[1] * curvature])
    else:  # not-a-knot: qddd continuous at the second and the next-to-last knots
        d = x[2] - x[0]
        a[0, :2] = dx[1], d
        rhs[0] = ((dx[0] + 2.0 * d) * dx[1] * secant[0] + dx[0] ** 2 * secant[1]) / d
        d = x[-1] - x[-3]
        a[-1, -2:] = d, dx[-2]
        rhs[-1] = (dx[-1] ** 2 * secant[-2] + (2.0 * d + dx[-1]) * dx[-2] * secant[-1]) / d
    slope = np.linalg.solve(a, rhs)  # (N, N): qd at the knots, as a map of the samples
    c2 = (3.0 * secant - 2.0 * slope[:-1] - slope[1:]) / dx[:, None]
    c3 = (slope[:-1] + slope[1:] - 2.0 * secant) / dx[:, None] ** 2
    k = np.clip(np.searchsorted(x, t, side="right") - 1, 0, n - 2)  # each time's segment
    h = (t - x[k])[:, None]
    b0 = eye[k] + h * (slope[k] + h * (c2[k] + h * c3[k]))
    b1 = slope[k] + h * (2.0 * c2[k] + 3.0 * h * c3[k])
    b2 = 2.0 * c2[k] + 6.0 * h * c3[k]
    return b0, b1, b2


@lru_cache(maxsize=32)
def _spline_operators(samples: int, duration: float, boundary: str) -> tuple[np.ndarray, np.ndarray]:
    t = time_grid(samples, duration)
    _, d1, d2 = spline_basis(t, t, boundary)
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


def blend(start: np.ndarray, finals: np.ndarray, t: np.ndarray, boundary: str) -> np.ndarray:
    """Joint-space interpolation from ``start`` ``(4,)`` to each of ``finals`` ``(K, 4)`` at ``t`` -> ``(K, N, 4)``.

    Linear in time for ``free``; smoothstep 3s^2 - 2s^3 for ``rest`` (at rest at both ends).
    """
    s = (t - t[0]) / (t[-1] - t[0])
    if boundary == "rest":
        s = s * s * (3.0 - 2.0 * s)
    return start + (finals - start)[:, None, :] * s[None, :, None]


@dataclass(frozen=True)
class SplineTrajectory:
    """q(t) as a cubic spline through samples ``(N, 4)`` rad over [0, duration] s."""

    samples: np.ndarray
    duration: float
    boundary: str = "free"

    kind = "spline"

    def __post_init__(self) -> None:
        object.__setattr__(self, "samples", as_array(self.samples, "samples", (None, None)))
        _bc(self.boundary)
        time_grid(len(self.samples), self.duration)
        if self.samples.ndim != 2:
            raise ValueError(f"samples: expected shape (N, joints), got {self.samples.shape}")

    def evaluate(self, t: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd at times ``t`` (s): each ``(len(t), 4)``."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        basis = spline_basis(time_grid(len(self.samples), self.duration), t, self.boundary)
        q, qd, qdd = (b @ self.samples for b in basis)
        return q, qd, qdd

    def to_dict(self) -> dict:
        """JSON-ready representation (radians, seconds): the knots as ``{"t", "q"}`` objects."""
        t = time_grid(len(self.samples), self.duration).tolist()
        return {
            "kind": self.kind,
            "boundary": self.boundary,
            "duration": self.duration,
            "knots": [{"t": tk, "q": qk} for tk, qk in zip(t, self.samples.tolist(), strict=True)],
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
        object.__setattr__(self, "coefficients", as_array(self.coefficients, "coefficients", (None, None)))
        _bc(self.boundary)
        time_grid(2, self.duration)

    def evaluate(self, t: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd at times ``t`` (s): each ``(len(t), 4)``."""
        v0, v1, v2 = polynomial_basis(np.atleast_1d(np.asarray(t, dtype=float)), len(self.coefficients) - 1)
        return v0 @ self.coefficients, v1 @ self.coefficients, v2 @ self.coefficients

    def to_dict(self) -> dict:
        """JSON-ready representation (radians, seconds): ``{"power": m, "a": a_m}`` objects, m = 0..N_T."""
        return {
            "kind": self.kind,
            "boundary": self.boundary,
            "duration": self.duration,
            "coefficients": [{"power": m, "a": a.tolist()} for m, a in enumerate(self.coefficients)],
        }


Trajectory = SplineTrajectory | PolynomialTrajectory


def trajectory_from_dict(d: dict) -> Trajectory:
    """Rebuild a trajectory from :meth:`to_dict` output (as stored in a run log)."""
    kind = d.get("kind")
    if kind == "spline":
        knots = np.asarray([k["q"] for k in d["knots"]], dtype=float)
        return SplineTrajectory(knots, float(d["duration"]), d.get("boundary", "free"))
    if kind == "polynomial":
        ordered = sorted(d["coefficients"], key=lambda c: c["power"])
        if [c["power"] for c in ordered] != list(range(len(ordered))):
            raise ValueError("polynomial coefficients must have the powers 0..N_T")
        coefficients = np.asarray([c["a"] for c in ordered], dtype=float)
        return PolynomialTrajectory(coefficients, float(d["duration"]), d.get("boundary", "free"))
    raise ValueError(f"trajectory kind must be 'spline' or 'polynomial', got {kind!r}")


@dataclass(frozen=True)
class EvaluationGrid:
    """Where the energies are evaluated (SPEC "Evaluation grid"): times, weights, operators.

    ``t`` ``(M,)`` s in time order; ``weights`` ``(M,)`` sum to 1 (each point's share of
    the mean in (18)); for a spline, ``b0``, ``b1``, ``b2`` ``(M, N)`` give q, qd, qdd
    there from the samples: ``b1 @ samples``. ``quadrature`` 0 is the samples themselves
    (the report's definition, weights 1/N); K >= 1 is K Gauss-Legendre nodes in each of
    the N - 1 segments, weights = Gauss weights x segment length / T.
    """

    t: np.ndarray
    weights: np.ndarray
    b0: np.ndarray
    b1: np.ndarray
    b2: np.ndarray
    quadrature: int
    stacked: np.ndarray  # (3 M, N): b0, b1 and b2 one above the other

    def apply(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd ``(..., M, 4)`` on the grid of samples ``(..., N, 4)`` (rad, rad/s, rad/s^2); with
        quadrature 0, q is ``samples`` itself (a view, not a copy).

        One matrix product for the whole batch: numpy would multiply ``b1 @ samples`` one
        trajectory at a time (4-5x slower for a population; the same numbers).
        """
        m = len(self.t)
        if samples.ndim == 2:
            out = self.stacked @ samples
            parts = [out[:m], out[m : 2 * m], out[2 * m :]]
        else:
            lead, (n, j) = samples.shape[:-2], samples.shape[-2:]
            # The samples' axis first, then back before the joints: transposes, not moveaxis, whose
            # argument checks cost more than the transposes.
            d = len(lead)
            out = self.stacked @ samples.transpose(d, *range(d), d + 1).reshape(n, -1)
            parts = list(out.reshape(3, m, *lead, j).transpose(0, *range(2, d + 2), 1, d + 2))
        if self.quadrature == 0:
            # On the samples' own grid q is the samples (b0 = I gives them back, to the bit but a zero's
            # sign): the products by constant matrices that follow take them without a transposing copy.
            # The full product stays: BLAS sums a row the same way only where the row is in the same place.
            parts[0] = samples
        return parts[0], parts[1], parts[2]


def evaluation_nodes(samples: int, duration: float, quadrature: int) -> tuple[np.ndarray, np.ndarray]:
    """Times ``(M,)`` (s) and weights ``(M,)`` of the evaluation grid (see :class:`EvaluationGrid`)."""
    t = time_grid(samples, duration)
    if quadrature == 0:
        return t, np.full(len(t), 1.0 / len(t))
    if quadrature < 0:
        raise ValueError(f"quadrature must be >= 0 nodes per segment, got {quadrature}")
    x, w = np.polynomial.legendre.leggauss(int(quadrature))
    h = np.diff(t)[:, None]
    nodes = t[:-1, None] + 0.5 * (x[None, :] + 1.0) * h
    weights = 0.5 * w[None, :] * h / float(duration)
    return nodes.ravel(), weights.ravel()


@lru_cache(maxsize=32)
def _evaluation_grid(samples: int, duration: float, boundary: str, quadrature: int) -> EvaluationGrid:
    t, w = evaluation_nodes(samples, duration, quadrature)
    if quadrature == 0:
        b1, b2 = _spline_operators(samples, duration, boundary)
        b0 = np.eye(samples)
    else:
        b0, b1, b2 = spline_basis(time_grid(samples, duration), t, boundary)
    stacked = np.concatenate([b0, b1, b2])
    for a in (t, w, b0, b1, b2, stacked):
        a.setflags(write=False)
    return EvaluationGrid(t, w, b0, b1, b2, int(quadrature), stacked)


def evaluation_grid(samples: int, duration: float, boundary: str = "free", quadrature: int = 0) -> EvaluationGrid:
    """The evaluation grid of a cubic spline through ``samples`` samples (cached, read-only)."""
    return _evaluation_grid(int(samples), float(duration), boundary, int(quadrature))


def rest_projection(coefficients: np.ndarray, duration: float) -> np.ndarray:
    """Polynomial coefficients a_h1..a_hNT ``(..., N_T, 4)`` made to hold qd(0) = qd(T) = 0 exactly.

    a_h1 = 0 (qd(0) = a_h1), then a_h2..a_hNT projected orthogonally onto the plane
    sum_m m a_hm T^(m-1) = 0 (qd(T) = 0). Linear and idempotent; scaling a joint's
    coefficients (regularisation (31)-(32)) keeps both conditions.
    """
    n = coefficients.shape[-2]
    c = np.arange(1, n + 1, dtype=float) * float(duration) ** np.arange(n, dtype=float)
    c[0] = 0.0
    out = np.array(coefficients, dtype=float, copy=True)
    out[..., 0, :] = 0.0
    if n >= 2:
        dot = np.einsum("m,...mj->...j", c, out)
        out -= c[:, None] * (dot / (c @ c))[..., None, :]
    return out
