"""A suite run's anytime data as IOHprofiler data (the layout of IOHexperimenter's Analyzer logger), which
IOHanalyzer and ``iohinspector`` read, written from the runs' trace records.

Made to be merged with anyone's: the function id is the instance's number in its suite (the same in every
run, whatever its subset or order), the function name ``ikb_phys_1_07``, the suite ``ikb-phys-1``, the
instance that number again, the algorithm its own name, with its formulation and budget as experiment
attributes. Each seed is one run, its best point ``x`` and every improving evaluation at its own number,
the value logged the precision f / E* - 1 of the best reaching torque RMS (``inf`` at evaluation 1 when no
point reached yet: each run's lines start at evaluation 1, which is how readers tell runs apart).

Each algorithm's folder is rewritten whole from its records (to a temporary folder, then swapped in), and
only the algorithms of the records given: another algorithm's folder, and any other file under the root,
is never touched.
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Sequence
from pathlib import Path

from ikbench.files import inside
from ikbench.suite.instances import CHAIN_SUITE, SUITE, optimum, spec

# The IOHexperimenter version whose file layout this is (its readers key on the layout, not on the writer).
IOH_FORMAT_VERSION = "0.3.14"


CHAIN_FUNCTIONS = 100  # the function id of ikb-chain-1/00: the two suites' ids never meet


def function_id(instance_id: str) -> int:
    """The IOHprofiler function id of an instance: its number in its suite (``ikb-phys-1/07`` -> 7),
    ``ikb-chain-1``'s from :data:`CHAIN_FUNCTIONS` (``ikb-chain-1/07`` -> 107)."""
    s = spec(instance_id)
    return s.number + (CHAIN_FUNCTIONS if s.suite == CHAIN_SUITE else 0)


def function_name(instance_id: str) -> str:
    """``ikb-phys-1/07`` -> ``ikb_phys_1_07`` (a name IOHanalyzer keeps in file names)."""
    return instance_id.replace("-", "_").replace("/", "_")


def _value(energy: float, known: float) -> str:
    return f"{energy / known - 1.0:.12g}"


def _run_lines(record: dict, known: float) -> list[str]:
    """One run's lines of a .dat file: its header, evaluation 1, each improvement, its last evaluation."""
    trace = [(int(e), float(v)) for e, v in record["trace"]]
    last = min(int(record["evaluations"]), int(record["budget"]))
    lines = ["evaluations raw_y"]
    if not trace or trace[0][0] > 1:
        lines.append("1 inf")
    lines += [f"{e} {_value(v, known)}" for e, v in trace]
    if trace and last > trace[-1][0]:
        lines.append(f"{last} {_value(trace[-1][1], known)}")
    return lines


def _write_algorithm(folder: Path, name: str, records: Sequence[dict]) -> None:
    """``folder`` (new) with one JSON file and one .dat file per instance of ``name``'s records."""
    folder.mkdir(parents=True)
    first = records[0]
    suite = first.get("suite", SUITE)
    info = f"ikbench suite {suite}, formulation {first.get('formulation', '?')}, budget {first['budget']}"
    for instance_id in sorted({r["instance"] for r in records}):
        runs = sorted((r for r in records if r["instance"] == instance_id), key=lambda r: r["seed"])
        fid, fname, known = function_id(instance_id), function_name(instance_id), optimum(instance_id)
        assert known is not None  # checked by write_ioh
        by_dimension: dict[int, list[dict]] = {}
        for r in runs:
            by_dimension.setdefault(int(r.get("dimension", len(r.get("best_x") or [])) or 0), []).append(r)
        scenarios = []
        for dimension, group in sorted(by_dimension.items()):
            data = Path(f"data_f{fid}_{fname}") / f"IOHprofiler_f{fid}_DIM{dimension}.dat"
            (folder / data.parent).mkdir(exist_ok=True)
            lines = [line for r in group for line in _run_lines(r, known)]
            (folder / data).write_text("\n".join(lines) + "\n")
            scenarios.append({"dimension": dimension, "path": str(data), "runs": [_run(r, known) for r in group]})
        meta = {
            "version": IOH_FORMAT_VERSION,
            "suite": spec(instance_id).suite,
            "function_id": fid,
            "function_name": fname,
            "maximization": False,
            "algorithm": {"name": name, "info": info},
            "experiment_attributes": [{"formulation": str(first.get("formulation", "?"))}, {"budget": first["budget"]}],
            "attributes": ["evaluations", "raw_y"],
            "scenarios": scenarios,
        }
        (folder / f"IOHprofiler_f{fid}_{fname}.json").write_text(json.dumps(meta, indent=1) + "\n")


def _run(record: dict, known: float) -> dict:
    """A run's entry in the JSON file: its instance, evaluations, seed and best point."""
    trace = record["trace"]
    best = (
        {"evals": int(trace[-1][0]), "y": float(_value(trace[-1][1], known)), "x": list(record.get("best_x") or [])}
        if trace
        else {"evals": 0, "y": math.inf, "x": []}
    )
    number = function_id(record["instance"])
    return {
        "instance": number,
        "evals": min(record["evaluations"], record["budget"]),
        "seed": record["seed"],
        "best": best,
    }


def write_ioh(root: Path, records: Sequence[dict]) -> Path:
    """The records' IOHprofiler data under ``root``: one folder per algorithm, rewritten whole from its
    records; the folders of algorithms not in ``records`` and anything else there are left as they are."""
    from ikbench.errors import InputError

    for record in records:
        if not optimum(record["instance"]):
            raise InputError(f"{record['instance']} has no shipped optimum: its precision is not defined")
    root.mkdir(parents=True, exist_ok=True)
    for name in sorted({r["algorithm"] for r in records}):
        final, tmp, old = (inside(root, root / n) for n in (name, f".{name}.partial", f".{name}.old"))
        for leftover in (tmp, old):
            shutil.rmtree(leftover, ignore_errors=True)
        _write_algorithm(tmp, name, [r for r in records if r["algorithm"] == name])
        if final.exists():
            final.rename(old)
        tmp.rename(final)
        shutil.rmtree(old, ignore_errors=True)
    return root
