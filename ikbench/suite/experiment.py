"""A suite experiment (``ikbench suite run``): instances x algorithms x seeds, each run's log and its
anytime trace, resumable, on local processes or a Dask cluster, and the IOHprofiler data of them all.

The contenders are the peers (:data:`~ikbench.suite.peers.PEERS`) and ikbench's own algorithms
(:data:`~ikbench.suite.natives.NATIVES`), every one an adapter ``(instance, seed)`` that evaluates
through the instance: one counter, one budget, one anytime record for all. Every run writes
``<out>/runs/<algorithm>/<instance>-s<seed>/`` with its ``run.mcap`` and ``trace.json`` (the
evaluations at which the best reaching torque RMS improved; written last, so a folder without it
is a run cut off, and run again on a resume). ``<out>/ioh/`` holds every run's trace in the folder as
IOHprofiler data (:mod:`ikbench.suite.iohdata`), one folder per algorithm.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ikbench.errors import InputError
from ikbench.evaluation import MAX_BUDGET, REPORT_BUDGET, BudgetExhausted, Interrupted, check_budget
from ikbench.files import exclusive, inside, prepare_out_dir, read_regular, writable_file, write_atomic
from ikbench.suite import external
from ikbench.suite.instance import FORMULATIONS, Instance, beats_optimum, formulation_on
from ikbench.suite.instances import CHAIN_SUITE, SUITE, SUITES, optimum, spec, specs
from ikbench.suite.iohdata import write_ioh
from ikbench.suite.natives import NATIVES
from ikbench.suite.peers import PEERS, Peer, missing_library
from ikbench.workers import DASK_LOG_NAME, check_scheduler, halted, run_on_dask, schedule, worker_count

TRACE_NAME = "trace.json"
MAX_SEED = 2**32 - 2  # nevergrad's and cma's seeds are 32-bit (cma's is the seed + 1)
MAX_SEEDS = 1000  # seeds in one suite run
DEFAULT_SEEDS = (0, 1, 2, 3, 4)
MAX_RECORD_BYTES = 64 << 20  # a trace record: its improvements (a few hundred points, at most the budget)

_NUMBER_OR_NULL = {"type": ["number", "null"]}
# A run's trace record (trace.json), as run_cell writes it: checked whenever one is read back.
RECORD_SCHEMA = {
    "type": "object",
    "required": ["suite", "algorithm", "instance", "seed", "budget", "evaluations", "trace", "best_energy", "log"],
    "properties": {
        "suite": {"enum": list(SUITES)},
        "algorithm": {"type": "string", "pattern": "^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$"},
        "formulation": {"enum": list(FORMULATIONS)},
        "library": {"type": "string", "maxLength": 100},
        "dimension": {"type": "integer", "minimum": 1, "maximum": 100_000},
        "best_x": {"type": ["array", "null"], "items": {"type": "number"}, "maxItems": 100_000},
        "instance": {"type": "string", "maxLength": 200},
        "seed": {"type": "integer", "minimum": 0, "maximum": MAX_SEED},
        "budget": {"type": "integer", "minimum": 1, "maximum": MAX_BUDGET},
        "evaluations": {"type": "integer", "minimum": 0},
        "over_budget": {"type": "boolean"},
        "trace": {
            "type": "array",
            "items": {
                "type": "array",
                "prefixItems": [{"type": "integer", "minimum": 1}, {"type": "number", "minimum": 0}],
                "minItems": 2,
                "maxItems": 2,
            },
        },
        "best_energy": {"type": ["number", "null"], "minimum": 0},
        "optimum": _NUMBER_OR_NULL,
        "precision": _NUMBER_OR_NULL,
        "new_best_known": {"type": "boolean"},
        "wall_s": {"type": "number", "minimum": 0},
        "log": {"type": ["string", "null"], "maxLength": 4096},
    },
}


CONTENDERS = {**PEERS, **NATIVES}  # every contender an adapter (instance, seed) -> None


def contender_of(name: str | Peer) -> Peer:
    """The contender named ``name`` (the suite's, or an outside optimiser registered in this process)."""
    if isinstance(name, Peer):
        return name
    found = CONTENDERS.get(name) or external.registered(name)
    if found is None:
        raise InputError(
            f"no algorithm {name!r}; the suite's: {', '.join(CONTENDERS)}; or an optimiser of yours as module:callable"
        )
    return found


def record_formulation(record: dict) -> str:
    """The formulation a run's results are held to (a record before it was written in: its contender's)."""
    return record.get("formulation") or CONTENDERS[record["algorithm"]].formulation


def check_contenders(names: Sequence[str]) -> None:
    """InputError for a name that is no contender, or a peer whose library is not installed."""
    for name in names:
        peer = contender_of(name)
        if peer.library != external.EXTERNAL_LIBRARY and (missing := missing_library(peer)):
            raise InputError(missing)


def contenders(
    algorithms: Sequence[str | Callable[..., object]], name: str | None = None, formulation: str | None = None
) -> list[str]:
    """The names of ``algorithms``: the suite's by name, an outside optimiser by its import path
    (``module:callable``) or as a callable, registered under ``name`` (one outside optimiser only) in
    ``formulation``."""
    outside = [a for a in algorithms if callable(a) or external.is_import_path(str(a))]
    if (name is not None or formulation is not None) and len(outside) != 1:
        raise InputError(f"--name and --formulation name one outside optimiser; {len(outside)} given")
    return [external.contender(a, name, formulation).name if a in outside else str(a) for a in algorithms]


def run_cell(
    name: str | Peer, instance_id: str, seed: int, budget: int, folder: str, stop: Callable[[], bool] | None = None
) -> dict | None:
    """One run of ``name`` on an instance into ``folder`` (a leftover there is replaced): its trace record,
    or None when ``stop()`` (default: this worker's pool was stopped) ended it between two batches (the
    folder then has no trace and is run again on a resume).

    Top level and picklable: what the worker processes or Dask workers execute.
    """
    out = Path(folder)
    if out.exists():
        shutil.rmtree(out)
    s = spec(instance_id)
    t0 = time.perf_counter()
    contender = contender_of(name)
    name = contender.name
    formulation = formulation_on(contender.formulation, s)
    instance = Instance(s, formulation, budget)
    instance.counter.interrupt = stop if stop is not None else halted
    try:
        contender.run(instance, seed)
    except (Interrupted, BudgetExhausted):  # a peer ends on them as on its budget; a native's driver raises one
        pass
    except Exception as exc:  # a library's own failure: named in one line, the runs done so far kept
        raise InputError(
            f"{name} raised {type(exc).__name__} on {s.id} (seed {seed}): {str(exc)[:200]}; "
            "the runs already complete are kept (a re-run resumes)"
        ) from None
    if instance.counter.interrupted:
        return None
    log = Path(instance.write_log(out, name, seed)["log"]).name if instance.improvements else None
    spent = instance.evaluations
    within = [m for m in instance.improvements if m.evaluations <= budget]  # the anytime data stops at the budget
    best = within[-1].energy if within else None
    known = optimum(s.id)
    record = {
        "suite": s.suite,
        "algorithm": name,
        "instance": s.id,
        "seed": seed,
        "formulation": formulation,
        "library": contender.library,
        "dimension": instance.dimension,
        "budget": budget,
        "evaluations": spent,
        "over_budget": spent > budget,
        "trace": [[m.evaluations, m.energy] for m in within],
        "best_energy": best,
        "best_x": within[-1].x.tolist() if within else None,
        "optimum": known,
        "precision": (best / known - 1.0) if best is not None and known else None,
        "new_best_known": beats_optimum(best, known, formulation),
        "wall_s": time.perf_counter() - t0,
        "log": log,  # relative to the record's folder: a results folder can be moved, copied, archived
    }
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / TRACE_NAME, json.dumps(record, indent=1) + "\n")
    return record


