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

E* of each instance ships as data (``ikbench/data/suite-ikb-phys-1.json``) with its provenance:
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
from ikbench.problem import Problem

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

SUITE = "ikb-phys-1"
START_DEG = (90.0, -30.0, 30.0, -20.0)  # the report's start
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


@dataclass(frozen=True)
class InstanceSpec:
    """One instance of the suite: its id, name and target (m)."""

    id: str  # "ikb-phys-1/07"
    name: str  # "report", "spiral-12"
    target: tuple[float, float, float]

    @property
    def number(self) -> int:
        """The instance's number in its suite (``ikb-phys-1/07`` -> 7)."""
        return int(self.id.rsplit("/", 1)[1])

    def problem(self) -> Problem:
        """The physical benchmark's problem at this target."""
        return physical_problem(self.target)


def physical_problem(target: tuple[float, ...]) -> Problem:
    """The physical benchmark at ``target`` (m): rest, 4 nodes, torque RMS, the report's start, T = 1 s, N = 20."""
    start = tuple(math.radians(a) for a in START_DEG)
    return Problem(start, tuple(float(v) for v in target), 20, 1.0, "rest", "torque-rms", 4)


def _spiral(arm: AnyArm) -> list[tuple[float, float, float]]:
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


@cache
def specs() -> tuple[InstanceSpec, ...]:
    """Every instance of the suite, in id order (the named ones first)."""
    arm = Arm.load()
    targets = [*NAMED.items(), *((f"spiral-{k:02d}", t) for k, t in enumerate(_spiral(arm)))]
    return tuple(InstanceSpec(f"{SUITE}/{i:02d}", name, t) for i, (name, t) in enumerate(targets))


def spec(key: str | int) -> InstanceSpec:
    """An instance by id (``ikb-phys-1/07``), number (7 or "07") or name (``report``); InputError otherwise."""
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


OPTIMA_FILE = f"suite-{SUITE}.json"


@cache
def shipped_optima() -> dict:
    """The shipped optima: ``{"suite", "provenance", "instances": {id: record}}`` (empty if not computed)."""
    path = resources.files("ikbench") / "data" / OPTIMA_FILE
    if not path.is_file():
        return {"suite": SUITE, "provenance": {}, "instances": {}}
    return json.loads(path.read_text())


def optimum(instance_id: str) -> float | None:
    """The shipped E* (N m) of an instance, None when it has none."""
    record = shipped_optima()["instances"].get(instance_id)
    return None if record is None else float(record["energy"])
