"""Grading against the reference optimum: a run's problem, the on-disk cache of E*, the reference block.

A GA result is graded by ``optimality_ratio`` = E / E*, E the energy the solver
optimised and E* the reference optimum of the same problem (:mod:`ikbench.optimize`),
beside the distance to the target: a result that does not reach the target
(:data:`~ikbench.problem.REACHED_M`) solved a different (easier) problem, and the block says so.

The reference is computed once per distinct problem and kept as JSON under the cache
folder (``$IKBENCH_CACHE``, else ``$XDG_CACHE_HOME/ikbench/reference``, else
``~/.cache/ikbench/reference``). Its key hashes every setting that defines the problem,
the search (starts, seed), ikbench's version and the model file's text: a change of
any of them computes a new reference.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, overload

from ikbench import __version__
from ikbench.fitness import dense_torque_rms
from ikbench.optimize import DEFAULT_STARTS
from ikbench.problem import REACHED_M, Problem, distance_mm

if TYPE_CHECKING:
    from ikbench.optimize import Optimum
    from ikbench.robot import AnyArm

COMPARABLE_MM = REACHED_M * 1000.0  # a result farther than this from the target is not comparable to E*
CACHE_FORMAT = 7  # bumped when a search finds other optima for the same key (CHANGELOG)


def cache_dir() -> Path:
    """The folder of cached reference optima."""
    if os.environ.get("IKBENCH_CACHE"):
        return Path(os.environ["IKBENCH_CACHE"])
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return root / "ikbench" / "reference"


def cache_key(problem: Problem, arm: AnyArm, starts: int, seed: int) -> str:
    """The hash of everything a reference optimum depends on."""
    ident = {
        "format": CACHE_FORMAT,
        "ikbench": __version__,
        "model_sha256": hashlib.sha256(arm.xml.encode()).hexdigest(),
        "problem": problem.to_dict(),
        "starts": starts,
        "seed": seed,
    }
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:32]


def optimum_record(arm: AnyArm, opt: Optimum) -> dict:
    """What is kept of an optimum: its figures, how it was searched, the baseline and its samples."""
    return {
        "problem": opt.problem.to_dict(),
        "energy": opt.energy,
        "simple_energy": opt.simple_energy,
        "torque_rms": opt.torque_rms,
        "torque_rms_dense": dense_torque_rms(arm, opt.trajectory),
        "error": opt.error,
        "distance_mm": distance_mm(opt.error),
        "status": opt.status,
        **opt.search(),
        "elapsed_s": opt.elapsed_s,
        "samples": opt.samples.tolist(),
    }


@overload
def reference_optimum(
    arm: AnyArm, problem: Problem, starts: int = ..., seed: int = ..., use_cache: bool = ..., should_stop: None = None
) -> dict: ...
@overload
def reference_optimum(
    arm: AnyArm,
    problem: Problem,
    starts: int = ...,
    seed: int = ...,
    use_cache: bool = ...,
    should_stop: Callable[[], bool] | None = ...,
) -> dict | None: ...
def reference_optimum(
    arm: AnyArm,
    problem: Problem,
    starts: int = DEFAULT_STARTS,
    seed: int = 0,
    use_cache: bool = True,
    should_stop: Callable[[], bool] | None = None,
) -> dict | None:
    """The reference record of ``problem`` (:func:`optimum_record`), from the cache if there (``cached`` says);
    None when ``should_stop`` stopped its search (an unfinished search is neither returned nor cached)."""
    path = cache_dir() / f"{cache_key(problem, arm, starts, seed)}.json"
    if use_cache and path.is_file():
        try:
            cached = json.loads(path.read_text())
        except (OSError, ValueError, UnicodeDecodeError):
            cached = None
        if _sound(cached, problem):
            return {**cached, "cached": True}
        # a damaged or foreign entry is never trusted: it is recomputed and replaced below
    from ikbench.optimize import optimize

    found = optimize(arm, problem, starts=starts, seed=seed, should_stop=should_stop)
    if found.interrupted:
        return None
    record = optimum_record(arm, found)
    if use_cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile("w", dir=path.parent, delete=False, suffix=".tmp") as f:
                json.dump(record, f)
            os.replace(f.name, path)
        except OSError:
            pass  # an unwritable cache only costs time
    return {**record, "cached": False}


def _number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _sound(record: object, problem: Problem) -> bool:
    """Whether a cache entry is a whole reference record of ``problem`` (it may have been edited,
    truncated or written by something else: only a complete, finite record is used)."""
    if not isinstance(record, dict) or record.get("problem") != json.loads(json.dumps(problem.to_dict())):
        return False
    baseline = record.get("baseline")
    samples = record.get("samples")
    return (
        all(_number(record.get(k)) for k in _RECORD_NUMBERS)
        and record["energy"] > 0
        and isinstance(baseline, dict)
        and all(_number(baseline.get(k)) for k in ("energy", "simple_energy", "torque_rms", "error"))
        and isinstance(record.get("status"), str)
        and isinstance(samples, list)
        and len(samples) == problem.samples
        and all(isinstance(row, list) and len(row) == 4 and all(map(_number, row)) for row in samples)
    )


_RECORD_NUMBERS = ("energy", "simple_energy", "torque_rms", "torque_rms_dense", "error", "distance_mm")


def grade(energy: float, distance: float, reference: dict) -> dict:
    """The ``reference`` block of a summary of a result of ``energy`` ending ``distance`` mm from the target:
    E* and its figures, the baseline, and E / E*."""
    e_star = float(reference["energy"])
    ratio = energy / e_star if e_star > 0 else float("inf")
    comparable = distance <= COMPARABLE_MM
    block = {k: v for k, v in reference.items() if k not in ("samples", "problem")}
    block["optimality_ratio"] = ratio
    block["comparable"] = comparable
    if not comparable:
        block["note"] = (
            f"the result ends {distance:.1f} mm from the target (> {COMPARABLE_MM:g} mm): it solved an easier "
            f"problem than E* (exact reach), so optimality_ratio {ratio:.3g} flatters it"
        )
    return block
