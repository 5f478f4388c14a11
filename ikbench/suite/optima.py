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
from typing import Any

import numpy as np

from ikbench import __version__
from ikbench.arm import Arm
from ikbench.files import write_atomic
from ikbench.suite.instances import SUITE, InstanceSpec, shipped_optima, specs

WIDE: tuple[tuple[int, int], ...] = ((192, 0), (192, 1), (48, 2), (48, 3))  # (starts, seed) of each search
VERIFY_RTOL = 1e-3  # a recomputed E* within 0.1% of the shipped one agrees


def wide_search(arm: Arm, spec: InstanceSpec, searches: Sequence[tuple[int, int]] = WIDE, workers: int = 1) -> dict:
    """E* of an instance by the searches ``(starts, seed)``, with its provenance (the samples too)."""
    from ikbench.optimize import optimize

    t0 = time.perf_counter()
    runs = []
    best = None
    for starts, seed in searches:
        opt = optimize(arm, spec.problem(), starts=starts, seed=seed, workers=workers)
        runs.append(
            {
                "starts": starts,
                "seed": seed,
                "energy": opt.energy,
                "status": opt.status,
                "local_optima": opt.local_optima,
            }
        )
        if opt.status != "infeasible" and (best is None or opt.energy < best.energy):
            best = opt
    if best is None:
        raise RuntimeError(f"{spec.id}: no search found a feasible trajectory")
    return {
        "id": spec.id,
        "name": spec.name,
        "target": list(spec.target),
        "energy": best.energy,
        "simple_energy": best.simple_energy,
        "constraint_violation": best.constraint_violation,
        "searches": runs,
        "elapsed_s": time.perf_counter() - t0,
        "samples": np.asarray(best.samples).tolist(),
    }


def provenance(arm: Arm, searches: Sequence[tuple[int, int]] = WIDE) -> dict:
    """How the shipped optima were found: the searches, the problem's settings, ikbench's version, the model."""
    return {
        "searches": [{"starts": s, "seed": k} for s, k in searches],
        "problem": {k: v for k, v in specs()[0].problem().to_dict().items() if k != "target"},
        "ikbench": __version__,
        "model_sha256": hashlib.sha256(arm.xml.encode()).hexdigest(),
        "note": "E* is the best optimum known, an upper bound on the true optimum",
    }


def compute_optima(
    path: str | Path,
    arm: Arm | None = None,
    ids: Sequence[str] | None = None,
    workers: int = 1,
    progress: Callable[[dict], None] | None = None,
) -> dict:
    """Wide searches of the suite's instances (``ids``: all), written to ``path`` as they finish
    (a file already there is resumed: its instances are kept)."""
    arm = arm or Arm.load()
    path = Path(path)
    data: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {"suite": SUITE, "instances": {}}
    data["provenance"] = provenance(arm)
    for spec in specs():
        if (ids is not None and spec.id not in ids) or spec.id in data["instances"]:
            continue
        record = wide_search(arm, spec, workers=workers)
        data["instances"][spec.id] = record
        write_atomic(path, json.dumps(data, indent=1) + "\n")
        if progress is not None:
            progress(record)
    return data


def verify(
    arm: Arm | None = None,
    ids: Sequence[str] | None = None,
    searches: Sequence[tuple[int, int]] = WIDE,
    workers: int = 1,
    progress: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Each shipped E* against the same searches run again: ``{id, shipped, recomputed, ratio, agrees}``."""
    arm = arm or Arm.load()
    shipped = shipped_optima()["instances"]
    rows = []
    for spec in specs():
        if ids is not None and spec.id not in ids:
            continue
        record = wide_search(arm, spec, searches, workers)
        known = shipped.get(spec.id, {}).get("energy")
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
