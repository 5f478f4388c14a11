"""Speed and quality benchmarks behind ``ikbench bench``: figures, not pass/fail."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ikbench.arm import Arm
from ikbench.config import OPTIMIZE, make_config
from ikbench.grading import grade, reference_optimum
from ikbench.model import inverse_dynamics
from ikbench.optimize import optimize
from ikbench.problem import distance_mm
from ikbench.report import report_row
from ikbench.run import search
from ikbench.solvers.driver import Outcome
from ikbench.workers import worker_count

if TYPE_CHECKING:
    from ikbench.chain import Chain


def _best_time(fn: Callable[[], object], repeats: int) -> float:
    """Smallest wall time (s) of ``repeats`` calls of ``fn`` after one warm-up call."""
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def random_states(arm: Arm, shape: tuple[int, ...], seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random (q, qd, qdd) within the joint limits, each ``shape + (4,)``."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(arm.lower, arm.upper, (*shape, 4))
    return q, rng.normal(0.0, 2.0, (*shape, 4)), rng.normal(0.0, 10.0, (*shape, 4))


def bench_dynamics(arm: Arm, population: int = 300, samples: int = 20, repeats: int = 20) -> dict:
    """Torques and simple energy on a population x samples batch, next to a mj_inverse loop.

    Returns microseconds per sample for ``arm.torques`` and for a Python loop of
    ``mujoco.mj_inverse`` over the same samples, their ratio, and microseconds per
    individual for ``arm.simple_energy`` and ``arm.torque_rms``; and per sample for the torques
    with the gradient of a function of them (``arm.torques_vjp`` and its pullback, what the
    optimiser's objective costs).
    """
    q, qd, qdd = random_states(arm, (population, samples))
    n = population * samples
    t_torques = _best_time(lambda: arm.torques(q, qd, qdd), repeats)
    t_gradient = _best_time(lambda: arm.torques_vjp(q, qd, qdd)[1](qd), repeats)
    t_energy = _best_time(lambda: arm.simple_energy(q, qd), repeats)
    t_rms = _best_time(lambda: arm.torque_rms(q, qd, qdd), repeats)

    flat = [a.reshape(-1, 4) for a in (q, qd, qdd)]
    t_mujoco = _best_time(lambda: inverse_dynamics(arm.model, *flat), max(2, repeats // 10))
    out = inverse_dynamics(arm.model, *flat)
    agreement = float(np.abs(out - arm.torques(*flat)).max() / np.abs(out).max())
    return {
        "batch": [population, samples],
        "torques_us_per_sample": t_torques / n * 1e6,
        "mj_inverse_loop_us_per_sample": t_mujoco / n * 1e6,
        "torques_speedup_vs_mj_inverse": t_mujoco / t_torques,
        "torques_max_relative_difference_vs_mujoco": agreement,
        "torques_with_gradient_us_per_sample": t_gradient / n * 1e6,
        "simple_energy_us_per_individual": t_energy / population * 1e6,
        "torque_rms_us_per_individual": t_rms / population * 1e6,
    }


def _us_per_sample(torques: Callable[..., object], states: tuple[np.ndarray, ...], chunk: int, repeats: int) -> float:
    """Microseconds a sample of ``torques`` over ``states`` (q, qd, qdd), in chunks of ``chunk``."""
    n = len(states[0])
    return (
        _best_time(lambda: [torques(*(a[k : k + chunk] for a in states)) for k in range(0, n, chunk)], repeats)
        / n
        * 1e6
    )


def bench_chain(samples: int = 60_000, chunk: int = 4096, repeats: int = 3) -> dict:
    """The chain's batched Newton-Euler torques (:mod:`ikbench.chain`) on each shipped arm, us a sample on
    ``samples`` random states in chunks of ``chunk``; beside the closed-form arm's on the 4-DOF arm, and
    Pinocchio's ``rneaInParallel`` on one thread when it is installed (``pin``), with their ratios."""
    from ikbench.chain import Chain
    from ikbench.model import SHIPPED_ARMS, default_model_path

    out: dict = {}
    rng = np.random.default_rng(0)
    for name in SHIPPED_ARMS:
        xml = (path := default_model_path(f"{name}.xml")).read_text()
        chain = Chain.from_xml(xml, None)
        states = tuple(rng.normal(size=(samples, chain.joints)) for _ in range(3))
        row = {"joints": chain.joints, "chain_us_per_sample": _us_per_sample(chain.torques, states, chunk, repeats)}
        if name == "arm4dof":
            row["closed_form_us_per_sample"] = _us_per_sample(Arm.from_xml(xml).torques, states, chunk, repeats)
            row["chain_over_closed_form"] = row["chain_us_per_sample"] / row["closed_form_us_per_sample"]
        pinocchio = _pinocchio_rnea(path, states[0], states[1], states[2], repeats)
        if pinocchio is not None:
            row["pinocchio_us_per_sample"] = pinocchio / samples * 1e6
            row["chain_over_pinocchio"] = row["chain_us_per_sample"] / row["pinocchio_us_per_sample"]
        if name != "arm4dof":
            row["torque_rms_value_gradient_ms"] = _value_gradient_ms(chain, repeats)
        out[name] = row
    return out


def _value_gradient_ms(chain: Chain, repeats: int, samples: int = 20) -> float:
    """ms of one value and exact gradient of the torque RMS's square (the optimiser's objective) on ``samples``
    samples, rest to rest, 4 Gauss nodes a segment (76 points), for the chain from its home keyframe."""
    from ikbench.optimize import Transcription
    from ikbench.problem import Problem

    home = chain.home()
    problem = Problem(tuple(home), tuple(chain.home_target()), samples, 1.0, "rest", "torque-rms", 4)
    tr = Transcription(chain, problem)
    x = tr.x_of(np.linspace(home, home + 0.3, samples))
    calls = 50
    return _best_time(lambda: [tr.objective(x, None) for _ in range(calls)], repeats) / calls * 1e3


def _pinocchio_rnea(path: Path, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, repeats: int) -> float | None:
    """Seconds of Pinocchio's ``rneaInParallel`` on one thread over the batch; None without Pinocchio."""
    try:
        import pinocchio
    except ImportError:
        return None
    pool = pinocchio.ModelPool(pinocchio.buildModelFromMJCF(str(path)))
    tau, args = np.empty((q.shape[1], len(q)), order="F"), [np.asfortranarray(a.T) for a in (q, qd, qdd)]
    return _best_time(lambda: pinocchio.rneaInParallel(1, pool, *args, tau), repeats)


def _run(arm: Arm, settings: dict) -> Outcome:
    return search(make_config(settings, arm), arm)


def _variant_loop_s(arm: Arm, settings: dict) -> float:
    """Solver wall time (s) of one run of any variant (NSGA-II, CMA-ES, polish), logging aside."""
    import tempfile

    from ikbench.run import evolve

    with tempfile.TemporaryDirectory() as tmp:
        return float(evolve(make_config(settings, arm), tmp, arm, figures=False)["elapsed_s"])


PHYSICAL = {"boundary": "rest", "energy": "torque-rms", "quadrature": 4}
VARIANTS = {
    "exact_s": {"algorithm": "cga", "reach": "exact", **PHYSICAL},
    "exact_polish_s": {"algorithm": "cga", "reach": "exact", "polish": 10, "population": 100, **PHYSICAL},
    "nsga2_s": {"algorithm": "nsga2", **PHYSICAL},
    "cmaes_s": {"algorithm": "cmaes", "reach": "exact", **PHYSICAL},
}


def bench_ga_speed(arm: Arm) -> dict:
    """GA loop wall time (s) of default runs (CGA and polynomial GA with each energy), best of two;
    and one run of each variant of the ``beyond`` grid on the physical benchmark."""
    cases = {
        "cga_simple_s": {"algorithm": "cga"},
        "cga_torque_rms_s": {"algorithm": "cga", "energy": "torque-rms"},
        "poly_simple_s": {"algorithm": "poly"},
        "poly_torque_rms_s": {"algorithm": "poly", "energy": "torque-rms"},
        "nsga2_simple_s": {"algorithm": "nsga2"},
    }
    out = {name: min(_run(arm, s).elapsed_s for _ in range(2)) for name, s in cases.items()}
    out.update({name: _variant_loop_s(arm, s) for name, s in VARIANTS.items()})
    return out


# The report's rows the quality benchmark is held against (Tables 4.2 and 4.1).
QUALITY_CASES: dict[str, tuple[dict[str, Any], str]] = {
    "cga_lambda0.001_pmc0.1": ({"algorithm": "cga", "lambda": 0.001, "pmc": 0.1}, "4.2"),
    "poly_lambda0.01_pmc0.1": ({"algorithm": "poly", "lambda": 0.01, "pmc": 0.1}, "4.1"),
}


def bench_quality(arm: Arm, seeds: tuple[int, ...] = (1, 2, 3, 4)) -> dict:
    """Mean and std (ddof = 0) over ``seeds`` of the final error e (m^2) and simple energy, beside the report."""
    out = {}
    for name, (settings, table) in QUALITY_CASES.items():
        outcomes = [_run(arm, {**settings, "seed": s}) for s in seeds]
        error = np.array([o.best.error for o in outcomes])
        energy = np.array([o.best.simple_energy for o in outcomes])
        report = report_row(table, float(settings["lambda"]), float(settings["pmc"]))
        out[name] = {
            "seeds": list(seeds),
            "error_mean": float(error.mean()),
            "error_std": float(error.std()),
            "simple_energy_mean": float(energy.mean()),
            "simple_energy_std": float(energy.std()),
            "report_table": table,
            "report_error_mean": report["error_mean"],
            "report_energy_mean": report["energy_mean"],
            "meets_report": bool(error.mean() <= report["error_mean"] and energy.mean() <= report["energy_mean"]),
        }
    return out


# The problems ``ikbench optimize`` is timed on: the default start and target, torque RMS.
OPTIMIZE_CASES = {
    "rest_quadrature4": {"boundary": "rest", "quadrature": 4},
    "rest_samples": {"boundary": "rest", "quadrature": 0},
    "free_quadrature4": {"boundary": "free", "quadrature": 4},
    "free_samples": {"boundary": "free", "quadrature": 0},
}


def bench_optimize(arm: Arm) -> dict:
    """Solver time (s), E* (N m), reach and search figures of ``ikbench optimize`` on the default
    problems, its refinements on as many processes as the machine has cores."""
    out = {}
    workers = worker_count(None)
    for name, settings in OPTIMIZE_CASES.items():
        cfg = make_config({"algorithm": OPTIMIZE, "energy": "torque-rms", **settings}, arm)
        opt = optimize(arm, cfg.problem, starts=cfg.starts, workers=workers)
        out[name] = {
            "solver_s": opt.elapsed_s,
            "workers": workers,
            "energy": opt.energy,
            "error": opt.error,
            "status": opt.status,
            "starts": opt.refinements,
            "local_optima": opt.local_optima,
            "baseline": opt.baseline.energy,
        }
    return out


def bench_graded(arm: Arm, seeds: tuple[int, ...] = (1, 2, 3, 4)) -> dict:
    """The report's GAs on the physical benchmark (rest, torque RMS, 4 nodes), graded: E / E* and distance."""
    out = {}
    for algorithm in ("cga", "poly"):
        base = {"algorithm": algorithm, "boundary": "rest", "energy": "torque-rms", "quadrature": 4}
        cfg = make_config(base, arm)
        ref = reference_optimum(arm, cfg.problem, starts=cfg.starts)
        outcomes = [_run(arm, {**base, "seed": s}) for s in seeds]
        blocks = [grade(o.best.energy, distance_mm(o.best.error), ref) for o in outcomes]
        out[algorithm] = {
            "seeds": list(seeds),
            "reference_energy": ref["energy"],
            "optimality_ratio_mean": float(np.mean([b["optimality_ratio"] for b in blocks])),
            "distance_mm_mean": float(np.mean([distance_mm(o.best.error) for o in outcomes])),
            "comparable_runs": sum(b["comparable"] for b in blocks),
        }
    return out


def _command_s(args: list[str], cwd: Path, repeats: int = 3, first_line: bool = False) -> float:
    """Best wall time (s) of ``repeats`` whole processes ``ikbench ARGS``, started as a shell starts them;
    with ``first_line``, until the process prints its first line (its summary)."""
    best = np.inf
    for k in range(repeats):
        argv = [a.replace("{k}", str(k)) for a in args]
        t0 = time.perf_counter()
        with subprocess.Popen(
            [sys.executable, "-m", "ikbench.cli", *argv], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL
        ) as process:
            assert process.stdout is not None
            if first_line:
                process.stdout.readline()
                best = min(best, time.perf_counter() - t0)
            process.stdout.read()
        if not first_line:  # leaving the block waited for the process
            best = min(best, time.perf_counter() - t0)
    return float(best)


def bytecode_cached() -> bool:
    """Whether ikbench's modules load from bytecode: ``pip install .`` writes it, but an editable install
    where PYTHONDONTWRITEBYTECODE is set compiles every module at each start (about 0.1 s a command)."""
    import importlib.util

    import ikbench.run

    return Path(importlib.util.cache_from_source(ikbench.run.__file__)).is_file()


def bench_process() -> dict:
    """What a user waits for, whole processes from start to prompt (best of three): ``evolve`` on its
    defaults (the run, its log and its figures; and until its summary is printed, the figures then
    still being drawn), ``validate`` of that run (the replay, its log and its figures), ``--help``, a
    refusal of bad input, ``sweep table-4.2 --workers 2`` (best of two, its reference optimum
    cached), and the import of the run module beyond the interpreter's own start; and whether these
    processes ran from bytecode (:func:`bytecode_cached`)."""
    with tempfile.TemporaryDirectory() as tmp:
        cwd = Path(tmp)
        python = [sys.executable, "-c"]

        def interpreter(code: str) -> float:
            best = np.inf
            for _ in range(3):
                t0 = time.perf_counter()
                subprocess.run([*python, code], capture_output=True, check=True)
                best = min(best, time.perf_counter() - t0)
            return float(best)

        return {
            "evolve_defaults_s": _command_s(["evolve", "--out", "e{k}"], cwd),
            "evolve_defaults_summary_s": _command_s(["evolve", "--out", "v{k}"], cwd, first_line=True),
            "validate_defaults_s": _command_s(["validate", "e0/run.mcap", "--out", "val{k}"], cwd),
            "help_s": _command_s(["--help"], cwd),
            "refusal_s": _command_s(["evolve", "--lambda", "2"], cwd),
            "import_run_module_s": interpreter("import ikbench.run") - interpreter("pass"),
            "sweep_table_4_2_workers_2_s": _command_s(
                ["sweep", "table-4.2", "--workers", "2", "--out", "s{k}"], cwd, 2
            ),
            "from_bytecode": bytecode_cached(),
        }


@contextmanager
def busy_core() -> Iterator[None]:
    """Another process spinning on one core for as long as the block runs (the machine under load)."""
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"], env={**os.environ, "PYTHONPATH": ""})
    try:
        time.sleep(0.2)  # let it start
        yield
    finally:
        spinner.kill()
        spinner.wait()


def _timings(figures: dict) -> dict:
    """The time figures of a bench block (names ending in _s or _us_per_...), nested as they are."""
    out: dict = {}
    for key, value in figures.items():
        if isinstance(value, dict):
            inner = _timings(value)
            if inner:
                out[key] = inner
        elif isinstance(value, float) and (key.endswith("_s") or "_us_per_" in key):
            out[key] = value
    return out


def load_ratios(idle: dict, loaded: dict) -> dict:
    """Each time figure under load over its idle value, nested as the figures are."""
    out: dict = {}
    for key, value in _timings(loaded).items():
        if isinstance(value, dict):
            out[key] = load_ratios(idle.get(key, {}), value)
        elif isinstance(idle.get(key), float) and idle[key] > 0:
            out[key] = value / idle[key]
    return out


def best_of(rounds: list[dict]) -> dict:
    """The first round's figures, each time figure (:func:`_timings`) the smallest over the ``rounds``."""
    out, timed = dict(rounds[0]), _timings(rounds[0])
    for key, value in out.items():
        if isinstance(value, dict):
            out[key] = best_of([r[key] for r in rounds])
        elif key in timed:
            out[key] = min(r[key] for r in rounds)
    return out


def idle_and_loaded(measure: Callable[[], dict], rounds: int = 2) -> tuple[dict, dict]:
    """``measure()``'s figures idle and beside a busy core (:func:`busy_core`), in alternated rounds, each
    time figure the best of its rounds: this machine's slow spells (they last minutes) then fall on
    both, not on one."""
    idle, loaded = [], []
    for _ in range(rounds):
        idle.append(measure())
        with busy_core():
            loaded.append(measure())
    return best_of(idle), best_of(loaded)


def bench_machine(repeats: int = 5) -> dict:
    """Loops with no ikbench code in them, one process and one thread: a pure-Python loop and numpy's tan
    over 200,000 values (s). Their ``under_load_ratio`` is the machine's own: how much a busy process
    on the other core slows a lone loop here (a virtual machine's cores need not be independent), the
    floor the other ratios are read against."""
    values = np.random.default_rng(0).uniform(-1.0, 1.0, 200_000)

    def python_loop() -> int:
        total = 0
        for i in range(1_000_000):
            total += i * i
        return total

    def numpy_loop() -> None:
        for _ in range(10):
            np.tan(values)

    return {"python_loop_s": _best_time(python_loop, repeats), "numpy_tan_s": _best_time(numpy_loop, repeats)}


def bench_suite_api(arm: Arm, population: int = 100, repeats: int = 30) -> dict:
    """The suite's instance API against the bare energy it wraps, on batches of ``population`` (exact
    formulation, the default instance): each per evaluation (us), the difference (within the machine's
    noise of a few us) and the API's own checks of a batch, timed alone."""
    from ikbench.evaluation import MAX_BUDGET
    from ikbench.suite import Instance

    inst = Instance(0, "exact", budget=MAX_BUDGET, arm=arm)
    X = np.random.default_rng(0).uniform(inst.lower, inst.upper, (population, inst.dimension))
    encoding, objective = inst.encoding, inst.objective

    def bare() -> None:
        genomes = encoding.from_vectors(X)
        objective.energy_of(arm, *encoding.trajectories(genomes))

    api, alone = [], []
    for _ in range(3):  # alternated rounds, so that a slow spell of the machine falls on both
        api.append(_best_time(lambda: inst(X), repeats))
        alone.append(_best_time(bare, repeats))
    per_api, per_bare = 1e6 * min(api) / population, 1e6 * min(alone) / population
    checks = _best_time(lambda: inst.checked(X), repeats)  # the API's own work: shape, finiteness
    return {
        "batch": population,
        "api_us_per_evaluation": per_api,
        "bare_us_per_evaluation": per_bare,
        "overhead_us_per_evaluation": per_api - per_bare,
        "checks_us_per_evaluation": 1e6 * checks / population,
    }


def bench_all(quick: bool = False) -> dict:
    """Every figure of ``ikbench bench`` (``quick``: the dynamics only, few repeats, a smoke test): the
    speed and quality figures, the whole processes a user waits for, and every time figure again
    beside another busy process, as ratios to the idle ones (each group of figures idle and loaded in
    alternated rounds, each figure the best of two)."""
    arm = Arm.load()
    if quick:
        return {
            "machine": bench_machine(repeats=1),
            "dynamics": bench_dynamics(arm, repeats=3),
            "suite_api": bench_suite_api(arm, repeats=3),
            "chain": bench_chain(samples=8192, repeats=1),
        }
    suite_api = bench_suite_api(arm)
    quality = bench_quality(arm)
    graded = bench_graded(arm)
    timed: dict[str, Callable[[], dict]] = {
        "machine": bench_machine,
        "dynamics": lambda: bench_dynamics(arm),
        "ga_loop_seconds": lambda: bench_ga_speed(arm),
        "optimize": lambda: bench_optimize(arm),
        "process_seconds": bench_process,
    }
    idle, loaded = {}, {}
    for key, measure in timed.items():  # each group idle and loaded side by side: seconds apart, not minutes
        idle[key], loaded[key] = idle_and_loaded(measure)
    return {
        "machine": idle["machine"],
        "dynamics": idle["dynamics"],
        "suite_api": suite_api,
        "chain": bench_chain(),
        "ga_loop_seconds": idle["ga_loop_seconds"],
        "quality_seeds_1_4": quality,
        "optimize": idle["optimize"],
        "graded_rest_torque_rms_quadrature4": graded,
        "process_seconds": idle["process_seconds"],
        "under_load_ratio": load_ratios(idle, loaded),
    }
