"""The ``ikbench`` command line: parsing and printing only; the work is library calls."""

from __future__ import annotations

import argparse
import atexit
import contextlib
import json
import math
import os
import re
import signal
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

# One BLAS thread in this process, set before numpy loads (a user's own setting wins): its linear
# algebra is small matrices, where more threads only spin, and on a loaded machine they made a run
# 3-7x slower. Worker processes pin theirs too (ikbench.workers).
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

from ikbench.console import Bar, Stop  # noqa: E402
from ikbench.errors import InputError, mujoco_gl_error, system_error  # noqa: E402
from ikbench.solvers import NAMES as ALGORITHMS  # noqa: E402
from ikbench.standby import importing  # noqa: E402

if TYPE_CHECKING:
    from ikbench.solvers.driver import Generation


def _interrupted_while_starting(signum: int, frame: object) -> None:
    # Ctrl-C before main() runs: leave quietly rather than with an import's traceback.
    os.write(2, b"\nikbench: interrupted\n")
    os._exit(130)


signal.signal(signal.SIGINT, _interrupted_while_starting)


def _number_or_silverman(text: str) -> float | str:
    """A kernel width (a number) or ``silverman`` (Silverman's rule each generation)."""
    if text.strip().lower() == "silverman":
        return "silverman"
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'silverman', got {text!r}") from None


def setting_options(command: str = "evolve") -> dict[str, tuple[str, dict]]:
    """Option -> (setting name, argparse keyword arguments) of ``command`` (evolve: every setting; optimize:
    the reference optimiser's), generated from the settings' schemas (the problem's, the fitness's, every
    algorithm's parameters: :data:`ikbench.config.SETTING_SCHEMAS`); the values are checked, with their
    bounds, by :func:`ikbench.config.make_config`."""
    from ikbench.config import CONFIG_FILE_ONLY, OPTIMIZE_SETTINGS, RULE_OR_NUMBER, SETTING_SCHEMAS

    options: dict[str, tuple[str, dict]] = {}
    for name, schema in SETTING_SCHEMAS.items():
        if name in CONFIG_FILE_ONLY or (command == "optimize" and name not in OPTIMIZE_SETTINGS):
            continue
        if command == "evolve" and name == "starts":
            continue  # the reference optimiser's (evolve --reference grades with its default)
        kwargs: dict[str, Any] = {"help": schema["description"].replace("%", "%%")}
        if name in RULE_OR_NUMBER:
            kwargs.update(type=_number_or_silverman, metavar=f"S|{RULE_OR_NUMBER[name]}")
        elif schema["type"] == "string":  # evolve runs the registered algorithms (optimize is its own command)
            kwargs["choices"] = list(ALGORITHMS) if name == "algorithm" else list(schema["enum"])
        elif schema["type"] == "array":
            kwargs.update(nargs=schema["minItems"], type=float, metavar=name.upper())
        else:
            kwargs["type"] = int if schema["type"] == "integer" else float
        options["--" + name.replace("_", "-")] = (name, kwargs)
    return options


def _finite(value: Any) -> Any:
    """``value`` with every non-finite number as None (JSON has no NaN or infinity)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _json(summary: dict) -> str:
    """One line of strict JSON (a figure that is not a number, such as the mean of no runs, is null)."""
    return json.dumps(_finite(summary), allow_nan=False)


def _print_table(rows: dict) -> None:
    width = max(map(len, rows))
    for key, value in rows.items():
        if isinstance(value, float):
            value = f"{value:.6g}"
        elif isinstance(value, list):
            value = "[" + ", ".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in value) + "]"
        print(f"{key:<{width}}  {value}")


def _print_sections(figures: dict, indent: str = "") -> None:
    for key, value in figures.items():
        if isinstance(value, dict):
            print(f"{indent}[{key}]")
            _print_sections(value, indent + "  ")
        else:
            print(f"{indent}{key:42s} {value:.4g}" if isinstance(value, float) else f"{indent}{key:42s} {value}")


def _settings(args: argparse.Namespace, options: dict[str, tuple[str, dict]]) -> dict:
    """The config file's settings, overridden by the options given."""
    from ikbench.config import read_toml

    settings = read_toml(args.config) if args.config else {}
    for option, (name, _) in options.items():
        value = getattr(args, option.lstrip("-").replace("-", "_"))
        if value is not None:
            settings[name] = value
    return settings