def _cell_task(task: tuple[int, tuple]) -> dict | None:
    return run_cell(*task[1])


def cell_dir(out: Path, name: str, instance_id: str, seed: int) -> Path:
    """``<out>/runs/<algorithm>/<instance number>-s<seed>`` (``c<number>``: an ``ikb-chain-1`` instance's)."""
    s = spec(instance_id)
    return out / "runs" / name / f"{'c' if s.suite == CHAIN_SUITE else ''}{s.number:02d}-s{seed}"


def read_record(path: Path) -> dict:
    """The trace record at ``path``, checked (:data:`RECORD_SCHEMA`, a known algorithm and instance, a trace
    within the budget), its ``log`` as a path; InputError naming the file and the field otherwise."""
    from ikbench.inputs import check_schema

    data = read_regular(path, "trace record", MAX_RECORD_BYTES)
    try:
        record = json.loads(data.decode("utf-8"))
    except ValueError:  # and UnicodeDecodeError
        raise InputError(f"{path} is not a trace record of ikbench suite run (not JSON)") from None
    check_schema(record, RECORD_SCHEMA, f"{path} (a trace record of ikbench suite run)")
    if record["algorithm"] not in CONTENDERS and record.get("library") != external.EXTERNAL_LIBRARY:
        raise InputError(f"{path}: algorithm {record['algorithm'][:40]!r} is none of the suite's")
    if spec(record["instance"]).id != record["instance"]:
        raise InputError(f"{path}: instance {record['instance'][:40]!r} is not an instance id")
    evaluations = [e for e, _ in record["trace"]]
    if any(e > record["budget"] for e in evaluations) or evaluations != sorted(evaluations):
        raise InputError(f"{path}: trace: evaluations must rise within the budget of {record['budget']}")
    if any(not math.isfinite(v) for _, v in record["trace"]):
        raise InputError(f"{path}: trace: torque RMS values must be finite")
    if record["log"] is not None:  # written relative to the record's folder; an absolute one from before
        log = path.parent / Path(record["log"]).name
        writable_file(log)  # a regular file, never a link, a FIFO or a device
        record["log"] = str(log)
    return record


