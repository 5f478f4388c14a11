"""The suite's instances: which targets, by which rule, on which problem, and their shipped optima E*.

Suite ``ikb-phys-1`` is the physical benchmark (the report's start, T = 1 s, 20 samples, ``rest``,
torque RMS on 4 Gauss-Legendre nodes per segment) at 28 targets:

- four named ones, each a kind of target that is hard for a different reason: the report's
  (1, 1, 2); behind the base (the start faces +y); at the workspace's edge (97% of the reach);
  low, 10 cm above the floor;
- 24 from a deterministic rule: a golden-angle (Fibonacci) spiral of 40 directions over the
  sphere about the shoulder, radius 45%, 65%, 80%, 95% of the reach in turn, keeping in order
  the points at least 10 cm above the floor that a configuration within the joint limits
  reaches exactly, until there are 24.

Suite ``ikb-chain-1`` scales: the same kind of problem (rest to rest, least torque RMS on 4 nodes a
segment, :data:`CHAIN_SAMPLES` samples) on other arms (:mod:`ikbench.chain`), each from its home
keyframe: planar chains of 2, 3, 5, 10, 20 and 40 joints in the vertical plane (T = 1 s) and the
Franka Panda and the UR5e (T = 1 s and 2 s), each at two targets by one rule: ``a``, the effector at
the model's ``target`` keyframe (the planar chains' curl upwards; the real arms', the middle of their
joint ranges), and ``b``, the effector where the second rule (:func:`second_configuration`) puts it.
Its dimension in the constrained formulation is n (N - 1): 18 to 360.

E* of each instance ships as data (``ikbench/data/suite-<suite>.json``) with its provenance:
the search settings, ikbench's version, the local optima found. E* is the best optimum known, an
upper bound on the true optimum: a run below it is reported as a new best known.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import TYPE_CHECKING

import numpy as np

from ikbench.arm import Arm
from ikbench.errors import InputError
from ikbench.inverse import ik_set
from ikbench.model import planar_joints
from ikbench.problem import Problem

if TYPE_CHECKING:
    from ikbench.chain import Chain

SUITE = "ikb-phys-1"
START_DEG = Arm.START_DEG  # the report's start
NAMED = {
    "report": (1.0, 1.0, 2.0),
    "behind": (0.0, -2.4, 0.6),
    "edge": (2.05, 2.05, 0.4),  # 0.97 of the reach
    "floor": (1.6, 0.9, -0.9),
}
SPIRAL_POINTS = 40
RADII = (0.45, 0.65, 0.8, 0.95)  # fractions of the reach, in turn along the spiral
FLOOR_CLEARANCE_M = 0.1
RULED = 24


CHAIN_SUITE = "ikb-chain-1"
SUITES = (SUITE, CHAIN_SUITE)
CHAIN_ARMS = ("planar-2", "planar-3", "planar-5", "planar-10", "planar-20", "planar-40", "panda", "ur5e")
CHAIN_SAMPLES = 10
REAL_DURATIONS = (1.0, 2.0)  # s: the real arms' two durations (the planar chains': 1 s)
SECOND_OFFSET_RAD = 0.6  # the real arms' second target: home +- this on alternate joints


@dataclass(frozen=True)
class InstanceSpec:
    """One instance of a suite: its id, name, target (m) and, on ``ikb-chain-1``, its arm, start and duration."""

    id: str  # "ikb-phys-1/07"
    name: str  # "report", "spiral-12", "panda-b-2s"
    target: tuple[float, float, float]
    model: str = "arm4dof"
    start: tuple[float, ...] | None = None  # rad (None: the report's)
    duration: float = 1.0  # s

    @property
    def number(self) -> int:
        """The instance's number in its suite (``ikb-phys-1/07`` -> 7)."""
        return int(self.id.rsplit("/", 1)[1])

    @property
    def dimension(self) -> int:
        """d of its constrained formulation: joints x (samples - 1) (on a chain, of its report one too)."""
        p = self.problem()
        return len(p.start) * (p.samples - 1)

    @property
    def suite(self) -> str:
        """The suite it belongs to."""
        return self.id.rsplit("/", 1)[0]

    def problem(self) -> Problem:
        """The instance's problem: the physical benchmark's at its target, or its chain's."""
        if self.start is None:
            return physical_problem(self.target)
        return Problem(self.start, self.target, CHAIN_SAMPLES, self.duration, "rest", "torque-rms", 4)


def physical_problem(target: tuple[float, ...]) -> Problem:
    """The physical benchmark at ``target`` (m): rest, 4 nodes, torque RMS, the report's start, T = 1 s, N = 20."""
    start = tuple(math.radians(a) for a in START_DEG)
    return Problem(start, tuple(float(v) for v in target), 20, 1.0, "rest", "torque-rms", 4)