def _report_run(args: argparse.Namespace, summary: dict, stop: Stop) -> None:
    """After evolve or optimize's search, while the figures are drawn: ``--validate`` in MuJoCo if asked,
    the summary printed."""
    if args.validate and not stop.stop:
        from ikbench.validate import validate

        summary["validation"] = validate(summary["log"])
    _print_run(args, summary)
    sys.stdout.flush()  # seen now, not once the figures are drawn


def _run_exit_code(summary: dict, stop: Stop) -> int:
    """128 + the signal for an interrupted run (a stop after the search counts too), 1 for a failed
    validation, else 0."""
    code = stop.exit_code(summary["status"] == "interrupted" or stop.stop)
    if code == 0 and not summary.get("validation", {"passed": True})["passed"]:
        return 1
    return code


def _print_run(args: argparse.Namespace, summary: dict) -> None:
    if args.json:
        print(_json(summary))
        return
    nested = ("validation", "reference", "baseline")
    _print_table({k: v for k, v in summary.items() if k not in nested})
    for key, title in (("baseline", "trivial baseline"), ("reference", "graded against the reference optimum")):
        if key in summary:
            print(f"\n{title}:")
            _print_table({k: v for k, v in summary[key].items() if not isinstance(v, dict)})
    if "validation" in summary:
        print("\nvalidation in MuJoCo:")
        _print_table(summary["validation"])


def _cmd_optimize(args: argparse.Namespace) -> int:
    with importing():
        from ikbench.config import OPTIMIZE, make_config

    settings = _settings(args, setting_options("optimize"))
    settings["algorithm"] = OPTIMIZE
    cfg = make_config(settings)  # bad settings are refused before the model and the run are loaded
    with importing():
        from ikbench.arm import Arm
        from ikbench.run import optimize_run

    arm = Arm.load()
    bar = Bar(None, "start")  # the total comes with the first refinement
    with Stop() as stop:

        def report(summary: dict) -> None:
            bar.close()
            _report_run(args, summary, stop)

        try:
            summary = optimize_run(
                cfg,
                args.out,
                arm,
                command_line=["ikbench", *sys.argv[1:]],
                progress=lambda done, total: bar.update(done, total=total),
                should_stop=lambda: stop.stop,
                front=args.front,
                workers=args.workers,
                on_summary=report,
            )
        finally:
            bar.close()
    return _run_exit_code(summary, stop)


def _cmd_evolve(args: argparse.Namespace) -> int:
    from ikbench.standby import plotting_standby

    with plotting_standby() as painter:  # first: it imports the plotting while this process imports the run
        with importing():
            from ikbench.config import make_config

        settings = _settings(args, setting_options())
        cfg = make_config(settings)  # bad settings are refused before the model and the run are loaded
        with importing():
            from ikbench.arm import Arm
            from ikbench.run import evolve

        arm = Arm.load()
        bar = Bar(cfg.generations + 1, "gen")

        def progress(record: Generation) -> None:
            bar.update(record.index + 1, f"best {record.best_fitness:.5g}, e {record.best_error:.2e} m^2")

        with Stop() as stop:

            def report(summary: dict) -> None:  # the summary while the figures are drawn
                bar.close()
                _report_run(args, summary, stop)

            try:
                summary = evolve(
                    cfg,
                    args.out,
                    arm,
                    command_line=["ikbench", *sys.argv[1:]],
                    progress=progress,
                    should_stop=lambda: stop.stop,
                    figures=painter,
                    reference=args.reference,
                    on_summary=report,
                )
            finally:
                bar.close()
    return _run_exit_code(summary, stop)


def _cmd_validate(args: argparse.Namespace) -> int:
    from ikbench.standby import plotting_standby

    with plotting_standby() as painter:  # first: it imports the plotting while this process imports the replay
        with importing():
            from ikbench.validate import validate

        summary = validate(args.log, args.out, args.tolerance, args.kp, args.kd, args.render, painter)
    if args.json:
        print(_json(summary))
    else:
        _print_table(summary)
        print("PASSED" if summary["passed"] else f"FAILED: {summary['failure']}")
    return 0 if summary["passed"] else 1


