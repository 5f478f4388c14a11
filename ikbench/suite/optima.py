"""The suite's known optima E*: computed by a wide ``optimize`` search, shipped as data, verified.

A wide search is several :func:`ikbench.optimize.optimize` searches of one instance (:data:`WIDE`:
starts and seed of each); E* is the least feasible energy any of them finds, and its record keeps
the provenance: the searches, their energies, the local optima met, ikbench's version, the
model's hash. ``ikbench suite verify`` runs the same searches again and compares.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ikbench import __version__
from ikbench.arm import Arm
from ikbench.files import write_atomic
from ikbench.problem import FEASIBLE_M
from ikbench.suite.instances import CHAIN_SUITE, SUITE, InstanceSpec, shipped_optima, specs
from ikbench.workers import worker_count

if TYPE_CHECKING:
    from ikbench.optimize import Transcription
    from ikbench.robot import AnyArm

# The searches of a wide search: ("optimize", starts, seed) is ikbench optimize; ("memetic", population,
# seed) the CGA with exact reach and the memetic polish every 10 generations on the report's budget
# (it found lower optima than multi-start SLSQP on some instances, e.g. 06: 45.67 against 46.04).
# Many seeds rather than many starts: the random detours of a seed's starts find basins others miss
# (19: 39.04 by a 48-start search with seed 4, 39.41 by all four of seeds 0-3, 192 starts included).
Search = tuple[str, int, int]
WIDE: tuple[Search, ...] = (
    ("optimize", 192, 0),
    ("optimize", 192, 1),
    *(("optimize", 48, seed) for seed in range(2, 12)),
    ("memetic", 300, 0),
    ("memetic", 300, 1),
    ("memetic", 300, 2),
    # last, limit kicks from the best so far (as optimize ends), again from each better one, at most
    # 3 rounds: on 19 they found 39.006 where 34 searches had 39.041
    ("kicks", 3, 0),
)
# More searches where few of the wide ones reach E* (at most 4 of the 15 before the kicks, on 01, 06, 08,
# 19 and 22): each instance's record lists the searches it had.
DEEP: tuple[Search, ...] = (
    *(("optimize", 48, seed) for seed in range(12, 28)),
    ("memetic", 300, 3),
    ("memetic", 300, 4),
    ("memetic", 300, 5),
)
NOTE = "E* is the best optimum known, an upper bound on the true optimum; each instance lists its searches"
VERIFY_RTOL = 1e-3  # a recomputed E* within 0.1% of the shipped one agrees


def chain_searches(joints: int) -> tuple[Search, ...]:
    """The searches of an ``ikb-chain-1`` instance on an arm of ``joints`` joints: optimize searches whose
    starts shrink as a refinement's cost grows (a planar-40 refinement takes minutes on one core). Up to 10
    joints (planar 2-10, the Panda, the UR5e), two of 48 starts after one of 8: ``ikbench-optimize``'s suite
    runs (48 starts, seeds 0 and 1) found optima up to 4.7% below the 8-start search's on 6 of those 16;
    on planar-20, one of 8 after one of 2."""
    if joints <= 10:
        return (("optimize", 8, 0), ("optimize", 48, 0), ("optimize", 48, 1))
    if joints <= 20:
        return (("optimize", 2, 0), ("optimize", 8, 0))
    return (("optimize", 1, 0),)


def searches_of(spec: InstanceSpec) -> tuple[Search, ...]:
    """The default searches of an instance: :data:`WIDE` on ``ikb-phys-1``, :func:`chain_searches` on the chains."""
    if spec.suite == CHAIN_SUITE:
        from ikbench.robot import load_arm

        return chain_searches(load_arm(spec.model).joints)
    return WIDE


def one_search(arm: AnyArm, spec: InstanceSpec, search: Search, workers: int = 1) -> tuple[dict, np.ndarray | None]:
    """One search of an instance: its record (method, size, seed, energy, ...) and the samples of its optimum
    (None: it found no feasible one)."""
    method, size, seed = search
    record: dict[str, Any] = {"method": method, "size": size, "seed": seed}
    if method == "optimize":
        from ikbench.optimize import optimize

        opt = optimize(arm, spec.problem(), starts=size, seed=seed, workers=workers)
        record.update(energy=opt.energy, status=opt.status, local_optima=opt.local_optima)
        return record, None if opt.status == "infeasible" else np.asarray(opt.samples)
    if method == "memetic":
        from ikbench.config import make_config
        from ikbench.run import search as run_search
        from ikbench.suite.record import instance_settings

        settings = {**instance_settings(spec, seed), "algorithm": "cga", "reach": "exact", "polish": 10}
        outcome = run_search(make_config({**settings, "population": size}, arm), arm)
        record.update(energy=outcome.best.torque_rms, evaluations=outcome.evaluations)
        return record, np.asarray(outcome.best.q)
    raise ValueError(f"unknown search method {method!r}")


def kick_search(tr: Transcription, samples: np.ndarray, rounds: int) -> tuple[dict, np.ndarray]:
    """Limit kicks (:func:`~ikbench.optimize.starts.limit_kicks`) from an optimum's ``samples``, refined,
    again from each better one, for at most ``rounds`` rounds: the record and the best samples."""
    from ikbench.optimize.search import FULL_ITERATIONS, KICK_SPAN
    from ikbench.optimize.starts import limit_kicks
    from ikbench.optimize.transcription import refine

    best, energy, rounds_run = samples, float(tr.energy(samples)), 0
    while rounds_run < rounds:
        rounds_run += 1
        kicks = limit_kicks(best, tr.arm.lower, tr.arm.upper, KICK_SPAN)
        kicked = [refine(tr, s0, FULL_ITERATIONS, 1e-12) for s0 in kicks]
        better = [r for r in kicked if r.violation <= FEASIBLE_M and r.energy < energy * (1 - 1e-9)]
        if not better:
            break
        found = min(better, key=lambda r: r.energy)
        best, energy = found.samples, found.energy
    return {"method": "kicks", "size": rounds, "seed": 0, "energy": energy, "rounds": rounds_run}, best


def wide_search(
    arm: AnyArm, spec: InstanceSpec, searches: Sequence[Search] = WIDE, workers: int = 1, record: dict | None = None
) -> dict:
    """E* of an instance by ``searches``, with its provenance (the samples too); with ``record`` (an earlier
    wide search's), only the searches it lacks are run and its best stands unless beaten."""
    from ikbench.optimize import Transcription

    tr = Transcription(arm, spec.problem())
    out: dict[str, Any] = (
        dict(record)
        if record
        else {"id": spec.id, "name": spec.name, "target": list(spec.target), "searches": []}
        | ({"model": spec.model, "duration": spec.duration} if spec.suite == CHAIN_SUITE else {})
    )
    done = {(r["method"], r["size"], r["seed"]) for r in out["searches"]}
    t0 = time.perf_counter()
    for search in searches:
        if search in done:
            continue
        samples: np.ndarray | None
        if search[0] == "kicks":
            if "samples" not in out:
                continue
            result, samples = kick_search(tr, np.asarray(out["samples"]), search[1])
            result["seed"] = search[2]  # kicks draw nothing: the "seed" numbers a second pass
        else:
            result, samples = one_search(arm, spec, search, workers)
        out["searches"] = [*out["searches"], result]
        if samples is None:
            continue
        violation = float(np.sqrt(tr.error(samples)))
        energy = float(tr.energy(samples))
        if violation <= FEASIBLE_M and ("energy" not in out or energy < out["energy"]):
            simple = float(tr.energies(samples)[0])
            out.update(energy=energy, simple_energy=simple, constraint_violation=violation, samples=samples.tolist())
            out["found_by"] = dict(result)
    if "energy" not in out:
        raise RuntimeError(f"{spec.id}: no search found a feasible trajectory")
    out["elapsed_s"] = out.get("elapsed_s", 0.0) + time.perf_counter() - t0
    return out


def provenance(arm: AnyArm, searches: Sequence[Search] = WIDE, suite: str = SUITE) -> dict:
    """How the shipped optima were found: the searches, the problem's settings, ikbench's version, the model
    (on ``ikb-chain-1``: each arm's model, and the searches each instance lists)."""
    if suite == CHAIN_SUITE:
        from ikbench.robot import load_arm

        first = specs(suite)[0].problem().to_dict()
        return {
            "searches": "each instance lists its own (chain_searches: by the arm's joints)",
            "problem": {k: v for k, v in first.items() if k not in ("target", "start_deg", "duration")},
            "ikbench": __version__,
            "models_sha256": {
                name: hashlib.sha256(load_arm(name).xml.encode()).hexdigest()
                for name in dict.fromkeys(s.model for s in specs(suite))
            },
            "note": NOTE,
        }
    return {
        "searches": [{"method": m, "size": n, "seed": k} for m, n, k in searches],
        "more_searches": [{"method": m, "size": n, "seed": k} for m, n, k in DEEP],  # where few reach E*
        "problem": {k: v for k, v in specs()[0].problem().to_dict().items() if k != "target"},
        "ikbench": __version__,
        "model_sha256": hashlib.sha256(arm.xml.encode()).hexdigest(),
        "note": NOTE,
    }


def compute_optima(
    path: str | Path,
    arm: AnyArm | None = None,
    ids: Sequence[str] | None = None,
    workers: int = 1,
    progress: Callable[[dict], None] | None = None,
    searches: Sequence[Search] | None = None,
    suite: str = SUITE,
) -> dict:
    """Wide searches of the suite's instances (``ids``: all), written to ``path`` as they finish
    (a file already there is resumed: each instance's searches done are kept, the others run).
    ``searches``: None, each instance's own (:func:`searches_of`)."""
    from ikbench.robot import load_arm

    arm = arm or Arm.load()
    path = Path(path)
    data: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {"suite": suite, "instances": {}}
    data["provenance"] = provenance(arm, searches or WIDE, suite)
    for spec in specs(suite):
        if ids is not None and spec.id not in ids:
            continue
        own = arm if spec.model == "arm4dof" else load_arm(spec.model)
        record = wide_search(own, spec, searches or searches_of(spec), workers, record=data["instances"].get(spec.id))
        data["instances"][spec.id] = record
        write_atomic(path, json.dumps(data, indent=1) + "\n")
        if progress is not None:
            progress(record)
    return data


def verify(
    arm: AnyArm | None = None,
    ids: Sequence[str] | None = None,
    searches: Sequence[Search] | None = None,
    workers: int = 1,
    progress: Callable[[dict], None] | None = None,
    suite: str = SUITE,
) -> list[dict]:
    """Each shipped E* of ``suite`` against the same searches run again (``searches``; None: those its record
    lists): ``{id, shipped, recomputed, ratio, agrees}``."""
    from ikbench.robot import load_arm

    worker_count(workers)  # refused before any work
    arm = arm or Arm.load()
    shipped = shipped_optima(suite)["instances"]
    rows = []
    for spec in specs(suite):
        if ids is not None and spec.id not in ids:
            continue
        mine = shipped.get(spec.id, {})
        listed = [(r["method"], r["size"], r["seed"]) for r in mine.get("searches", [])]
        own = arm if spec.model == "arm4dof" else load_arm(spec.model)
        record = wide_search(own, spec, searches if searches is not None else listed or searches_of(spec), workers)
        known = mine.get("energy")
        ratio = record["energy"] / known if known else None
        row = {
            "id": spec.id,
            "shipped": known,
            "recomputed": record["energy"],
            "ratio": ratio,
            "agrees": ratio is not None and abs(ratio - 1.0) <= VERIFY_RTOL,
            "new_best": ratio is not None and ratio < 1.0 - VERIFY_RTOL,
        }
        rows.append(row)
        if progress is not None:
            progress(row)
    return rows