def read_records(out: str | Path) -> list[dict]:
    """Every complete run's trace record under ``out`` (sorted by algorithm, instance, seed), each checked
    (:func:`read_record`); InputError for a link in ``runs/``, or a record that is not one."""
    out = Path(out)
    runs = out / "runs"
    if not runs.is_dir() or runs.is_symlink():
        inside(out, runs)
        return []
    records = []
    for algorithm in sorted(runs.iterdir()):
        for cell in sorted(inside(out, algorithm).iterdir()) if algorithm.is_dir() else []:
            path = inside(out, cell) / TRACE_NAME
            if cell.is_dir() and (path.exists() or path.is_symlink()):
                records.append(read_record(path))
    return records


def suite_run(
    algorithms: Sequence[str | Callable[..., object]],
    out_dir: str | Path,
    instances: Sequence[str] | None = None,
    seeds: Sequence[int] = DEFAULT_SEEDS,
    budget: int = REPORT_BUDGET,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    name: str | None = None,
    formulation: str | None = None,
    suite: str = SUITE,
) -> dict:
    """Run every (algorithm, instance, seed) not already complete in ``out_dir``, then write the IOHprofiler
    data of every complete run to ``out_dir/ioh``. Returns the counts, the paths and the wall time.
    ``instances``: ids, numbers or names (default: every instance of ``suite``; a box-bounded contender
    solves a chain instance's report formulation, :func:`~ikbench.suite.instance.formulation_on`).

    ``algorithms``: the suite's contenders by name, and outside optimisers (:func:`contenders`) by their
    import path (``module:callable``) or as callables, ``name`` and ``formulation`` naming the one given."""
    algorithms = contenders(algorithms, name, formulation)
    check_contenders(algorithms)
    check_budget(budget)
    for peer in map(contender_of, algorithms):
        if budget < peer.min_budget:
            raise InputError(
                f"{peer.name} needs a budget of at least {peer.min_budget} (its first generation), got {budget}"
            )
    if scheduler is not None and workers is not None:
        raise InputError("--workers with --scheduler: the Dask cluster decides how many workers run; give one of them")
    if scheduler is None:
        worker_count(workers)  # refused before the folder is made
    else:
        check_scheduler(scheduler)
    if len(seeds) > MAX_SEEDS:
        raise InputError(f"at most {MAX_SEEDS} seeds in one suite run, got {len(seeds)}")
    for seed in seeds:
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
            raise InputError(
                f"a seed must be a whole number in [0, {MAX_SEED}] (every peer's library takes it), got {seed!r}"
            )
    chosen = [spec(i).id for i in instances] if instances else [s.id for s in specs(suite)]
    on_chain = [i for i in chosen if spec(i).suite == CHAIN_SUITE]
    for peer in map(contender_of, algorithms):
        if on_chain and peer.library == "ikbench" and peer.formulation == "exact":
            raise InputError(
                f"{peer.name} reaches exactly by the 4-DOF arm's closed-form IK set; it does not run on {on_chain[0]} "
                "(ikbench-cga, ikbench-nsga2 and ikbench-optimize do)"
            )
    unknown = [i for i in chosen if not optimum(i)]
    if unknown:
        raise InputError(f"{unknown[0]} has no shipped optimum: its precision is not defined (nothing was run)")
    for what, values in (("algorithm", algorithms), ("instance", chosen), ("seed", seeds)):
        repeated = sorted(str(v) for v, n in Counter(values).items() if n > 1)
        if repeated:
            raise InputError(f"{what} given twice: {', '.join(repeated)}")
    if not algorithms or not seeds:
        raise InputError("a suite run needs at least one algorithm and one seed")
    out = prepare_out_dir(out_dir).resolve()
    with exclusive(out, "ikbench suite run"):
        t0 = time.perf_counter()
        cells = [(a, i, s) for s in seeds for i in chosen for a in algorithms]  # a seed of each first
        tasks, reused = [], 0
        for k, (a, i, s) in enumerate(cells):
            folder = inside(out, cell_dir(out, a, i, s))
            record = _complete(folder, budget)
            if record is None:
                tasks.append((k, (a, i, s, budget, str(folder))))
            else:
                reused += 1
        done = [reused]
        stop = should_stop or (lambda: False)

        def finished(_: int, record: dict | None) -> list:
            if record is None:  # stopped between two of its batches: run again on a resume
                return []
            done[0] += 1
            if progress is not None:
                progress(done[0], len(cells))
            return []

        if progress is not None:
            progress(done[0], len(cells))
        if scheduler is not None:  # an outside contender travels as itself: a Dask worker has no registry
            shipped = [(k, (contender_of(task[0]), *task[1:])) for k, task in tasks]
            run_on_dask(shipped, run_cell, scheduler, stop, finished, out / DASK_LOG_NAME)
        else:
            n = worker_count(workers, len(tasks))

            def here(task: tuple[int, tuple]) -> dict | None:
                name, instance_id, seed, cell_budget, folder = task[1]
                return run_cell(name, instance_id, seed, cell_budget, folder, stop)

            schedule(tasks, here, _cell_task, finished, stop, n)
        everyone = read_records(out)  # the IOHprofiler data of every run here: another's is never dropped
        ioh = write_ioh(out / "ioh", everyone)
        records = [r for r in everyone if (r["algorithm"], r["instance"], r["seed"]) in set(cells)]
        return {
            "status": "completed" if len(records) == len(cells) else "interrupted",
            "out": str(out),
            "runs": len(records),
            "reused": reused,
            "ioh": str(ioh),
            "wall_s": time.perf_counter() - t0,
            "new_best_known": new_bests(records),
        }


def new_bests(records: Sequence[dict]) -> list[dict]:
    """The runs below the shipped E* of their instance (as shipped now), reaching to 1 micrometre (not the
    report formulation's 1 mm): each a new best known, as E* is only an upper bound."""
    out = []
    for r in records:
        known = optimum(r["instance"])
        if beats_optimum(r["best_energy"], known, record_formulation(r)):
            out.append({k: r[k] for k in ("algorithm", "instance", "seed", "best_energy", "log")} | {"optimum": known})
    return out


def _complete(folder: Path, budget: int) -> dict | None:
    """The trace record of a complete run in ``folder`` with this budget; None: run it (again)."""
    path = folder / TRACE_NAME
    if not (path.exists() or path.is_symlink()):
        return None
    record = read_record(path)
    if record["budget"] != budget:
        raise InputError(
            f"{path} was run with budget {record.get('budget')}, this run asks {budget}; "
            "use another --out (nothing was overwritten)"
        )
    return record


def anytime(record: dict) -> np.ndarray:
    """Best-so-far torque RMS after each evaluation 1..budget ``(budget,)`` (inf before one reaches)."""
    values = np.full(record["budget"], math.inf)
    for e, v in record["trace"]:
        values[e - 1 :] = v
    return values