def _spiral(arm: Arm) -> list[tuple[float, float, float]]:
    start_base = math.radians(START_DEG[0])
    floor = -arm.lengths[0] + FLOOR_CLEARANCE_M
    golden = math.pi * (3.0 - math.sqrt(5.0))
    kept: list[tuple[float, float, float]] = []
    for k in range(SPIRAL_POINTS):
        z = 1.0 - 2.0 * (k + 0.5) / SPIRAL_POINTS
        r = math.sqrt(1.0 - z * z)
        radius = arm.reach * RADII[k % len(RADII)]
        point = tuple(round(radius * v, 3) for v in (r * math.cos(golden * k), r * math.sin(golden * k), z))
        if point[2] >= floor and len(ik_set(arm, np.asarray(point), start_base).q):
            kept.append(point)  # type: ignore[arg-type]
        if len(kept) == RULED:
            break
    return kept


def second_configuration(arm: Chain) -> np.ndarray:
    """Where rule ``b`` puts an arm (rad): a planar chain's first joint at +20 degrees and the others sharing a
    150 degree curl downwards; a real arm's home +- :data:`SECOND_OFFSET_RAD` on alternate joints; within the
    limits."""
    n = arm.joints
    if planar_joints(arm.name) is not None:
        q = np.radians([20.0, *([-150.0 / (n - 1)] * (n - 1))]) if n > 1 else np.radians([20.0])
    else:
        q = arm.home() + SECOND_OFFSET_RAD * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    return np.clip(q, arm.lower, arm.upper)


def _chain_specs() -> tuple[InstanceSpec, ...]:
    from ikbench.chain import Chain

    out: list[InstanceSpec] = []
    for name in CHAIN_ARMS:
        arm = Chain.shipped(name)
        start = tuple(float(a) for a in arm.home())
        targets = {"a": arm.home_target(), "b": arm.effector(second_configuration(arm))}
        durations = (1.0,) if planar_joints(name) is not None else REAL_DURATIONS
        for label, point in targets.items():
            x, y, z = (round(float(v), 6) for v in point)
            for duration in durations:
                suffix = "" if len(durations) == 1 else f"-{duration:g}s"
                number = len(out)
                out.append(
                    InstanceSpec(
                        f"{CHAIN_SUITE}/{number:02d}", f"{name}-{label}{suffix}", (x, y, z), name, start, duration
                    )
                )
    return tuple(out)


@cache
def specs(suite: str = SUITE) -> tuple[InstanceSpec, ...]:
    """Every instance of ``suite`` (:data:`SUITES`), in id order (``ikb-phys-1``: the named ones first)."""
    if suite == CHAIN_SUITE:
        return _chain_specs()
    if suite != SUITE:
        raise InputError(f"no suite {suite[:40]!r}; the suites: {', '.join(SUITES)}")
    arm = Arm.load()
    targets = [*NAMED.items(), *((f"spiral-{k:02d}", t) for k, t in enumerate(_spiral(arm)))]
    return tuple(InstanceSpec(f"{SUITE}/{i:02d}", name, t) for i, (name, t) in enumerate(targets))


def spec(key: str | int) -> InstanceSpec:
    """An instance by id (``ikb-phys-1/07``), number (7 or "07") or name (``report``); InputError otherwise."""
    if isinstance(key, str):  # the second suite by id or name (a number is the first's)
        for s in specs(CHAIN_SUITE):
            if key in (s.id, s.name):
                return s
    all_specs = specs()
    if isinstance(key, int) and not isinstance(key, bool):
        if 0 <= key < len(all_specs):
            return all_specs[key]
        text = "a number out of range" if abs(key) > 10**9 else str(key)
    else:
        text = str(key)
        # ASCII digits only: a superscript passes isdigit() but not int(), and int() refuses 4,300 digits
        if text.isascii() and text.isdigit() and len(text) <= 3 and int(text) < len(all_specs):
            return all_specs[int(text)]
        for s in all_specs:
            if text in (s.id, s.name):
                return s
    shown = text if len(text) <= 40 else text[:40] + "..."
    raise InputError(
        f"no instance {shown!r} in suite {SUITE}: give an id ({all_specs[0].id}), a number 0-{len(all_specs) - 1} "
        "or a name (ikbench suite list)"
    )


def optima_file(suite: str = SUITE) -> str:
    """The name of a suite's shipped optima in ``ikbench/data``."""
    return f"suite-{suite}.json"


OPTIMA_FILE = optima_file()


@cache
def shipped_optima(suite: str = SUITE) -> dict:
    """A suite's shipped optima: ``{"suite", "provenance", "instances": {id: record}}`` (empty if not computed)."""
    path = resources.files("ikbench") / "data" / optima_file(suite)
    if not path.is_file():
        return {"suite": suite, "provenance": {}, "instances": {}}
    return json.loads(path.read_text())


def optimum(instance_id: str) -> float | None:
    """The shipped E* (N m) of an instance (of either suite), None when it has none."""
    suite = instance_id.rsplit("/", 1)[0] if instance_id.startswith(f"{CHAIN_SUITE}/") else SUITE
    record = shipped_optima(suite)["instances"].get(instance_id)
    return None if record is None else float(record["energy"])
