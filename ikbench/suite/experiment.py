"""A suite experiment (``ikbench suite run``): instances x algorithms x seeds, each run's log and its
anytime trace, resumable, on local processes or a Dask cluster, and the IOHprofiler data of them all.

The contenders are the peers (:data:`~ikbench.suite.peers.PEERS`) and ikbench's own algorithms
(:data:`~ikbench.suite.natives.NATIVES`), every one an adapter ``(instance, seed)`` that evaluates
through the instance: one counter, one budget, one anytime record for all. Every run writes
``<out>/runs/<algorithm>/<instance>-s<seed>/`` with its ``run.mcap`` and ``trace.json`` (the
evaluations at which the best reaching torque RMS improved; written last, so a folder without it
is a run cut off, and run again on a resume). ``<out>/ioh/`` holds the traces as IOHprofiler data,
written by the ``ioh`` package's logger, one folder per algorithm.
"""

from __future__ import annotations

import importlib.util
import json
import math
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ikbench.errors import InputError
from ikbench.evaluation import REPORT_BUDGET, check_budget
from ikbench.files import exclusive, prepare_out_dir, write_atomic
from ikbench.suite.instance import Instance, beats_optimum
from ikbench.suite.instances import SUITE, optimum, spec, specs
from ikbench.suite.natives import NATIVES
from ikbench.suite.peers import PEERS, missing_library
from ikbench.workers import run_on_dask, schedule, worker_count

if TYPE_CHECKING:
    pass

TRACE_NAME = "trace.json"
MAX_SEED = 2**32 - 2  # nevergrad's and cma's seeds are 32-bit (cma's is the seed + 1)
DEFAULT_SEEDS = (0, 1, 2, 3, 4)


CONTENDERS = {**PEERS, **NATIVES}  # every contender an adapter (instance, seed) -> None


def contender_formulation(name: str) -> str:
    """The formulation a contender's results are held to."""
    return CONTENDERS[name].formulation


def check_contenders(names: Sequence[str]) -> None:
    """InputError for a name that is no contender, or a peer whose library is not installed."""
    for name in names:
        if name not in CONTENDERS:
            raise InputError(f"no algorithm {name!r}; the suite's: {', '.join(CONTENDERS)}")
        if missing := missing_library(CONTENDERS[name]):
            raise InputError(missing)


def run_cell(name: str, instance_id: str, seed: int, budget: int, folder: str) -> dict:
    """One run of ``name`` on an instance into ``folder`` (a leftover there is replaced): its trace record.

    Top level and picklable: what the worker processes or Dask workers execute.
    """
    out = Path(folder)
    if out.exists():
        shutil.rmtree(out)
    s = spec(instance_id)
    t0 = time.perf_counter()
    contender = CONTENDERS[name]
    instance = Instance(s, contender.formulation, budget)
    contender.run(instance, seed)
    log = str(instance.write_log(out, name, seed)["log"]) if instance.improvements else None
    points, spent = instance.trace(), instance.evaluations
    within = [(e, v) for e, v in points if e <= budget]  # the anytime data stops at the budget
    best = within[-1][1] if within else None
    known = optimum(s.id)
    record = {
        "suite": SUITE,
        "algorithm": name,
        "instance": s.id,
        "seed": seed,
        "budget": budget,
        "evaluations": spent,
        "over_budget": spent > budget,
        "trace": [[e, v] for e, v in within],
        "best_energy": best,
        "optimum": known,
        "precision": (best / known - 1.0) if best is not None and known else None,
        "new_best_known": beats_optimum(best, known, contender_formulation(name)),
        "wall_s": time.perf_counter() - t0,
        "log": log,
    }
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / TRACE_NAME, json.dumps(record, indent=1) + "\n")
    return record


def _cell_task(task: tuple[int, tuple]) -> dict:
    return run_cell(*task[1])


def cell_dir(out: Path, name: str, instance_id: str, seed: int) -> Path:
    """``<out>/runs/<algorithm>/<instance number>-s<seed>``."""
    return out / "runs" / name / f"{instance_id.rsplit('/', 1)[1]}-s{seed}"


def read_records(out: str | Path) -> list[dict]:
    """Every complete run's trace record under ``out`` (sorted by algorithm, instance, seed)."""
    records = []
    for path in sorted(Path(out).glob(f"runs/*/*/{TRACE_NAME}")):
        try:
            records.append(json.loads(path.read_text()))
        except (OSError, ValueError):
            continue  # unreadable: that run is run again
    return records