def _cmd_sweep(args: argparse.Namespace) -> int:
    from ikbench.standby import plotting_standby

    with plotting_standby() as painter:  # first: it imports the plotting while this process imports the runs
        with importing():
            from ikbench.sweep import load_grid, sweep

        grid = load_grid(args.grid)
        bar = Bar(len(grid.runs), "run")
        with Stop() as stop:
            try:
                result = sweep(
                    grid,
                    args.out,
                    args.workers,
                    args.scheduler,
                    lambda done, _: bar.update(done),
                    lambda: stop.stop,
                    painter,
                )
            finally:
                bar.close()
    if args.json:
        print(_json(result))
    else:
        print(Path(result["table_md"]).read_text())
        _print_table({k: v for k, v in result.items() if k != "cells"})
    return stop.exit_code(result["status"] == "interrupted")


def _cmd_plot(args: argparse.Namespace) -> int:
    from ikbench.inputs import checked_run
    from ikbench.plot import plot_run

    run, _, _ = checked_run(args.log)
    if run.recovery:
        print(f"{run.path}: {run.recovery}", file=sys.stderr)
    for path in plot_run(run, args.out, split=True):
        print(path)
    return 0


def _cmd_recover(args: argparse.Namespace) -> int:
    from ikbench.runlog import recover

    out = args.output if args.output is not None else args.log.with_name(f"{args.log.stem}.recovered.mcap")
    summary = recover(args.log, out)
    if args.json:
        print(_json(summary))
    else:
        _print_table(summary)
    return 0


def _cmd_suite(args: argparse.Namespace) -> int:
    from ikbench import suite

    if args.action == "list":
        rows = suite.listing()
        if args.json:
            print(_json({"suite": suite.SUITE, "instances": rows}))
            return 0
        print(f"suite {suite.SUITE}: {len(rows)} instances (rest, 4 nodes, torque RMS, T = 1 s, 20 samples)")
        for r in rows:
            e = "not shipped" if r["optimum"] is None else f"E* = {r['optimum']:.6g} N m"
            target = ", ".join(f"{v:g}" for v in r["target"])
            print(f"{r['id']}  {r['name']:10s}  target ({target})  {r['distance_m']:.3g} m  {e}")
        return 0
    if args.action == "run":
        from ikbench.suite.experiment import DEFAULT_SEEDS, suite_run

        seeds = args.seeds if args.seeds is not None else list(DEFAULT_SEEDS)
        total = len(args.algorithms) * len(args.instances or suite.specs()) * len(seeds)
        bar = Bar(total, "run")
        with Stop() as stop:
            try:
                result = suite_run(
                    args.algorithms,
                    args.out,
                    args.instances,
                    seeds,
                    args.budget if args.budget is not None else suite.REPORT_BUDGET,
                    args.workers,
                    args.scheduler,
                    lambda done, _: bar.update(done),
                    lambda: stop.stop,
                )
            finally:
                bar.close()
        if args.json:
            print(_json(result))
        else:
            for r in result["new_best_known"]:
                print(
                    f"new best known: {r['instance']} {r['best_energy']:.6g} N m by {r['algorithm']} (seed {r['seed']})"
                )
            _print_table({k: v for k, v in result.items() if k != "new_best_known"})
        return stop.exit_code(result["status"] == "interrupted")
    if args.action == "verify":
        from ikbench.suite.optima import verify

        rows = verify(ids=[suite.spec(i).id for i in args.instances] if args.instances else None, workers=args.workers)
        if args.json:
            print(_json({"rows": rows}))
        else:
            for r in rows:
                verdict = "new best known" if r["new_best"] else "agrees" if r["agrees"] else "DISAGREES"
                print(f"{r['id']}  shipped {r['shipped']}  recomputed {r['recomputed']:.6g}  {verdict}")
        return 0 if all(r["agrees"] or r["new_best"] for r in rows) else 1
    from ikbench.suite.leaderboard import report
    from ikbench.suite.peers import PEERS

    summary = report(args.dir, list(PEERS))
    if args.json:
        print(_json({k: v for k, v in summary.items() if k != "table"}))
    else:
        print(summary["table"])
        _print_table({k: v for k, v in summary.items() if k not in ("table", "rows", "new_best_known")})
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from ikbench.bench import bench_all

    figures = bench_all(quick=args.quick)
    if args.json:
        print(_json(figures))
    else:
        _print_sections(figures)
    return 0


# argparse takes "-3e1" or "-inf" for an option (it knows only -3 and -3.5 as numbers): these are numbers too.
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


