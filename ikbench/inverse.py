"""Closed-form inverse kinematics of the arm: the one-parameter set of configurations at a target.

The arm is redundant by one degree for a point target. Joint 1 points the arm's
vertical plane at the target (theta_1 = atan2(y, x), or that plus pi with the arm
reaching back over its base); in that plane, with phi the absolute angle of link 4
from the horizontal (phi = theta_2 + theta_3 + theta_4), the wrist sits at
target - L4 (cos phi, sin phi) and a two-link solution with the elbow up or down
places it. So every configuration at the target is (branch, elbow, phi).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ikbench.arm import Arm, base_angles

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

BRANCHES = ("front", "back")  # theta_1 towards the target, or pi away from it (reaching back)
ELBOWS = (1.0, -1.0)  # sign of theta_3


def _wrap(x: np.ndarray) -> np.ndarray:
    return (x + np.pi) % (2.0 * np.pi) - np.pi


def planar_ik(
    arm: Arm, r: float | np.ndarray, z: float, phi: np.ndarray, elbow: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """theta_2..4 ``(..., 3)`` rad placing the effector at (r, z) in the arm's plane, and a feasibility mask.

    ``phi`` (rad) is link 4's absolute angle; ``elbow`` +1 or -1 the sign of theta_3 (``r``
    and ``elbow`` may be arrays that broadcast with ``phi``).
    Feasible: the wrist is reachable by links 2-3 and all three angles are in the limits.
    """
    l2, l3, l4 = arm.lengths[1:]
    phi = np.asarray(phi, dtype=float)
    wr, wz = r - l4 * np.cos(phi), z - l4 * np.sin(phi)
    c3 = (wr * wr + wz * wz - l2 * l2 - l3 * l3) / (2.0 * l2 * l3)
    reachable = np.abs(c3) <= 1.0
    t3 = elbow * np.arccos(np.clip(c3, -1.0, 1.0))
    t2 = _wrap(np.arctan2(wz, wr) - np.arctan2(l3 * np.sin(t3), l2 + l3 * np.cos(t3)))
    t4 = _wrap(phi - t2 - t3)
    angles = np.stack([t2, t3, t4], axis=-1)
    inside = ((angles >= arm.lower[1:] - 1e-12) & (angles <= arm.upper[1:] + 1e-12)).all(axis=-1)
    return angles, reachable & inside


@dataclass(frozen=True)
class IKSet:
    """Feasible configurations at a target on a grid of phi: ``q`` ``(K, 4)`` rad and their labels."""

    q: np.ndarray
    branch: np.ndarray  # (K,) index into BRANCHES
    elbow: np.ndarray  # (K,) +1 / -1
    phi: np.ndarray  # (K,) rad
    base: tuple[float, float] = (0.0, 0.0)  # theta_1 (rad) of the front and back branches
    plane: tuple[float, float, float] = (0.0, 0.0, 0.0)  # target (r, z) in the plane of the front branch, grid step

    def arcs(self) -> list[tuple[int, float, float, float]]:
        """Feasible arcs of the set: (branch, elbow, phi_lo, phi_hi) rad, contiguous on the phi grid.

        An arc crossing phi = +-pi is returned unwrapped (phi_hi may exceed pi).
        """
        step = self.plane[2]
        out: list[tuple[int, float, float, float]] = []
        for b in (0, 1):
            for e in ELBOWS:
                phi = np.sort(self.phi[(self.branch == b) & (self.elbow == e)])
                if len(phi) == 0:
                    continue
                cuts = np.flatnonzero(np.diff(phi) > 1.5 * step)
                runs = np.split(phi, cuts + 1)
                if len(runs) > 1 and runs[0][0] <= -np.pi + 0.5 * step and runs[-1][-1] >= np.pi - 1.5 * step:
                    runs = [np.concatenate([runs[-1], runs[0] + 2 * np.pi]), *runs[1:-1]]
                out.extend((b, e, float(r[0]), float(r[-1])) for r in runs)
        return out

    def final(self, branch: int, elbow: float, phi: np.ndarray, arm: Arm) -> tuple[np.ndarray, np.ndarray]:
        """Configurations ``(..., 4)`` at the target for ``phi`` on one branch and elbow, and feasibility."""
        r, z, _ = self.plane
        angles, ok = planar_ik(arm, r if branch == 0 else -r, z, phi, elbow)
        base = np.broadcast_to(self.base[branch], np.shape(phi))[..., None]
        return np.concatenate([base, angles], axis=-1), ok


def ik_set(arm: Arm, target: np.ndarray, start_base: float, resolution: int = 720) -> IKSet:
    """Every feasible configuration at ``target`` (m) for phi on a ``resolution``-point grid of [-pi, pi).

    Both branches of theta_1 (within its limits) and both elbows.
    """
    target = np.asarray(target, dtype=float)
    rho, z = float(np.hypot(target[0], target[1])), float(target[2])
    phi = np.linspace(-np.pi, np.pi, resolution, endpoint=False)
    bases = base_angles(target, start_base)
    plane = (rho, z, 2.0 * np.pi / resolution)
    qs, branches, elbows, phis = [], [], [], []
    for b, base in enumerate(bases):
        if not arm.lower[0] - 1e-12 <= base <= arm.upper[0] + 1e-12:
            continue
        r = rho if b == 0 else -rho
        for elbow in ELBOWS:
            angles, ok = planar_ik(arm, r, z, phi, elbow)
            n = int(ok.sum())
            qs.append(np.column_stack([np.full(n, base), angles[ok]]))
            branches.append(np.full(n, b))
            elbows.append(np.full(n, elbow))
            phis.append(phi[ok])
    if not qs:
        return IKSet(np.empty((0, 4)), np.empty(0, int), np.empty(0), np.empty(0), bases, plane)
    return IKSet(
        np.concatenate(qs), np.concatenate(branches), np.concatenate(elbows), np.concatenate(phis), bases, plane
    )


IK_DRAWS = 64  # a chain's numerical IK: random configurations it starts from, besides the start and the middle


def ik_solutions(arm: AnyArm, target: np.ndarray, start: np.ndarray) -> IKSet:
    """Configurations within the limits that put the effector at ``target`` (m): on the 4-DOF arm its
    closed-form set (:func:`ik_set`); on a chain the distinct numerical solutions (1e-3 rad apart) from the
    ``start``, the middle of the ranges and :data:`IK_DRAWS` seeded draws, nearest the start first (one
    branch and elbow: a chain's redundancy has no closed-form labels)."""
    start = np.asarray(start, dtype=float)
    if arm.closed_form:
        return ik_set(arm, target, float(start[0]))  # type: ignore[arg-type]
    n = arm.joints
    draws = np.random.default_rng(0).uniform(np.maximum(arm.lower, -np.pi), np.minimum(arm.upper, np.pi), (IK_DRAWS, n))
    q, reached = arm.inverse(np.asarray(target, dtype=float), np.vstack([start, 0.5 * (arm.lower + arm.upper), draws]))  # type: ignore[union-attr]
    found: list[np.ndarray] = []
    for candidate in sorted(q[reached], key=lambda c: float(np.abs(c - start).sum())):
        if all(np.abs(candidate - f).max() > 1e-3 for f in found):
            found.append(candidate)
    k = len(found)
    return IKSet(np.array(found).reshape(k, n), np.zeros(k, int), np.ones(k), np.zeros(k))


class ReachMap:
    """One gene u in [0, 1] for a configuration at the target: the feasible arcs of the IK set end to end.

    Every u maps to a configuration within the joint limits whose effector is at the target
    to round-off (the exact-reach encoding of ``--reach exact``); :meth:`gene` maps a
    configuration at the target back to its u.
    """

    def __init__(self, arm: Arm, target: np.ndarray, start_base: float, resolution: int = 1440) -> None:
        self.arm = arm
        self.ik = ik_set(arm, np.asarray(target, dtype=float), start_base, resolution)
        self.arcs = self.ik.arcs()
        if not self.arcs:
            raise ValueError(f"no configuration within the joint limits reaches the target {list(target)}")
        lengths = np.array([max(hi - lo, 1e-9) for _, _, lo, hi in self.arcs])
        self.offsets = np.concatenate([[0.0], np.cumsum(lengths)])
        self.total = float(self.offsets[-1])
        self._table = np.array(self.arcs, dtype=float)  # (arcs, 4): branch, elbow, phi_lo, phi_hi

    def final(self, u: np.ndarray) -> np.ndarray:
        """Configurations ``(P, 4)`` rad at the target for genes ``u`` ``(P,)`` (clipped to [0, 1])."""
        s = np.clip(np.asarray(u, dtype=float), 0.0, 1.0) * self.total
        k = self._arc_at(s)
        branch, elbow, lo, hi = self._table[k].T  # each gene's arc, all arcs in one pass
        phi = np.clip(lo + (s - self.offsets[k]), lo, hi)
        r, z, _ = self.ik.plane
        angles = planar_ik(self.arm, np.where(branch == 0, r, -r), z, phi, elbow)[0]
        base = np.asarray(self.ik.base)[branch.astype(int)]
        return np.concatenate([base[:, None], angles], axis=-1)

    def arc_of(self, u: np.ndarray) -> np.ndarray:
        """The index into :attr:`arcs` of the arc each gene of ``u`` ``(P,)`` lies on."""
        return self._arc_at(np.clip(np.asarray(u, dtype=float), 0.0, 1.0) * self.total)

    def _arc_at(self, s: np.ndarray) -> np.ndarray:
        """The arc of each position ``s`` along the arcs laid end to end (rad)."""
        return np.clip(np.searchsorted(self.offsets, s, side="right") - 1, 0, len(self.arcs) - 1)

    def arc_points(self) -> np.ndarray:
        """Genes ``(3 arcs,)`` of both ends and the middle of every arc (ends: joint limits or
        singular reach, where optima often lie)."""
        lo, hi = self.offsets[:-1] / self.total, self.offsets[1:] / self.total
        inside = 1e-9 * (hi - lo)  # just within the arc, not on its neighbour's first point
        return np.column_stack([lo + inside, 0.5 * (lo + hi), hi - inside]).ravel()

    def gene(self, q: np.ndarray) -> float:
        """The u of a configuration ``(4,)`` at the target (its arc by branch and elbow; phi clipped into it).

        For a configuration off every arc of its branch and elbow (phi clipped into the nearest),
        ``final(gene(q))`` is another configuration of the set: equally at the target, not ``q``.
        """
        base = np.asarray(self.ik.base)
        branch = int(np.argmin(np.abs(_wrap(q[0] - base))))
        elbow = 1.0 if q[2] >= 0 else -1.0
        phi = float(_wrap(np.array(q[1] + q[2] + q[3])))
        best: tuple[float, float, int] | None = None  # (gap in phi, u, arc)
        for i, (b, e, lo, hi) in enumerate(self.arcs):
            if b != branch or e != elbow:
                continue
            for candidate in (phi, phi + 2 * np.pi):
                clipped = min(max(candidate, lo), hi)
                gap = abs(clipped - candidate)
                if best is None or gap < best[0]:
                    best = (gap, (self.offsets[i] + clipped - lo) / self.total, i)
        if best is None:  # that branch/elbow has no arc: the nearest point of any arc
            return 0.5
        return self._on_arc(best[1], best[2])

    def _on_arc(self, u: float, i: int) -> float:
        """``u`` moved by the fewest ulps needed to lie on arc ``i`` (an arc's last point is also the
        next arc's first: the end of arc i must not map to the start of arc i + 1)."""
        u = float(np.clip(u, 0.0, 1.0))
        for _ in range(64):
            k = int(self.arc_of(np.array([u]))[0])
            if k == i:
                break
            u = float(np.nextafter(u, 0.0 if k > i else 1.0))
        return u