def suite_run(
    algorithms: Sequence[str],
    out_dir: str | Path,
    instances: Sequence[str] | None = None,
    seeds: Sequence[int] = DEFAULT_SEEDS,
    budget: int = REPORT_BUDGET,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> dict:
    """Run every (algorithm, instance, seed) not already complete in ``out_dir``, then write the IOHprofiler
    data of every complete run to ``out_dir/ioh``. Returns the counts, the paths and the wall time."""
    check_contenders(algorithms)
    check_budget(budget)
    for seed in seeds:
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
            raise InputError(
                f"a seed must be a whole number in [0, {MAX_SEED}] (every peer's library takes it), got {seed!r}"
            )
    chosen = [spec(i).id for i in instances] if instances else [s.id for s in specs()]
    for what, values in (("algorithm", algorithms), ("instance", chosen), ("seed", seeds)):
        repeated = sorted({str(v) for v in values if list(values).count(v) > 1})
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
            folder = cell_dir(out, a, i, s)
            record = _complete(folder, budget)
            if record is None:
                tasks.append((k, (a, i, s, budget, str(folder))))
            else:
                reused += 1
        done = [reused]
        stop = should_stop or (lambda: False)

        def finished(_: int, record: dict) -> list:
            done[0] += 1
            if progress is not None:
                progress(done[0], len(cells))
            return []

        if progress is not None:
            progress(done[0], len(cells))
        if scheduler is not None:
            run_on_dask(tasks, run_cell, scheduler, stop, finished)
        else:
            n = worker_count(workers, len(tasks))
            schedule(tasks, lambda task: run_cell(*task[1]), _cell_task, finished, stop, n)
        records = [r for r in read_records(out) if (r["algorithm"], r["instance"], r["seed"]) in set(cells)]
        ioh = write_ioh(out / "ioh", records, 1 if scheduler is not None else worker_count(workers))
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
        if beats_optimum(r["best_energy"], known, contender_formulation(r["algorithm"])):
            out.append({k: r[k] for k in ("algorithm", "instance", "seed", "best_energy", "log")} | {"optimum": known})
    return out


def _complete(folder: Path, budget: int) -> dict | None:
    """The trace record of a complete run in ``folder`` with this budget; None: run it (again)."""
    path = folder / TRACE_NAME
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if record.get("budget") != budget:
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


class _Replay:
    """The value ioh's problem returns: the next of a run's best-so-far values (a stack, last first)."""

    def __init__(self) -> None:
        self.values: list[float] = []

    def __call__(self, _x: np.ndarray) -> float:
        return self.values.pop()


def write_ioh(root: Path, records: Sequence[dict], workers: int = 1) -> Path:
    """The runs' anytime traces as IOHprofiler data under ``root`` (replaced whole), by ``ioh``'s logger.

    Each algorithm is one logger folder (written on ``workers`` processes, an algorithm each), each
    instance one problem (``ikb_phys_1_07``, its dimension the formulation's), each seed one run.
    The logged value of an evaluation is the precision f / E* - 1 of the best torque RMS that
    reached the target by then (inf before any did; E* the shipped optimum): the logger's
    improvements are the trace's.
    """
    if importlib.util.find_spec("ioh") is None:
        raise InputError('IOHprofiler data needs the ioh package: pip install "ikbench[peers]"')
    for record in records:
        if not optimum(record["instance"]):
            raise InputError(f"{record['instance']} has no shipped optimum: its precision is not defined")
    tmp = root.with_name(root.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    dimensions = {f: Instance(0, f).dimension for f in {contender_formulation(r["algorithm"]) for r in records}}
    jobs = [
        (str(tmp), name, dimensions[contender_formulation(name)], [r for r in records if r["algorithm"] == name])
        for name in sorted({r["algorithm"] for r in records})
    ]
    schedule(jobs, _ioh_task, _ioh_task, lambda j, r: [], None, worker_count(workers, len(jobs)))
    shutil.rmtree(root, ignore_errors=True)
    tmp.rename(root)
    return root


def _ioh_task(job: tuple[str, str, int, list[dict]]) -> None:
    """One algorithm's logger folder of :func:`write_ioh` (top level: what a worker process runs)."""
    import ioh

    root, name, dimension, records = job
    logger = ioh.logger.Analyzer(
        root=root, folder_name=name, algorithm_name=name, algorithm_info=f"ikbench suite {SUITE}"
    )
    for instance_id in sorted({r["instance"] for r in records}):
        queue = _Replay()
        problem = ioh.wrap_problem(
            queue,
            name="ikb_" + instance_id.replace("-", "_").replace("/", "_"),
            problem_class=ioh.ProblemClass.REAL,
            dimension=dimension,
            lb=-math.pi,
            ub=math.pi,
        )
        problem.attach_logger(logger)
        x = np.zeros(dimension)
        for record in sorted((r for r in records if r["instance"] == instance_id), key=lambda r: r["seed"]):
            known = optimum(record["instance"])
            values = anytime(record)[: min(record["evaluations"], record["budget"])] / known - 1.0
            queue.values = values[::-1].tolist()
            for _ in range(len(values)):
                problem(x)  # type: ignore[arg-type]
            problem.reset()
    logger.close()
