"""Where the reference search starts, and the trivial baseline it is set beside.

Starts are closed-form IK configurations spread over the arm's redundancy (both elbows and both
base branches), blended from q_0 (linear for ``free``, smoothstep for ``rest``), and as many again
with random smooth detours on top. The baseline is the best of those IK configurations reached
by the blend alone: a result no better than it has not optimised anything.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ikbench.inverse import IKSet
from ikbench.optimize.transcription import Transcription
from ikbench.problem import distance_mm
from ikbench.trajectory import blend, time_grid

DETOUR_HARMONICS = 6
KICKS_PER_JOINT = 2  # limit kicks of an optimum: each joint to each of its limits


def spread(ik: IKSet, count: int) -> np.ndarray:
    """Indices of ``count`` configurations spread over an IK set (every branch and elbow, phi evenly)."""
    if len(ik.q) == 0 or count <= 0:
        return np.empty(0, int)
    groups = [np.flatnonzero((ik.branch == b) & (ik.elbow == e)) for b in (0, 1) for e in (1.0, -1.0)]
    groups = [g for g in groups if len(g)]
    per = max(1, count // len(groups))
    picks = [g[np.linspace(0, len(g) - 1, min(per, len(g))).round().astype(int)] for g in groups]
    return np.unique(np.concatenate(picks))[:count] if count < sum(map(len, picks)) else np.concatenate(picks)


def ik_blends(tr: Transcription, ik: IKSet, count: int) -> np.ndarray:
    """Samples ``(K, N, 4)`` (K <= ``count``): the start blended to IK configurations spread over the redundancy."""
    t = time_grid(tr.problem.samples, tr.problem.duration)
    return blend(tr.start, ik.q[spread(ik, count)], t, tr.problem.boundary)


def start_set(tr: Transcription, ik: IKSet, count: int, rng: np.random.Generator) -> np.ndarray:
    """Initial samples ``(K, N, 4)``: IK blends spread over the redundancy, then blends with random detours."""
    t = time_grid(tr.problem.samples, tr.problem.duration)
    blends = ik_blends(tr, ik, max(1, count // 2))
    extra = count - len(blends)
    if extra <= 0:
        return blends[:count]
    finals = ik.q[rng.integers(0, len(ik.q), extra)]
    base = blend(tr.start, finals, t, tr.problem.boundary)
    s = (t - t[0]) / (t[-1] - t[0])
    # smooth detours that vanish at both ends: sum_k A_k sin(k pi s), A_k ~ N(0, 1 rad) / k, k = 1..6
    k = np.arange(1, DETOUR_HARMONICS + 1)
    amplitude = rng.normal(0.0, 1.0, (extra, len(k), tr.joints)) / k[None, :, None]
    detour = np.einsum("nk,ekj->enj", np.sin(np.pi * np.outer(s, k)), amplitude)
    starts = np.clip(base + detour, tr.arm.lower, tr.arm.upper)
    starts[:, 0] = tr.start
    starts[:, -1] = finals
    return np.concatenate([blends, starts])


def limit_kicks(samples: np.ndarray, lower: np.ndarray, upper: np.ndarray, span: int) -> np.ndarray:
    """2 n starts ``(2 n, N, n)`` near an optimum's samples ``(N, n)`` rad: in each, one joint's ``span``
    samples after the first set to one of its limits (every joint and both limits), the rest unchanged."""
    joints = samples.shape[-1]
    kicks = np.repeat(samples[None], KICKS_PER_JOINT * joints, axis=0)
    for k, (joint, limit) in enumerate((j, lim) for j in range(joints) for lim in (lower[j], upper[j])):
        kicks[k, 1 : 1 + span, joint] = limit
    return kicks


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
            "distance_mm": distance_mm(self.error),
        }


def baseline(tr: Transcription, ik: IKSet) -> Baseline:
    """Every IK configuration blended from the start (one batched call); the least energy wins."""
    t = time_grid(tr.problem.samples, tr.problem.duration)
    candidates = blend(tr.start, ik.q, t, tr.problem.boundary)
    simple, rms = tr.energies(candidates)
    energy = tr.energy(candidates)
    k = int(np.argmin(energy))
    return Baseline(candidates[k], float(energy[k]), float(simple[k]), float(rms[k]), float(tr.error(candidates[k])))