def _numbers_may_be_negative(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser._negative_number_matcher = _NEGATIVE_NUMBER
    return parser


def _path(text: str) -> Path:
    """An argparse type for file and folder options: an empty name is refused (Path("") is ".")."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty name is not a path")
    return Path(text)


def _sub(sub: argparse._SubParsersAction, name: str, **kwargs: Any) -> argparse.ArgumentParser:
    return _numbers_may_be_negative(sub.add_parser(name, **kwargs))


def build_parser() -> argparse.ArgumentParser:
    """The argument parser for every subcommand."""
    parser = _numbers_may_be_negative(argparse.ArgumentParser(prog="ikbench", description=__doc__))
    sub = parser.add_subparsers(dest="command", required=True)

    evolve = _sub(sub, "evolve", help="plan a motion with a genetic algorithm and log it to MCAP")
    evolve.add_argument("--config", type=_path, help="TOML file of settings (flags override it)")
    for option, (_, kwargs) in setting_options().items():
        evolve.add_argument(option, default=None, **kwargs)
    evolve.add_argument("--out", type=_path, help="output folder (default runs/<UTC time>-<algorithm>-s<seed>/)")
    evolve.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    evolve.add_argument("--validate", action="store_true", help="validate the result in MuJoCo right after")
    evolve.add_argument(
        "--reference", action="store_true", help="grade the result against the reference optimum (cached on disk)"
    )
    evolve.set_defaults(func=_cmd_evolve)

    optimize = _sub(sub, "optimize", help="the reference optimum of a problem (gradient method, many starts)")
    optimize.add_argument("--config", type=_path, help="TOML file of settings (flags override it)")
    for option, (_, kwargs) in setting_options("optimize").items():
        optimize.add_argument(option, default=None, **kwargs)
    optimize.add_argument("--out", type=_path, help="output folder (default runs/<UTC time>-optimize-s<seed>/)")
    optimize.add_argument(
        "--front", action="store_true", help="also the reference error-energy front (epsilon-constraint)"
    )
    optimize.add_argument("--workers", type=int, help="processes for the refinements (default: the machine's cores)")
    optimize.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    optimize.add_argument("--validate", action="store_true", help="validate the optimum in MuJoCo right after")
    optimize.set_defaults(func=_cmd_optimize)

    validate = _sub(sub, "validate", help="replay a run's best trajectory in MuJoCo and check the torques")
    validate.add_argument("log", type=_path, metavar="RUN.mcap")
    validate.add_argument("--tolerance", type=float, default=1e-9, help="relative torque-RMS tolerance (1e-9)")
    validate.add_argument("--kp", type=float, default=400.0, help="PD proportional gain, N m/rad (400)")
    validate.add_argument("--kd", type=float, default=40.0, help="PD derivative gain, N m s/rad (40)")
    validate.add_argument("--render", type=_path, metavar="FILE.gif", help="animation by MuJoCo's renderer")
    validate.add_argument("--out", type=_path, help="output folder (default: beside the run)")
    validate.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    validate.set_defaults(func=_cmd_validate)

    sweep = _sub(sub, "sweep", help="run a grid of settings x seeds (the report's tables: table-4.1 ...)")
    sweep.add_argument("grid", metavar="GRID.toml", help="a grid file, or table-4.1 ... table-4.6")
    sweep.add_argument("--workers", type=int, help="local worker processes (default: the machine's cores)")
    sweep.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster, e.g. tcp://127.0.0.1:8786")
    sweep.add_argument(
        "--out",
        type=_path,
        help="output folder (default runs/sweep-<name>-<UTC time>/); re-running into it skips complete runs",
    )
    sweep.add_argument("--json", action="store_true", help="print one JSON object")
    sweep.set_defaults(func=_cmd_sweep)

    plot = _sub(sub, "plot", help="redraw a run's figures from its log")
    plot.add_argument("log", type=_path, metavar="RUN.mcap")
    plot.add_argument("--out", type=_path, help="output folder (default: beside the log)")
    plot.set_defaults(func=_cmd_plot)
    recover = _sub(sub, "recover", help="a complete, indexed copy of a log cut off by a crash (players open it)")
    recover.add_argument("log", type=_path, metavar="RUN.mcap")
    recover.add_argument("-o", "--output", type=_path, help="the copy (default: RUN.recovered.mcap beside it)")
    recover.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    recover.set_defaults(func=_cmd_recover)
    suite = _sub(sub, "suite", help="the benchmark suite: instances with known optima, peers, ECDFs")
    actions = suite.add_subparsers(dest="action", required=True)
    listing = _sub(actions, "list", help="the suite's instances, targets and E*")
    listing.add_argument("--json", action="store_true", help="print one JSON object")
    run = _sub(actions, "run", help="instances x algorithms x seeds, resumable; IOHprofiler data in OUT/ioh")
    run.add_argument(
        "algorithms", nargs="+", metavar="ALGORITHM", help="peers and ikbench's own (a wrong name lists them)"
    )
    run.add_argument("--out", type=_path, required=True, help="output folder; re-running into it skips complete runs")
    run.add_argument("--instances", nargs="+", metavar="ID", help="ids, numbers or names (default: all)")
    run.add_argument("--seeds", nargs="+", type=int, help="seeds (default 0 1 2 3 4)")
    run.add_argument("--budget", type=int, help="evaluations per run (default the report's 15300)")
    run.add_argument("--workers", type=int, help="local worker processes (default: the machine's cores)")
    run.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster, e.g. tcp://127.0.0.1:8786")
    run.add_argument("--json", action="store_true", help="print one JSON object")
    verify = _sub(actions, "verify", help="recompute the shipped E* by the same wide searches and compare")
    verify.add_argument("--instances", nargs="+", metavar="ID", help="ids, numbers or names (default: all)")
    verify.add_argument("--workers", type=int, default=1, help="processes per search")
    verify.add_argument("--json", action="store_true", help="print one JSON object")
    rep = _sub(actions, "report", help="the ECDF, the fixed-budget table and the workspace map of a suite run")
    rep.add_argument("dir", type=_path, metavar="DIR", help="the folder of ikbench suite run --out")
    rep.add_argument("--json", action="store_true", help="print one JSON object")
    suite.set_defaults(func=_cmd_suite)
    bench = _sub(sub, "bench", help="speed benchmarks")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--quick", action="store_true", help="fewer repeats, no GA runs (a smoke test)")
    bench.set_defaults(func=_cmd_bench)
    return parser


def _interrupted_import(exc: BaseException) -> bool:
    """Whether an ImportError is a Ctrl-C during an extension module's initialisation (pybind11
    modules such as mujoco's re-raise it as "initialization failed")."""
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, KeyboardInterrupt):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        args = build_parser().parse_args(argv)
        if "mujoco" not in sys.modules and getattr(args, "render", None) is None:
            # This command renders nothing: MuJoCo need not load an OpenGL backend (a fifth of its import).
            os.environ["MUJOCO_GL"] = "disable"
        try:
            code = int(args.func(args))
            sys.stdout.flush()  # a full or closed stdout is met here, not at the interpreter's exit
            return code
        except InputError as exc:
            print(f"ikbench {args.command}: error: {exc}", file=sys.stderr)
            return 2
        except BrokenPipeError:
            raise
        except OSError as exc:  # the system refused a read or a write: a full disk, an occupied path, ...
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            print(f"ikbench {args.command}: error: {system_error(exc)}", file=sys.stderr)
            return 2
    except KeyboardInterrupt:  # Ctrl-C before the work's own handler is in place (imports, checks)
        print("\nikbench: interrupted", file=sys.stderr)
        return 130
    except ImportError as exc:
        if not _interrupted_import(exc):
            raise
        print("\nikbench: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (| head): nothing more to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except RuntimeError as exc:  # MuJoCo refuses its rendering backend when it is first imported
        if "MUJOCO_GL" not in str(exc):
            raise
        print(f"ikbench: error: {mujoco_gl_error()}", file=sys.stderr)
        return 2


def run() -> None:
    """The console script (and ``python -m ikbench.cli``): exits with :func:`main`'s code.

    When main returns, the command's work is complete: its files are closed, its processes ended, its
    output flushed. The interpreter's teardown, which then frees every module and object one by one, costs
    0.1-0.2 s here after a run's imports (a tenth of a default run), so the process ends at once instead,
    once every ``atexit`` handler has run as at any exit. With a thread still running (none of ikbench's
    own outlive a command) it exits the usual way, which waits for it."""
    code = main()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except OSError:  # a closed or full stream: the usual exit reports it
        sys.exit(code)
    if threading.active_count() == 1:
        atexit._run_exitfuncs()  # the handlers an exit runs (temporary folders, logging, multiprocessing)
        with contextlib.suppress(OSError):  # what a handler printed
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    run()
