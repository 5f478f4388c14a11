"""The ``ikbench`` command line: parsing and printing only; the work is library calls."""

from __future__ import annotations

import argparse
import atexit
import contextlib
import os
import signal
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING

# One BLAS thread in this process, set before numpy loads (a user's own setting wins): its linear
# algebra is small matrices, where more threads only spin, and on a loaded machine they made a run
# 3-7x slower. Worker processes pin theirs too (ikbench.workers).
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

from ikbench.console import Bar, Stop, one_json, print_run, print_sections, print_table  # noqa: E402
from ikbench.errors import InputError, interrupted_import, mujoco_gl_error, system_error  # noqa: E402
from ikbench.options import numbers_may_be_negative, path_arg, setting_options, settings_of, subcommand  # noqa: E402
from ikbench.standby import importing  # noqa: E402

if TYPE_CHECKING:
    from ikbench.solvers.driver import Generation
    from ikbench.summary import RunSummary

SUITE_NAMES = ("ikb-phys-1", "ikb-chain-1")  # ikbench.suite.SUITES, named here: parsing imports no suite


def _interrupted_while_starting(signum: int, frame: object) -> None:
    # Ctrl-C before main() runs: leave quietly rather than with an import's traceback.
    os.write(2, b"\nikbench: interrupted\n")
    os._exit(130)


signal.signal(signal.SIGINT, _interrupted_while_starting)


def _report_run(args: argparse.Namespace, summary: RunSummary, stop: Stop) -> None:
    """After evolve or optimize's search, while the figures are drawn: ``--validate`` in MuJoCo if asked,
    the summary printed."""
    if args.validate and not stop.stop:
        from ikbench.validate import validate

        summary.validation = validate(summary["log"])
    print_run(summary, args.json)
    sys.stdout.flush()  # seen now, not once the figures are drawn


def _run_exit_code(summary: RunSummary, stop: Stop) -> int:
    """128 + the signal for an interrupted run (a stop after the search counts too), 1 for a failed
    validation, else 0."""
    code = stop.exit_code(summary["status"] == "interrupted" or stop.stop)
    if code == 0 and not summary.get("validation", {"passed": True})["passed"]:
        return 1
    return code


def _cmd_optimize(args: argparse.Namespace) -> int:
    with importing():
        from ikbench.config import OPTIMIZE, make_config

    settings = settings_of(args, setting_options("optimize"))
    settings["algorithm"] = OPTIMIZE
    cfg = make_config(settings)  # bad settings are refused before the model and the run are loaded
    with importing():
        from ikbench.robot import load_arm
        from ikbench.run import optimize_run

    arm = load_arm(cfg.model)
    bar = Bar(None, "start")  # the total comes with the first refinement
    with Stop() as stop:

        def report(summary: RunSummary) -> None:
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

        settings = settings_of(args, setting_options())
        cfg = make_config(settings)  # bad settings are refused before the model and the run are loaded
        with importing():
            from ikbench.robot import load_arm
            from ikbench.run import evolve

        arm = load_arm(cfg.model)
        bar = Bar(cfg.generations + 1, "gen")

        def progress(record: Generation) -> None:
            bar.update(record.index + 1, f"best {record.best_fitness:.5g}, e {record.best_error:.2e} m^2")

        with Stop() as stop:

            def report(summary: RunSummary) -> None:  # the summary while the figures are drawn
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
        print(one_json(summary))
    else:
        print_table(summary)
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
        print(one_json(result))
    else:
        print(Path(result["table_md"]).read_text())
        print_table({k: v for k, v in result.items() if k != "cells"})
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
        print(one_json(summary))
    else:
        print_table(summary)
    return 0


def _cmd_suite(args: argparse.Namespace) -> int:
    from ikbench import suite

    if args.action == "list":
        rows = suite.listing(args.suite)
        if args.json:
            print(one_json({"suite": args.suite, "instances": rows}))
            return 0
        if args.suite == suite.SUITE:
            print(f"suite {args.suite}: {len(rows)} instances (rest, 4 nodes, torque RMS, T = 1 s, 20 samples)")
        else:
            print(f"suite {args.suite}: {len(rows)} instances (rest, 4 nodes, torque RMS, 10 samples, other arms)")
        for r in rows:
            e = "not shipped" if r["optimum"] is None else f"E* = {r['optimum']:.6g} N m"
            target = ", ".join(f"{v:g}" for v in r["target"])
            arm = f"  {r['model']} d = {r['dimension']}, T = {r['duration']:g} s" if "model" in r else ""
            print(f"{r['id']}  {r['name']:10s}  target ({target})  {r['distance_m']:.3g} m{arm}  {e}")
        return 0
    if args.action == "run":
        from ikbench.suite.experiment import DEFAULT_SEEDS, suite_run

        seeds = args.seeds if args.seeds is not None else list(DEFAULT_SEEDS)
        total = len(args.algorithms) * len(args.instances or suite.specs(args.suite)) * len(seeds)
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
                    args.name,
                    args.formulation,
                    args.suite,
                )
            finally:
                bar.close()
        if args.json:
            print(one_json(result))
        else:
            for r in result["new_best_known"]:
                print(
                    f"new best known: {r['instance']} {r['best_energy']:.6g} N m by {r['algorithm']} (seed {r['seed']})"
                )
            print_table({k: v for k, v in result.items() if k != "new_best_known"})
        return stop.exit_code(result["status"] == "interrupted")
    if args.action == "verify":
        from ikbench.suite.optima import verify

        ids = [suite.spec(i).id for i in args.instances] if args.instances else None
        rows = verify(ids=ids, workers=args.workers, suite=args.suite)
        if args.json:
            print(one_json({"rows": rows}))
        else:
            for r in rows:
                verdict = "new best known" if r["new_best"] else "agrees" if r["agrees"] else "DISAGREES"
                print(f"{r['id']}  shipped {r['shipped']}  recomputed {r['recomputed']:.6g}  {verdict}")
        return 0 if all(r["agrees"] or r["new_best"] for r in rows) else 1
    from ikbench.suite.leaderboard import report
    from ikbench.suite.peers import PEERS

    summary = report(args.dir, list(PEERS), args.against)
    if args.json:
        print(one_json({k: v for k, v in summary.items() if k != "table"}))
    else:
        print(summary["table"])
        print_table({k: v for k, v in summary.items() if k not in ("table", "rows", "new_best_known")})
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from ikbench.bench import bench_all

    figures = bench_all(quick=args.quick)
    if args.json:
        print(one_json(figures))
    else:
        print_sections(figures)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser for every subcommand."""
    parser = numbers_may_be_negative(argparse.ArgumentParser(prog="ikbench", description=__doc__))
    sub = parser.add_subparsers(dest="command", required=True)

    evolve = subcommand(sub, "evolve", help="plan a motion with a genetic algorithm and log it to MCAP")
    evolve.add_argument("--config", type=path_arg, help="TOML file of settings (flags override it)")
    for option, (_, kwargs) in setting_options().items():
        evolve.add_argument(option, default=None, **kwargs)
    evolve.add_argument("--out", type=path_arg, help="output folder (default runs/<UTC time>-<algorithm>-s<seed>/)")
    evolve.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    evolve.add_argument("--validate", action="store_true", help="validate the result in MuJoCo right after")
    evolve.add_argument(
        "--reference", action="store_true", help="grade the result against the reference optimum (cached on disk)"
    )
    evolve.set_defaults(func=_cmd_evolve)

    optimize = subcommand(sub, "optimize", help="the reference optimum of a problem (gradient method, many starts)")
    optimize.add_argument("--config", type=path_arg, help="TOML file of settings (flags override it)")
    for option, (_, kwargs) in setting_options("optimize").items():
        optimize.add_argument(option, default=None, **kwargs)
    optimize.add_argument("--out", type=path_arg, help="output folder (default runs/<UTC time>-optimize-s<seed>/)")
    optimize.add_argument(
        "--front", action="store_true", help="also the reference error-energy front (epsilon-constraint)"
    )
    optimize.add_argument("--workers", type=int, help="processes for the refinements (default: the machine's cores)")
    optimize.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    optimize.add_argument("--validate", action="store_true", help="validate the optimum in MuJoCo right after")
    optimize.set_defaults(func=_cmd_optimize)

    validate = subcommand(sub, "validate", help="replay a run's best trajectory in MuJoCo and check the torques")
    validate.add_argument("log", type=path_arg, metavar="RUN.mcap")
    validate.add_argument("--tolerance", type=float, default=1e-9, help="relative torque-RMS tolerance (1e-9)")
    validate.add_argument("--kp", type=float, default=400.0, help="PD proportional gain, N m/rad (400)")
    validate.add_argument("--kd", type=float, default=40.0, help="PD derivative gain, N m s/rad (40)")
    validate.add_argument("--render", type=path_arg, metavar="FILE.gif", help="animation by MuJoCo's renderer")
    validate.add_argument("--out", type=path_arg, help="output folder (default: beside the run)")
    validate.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    validate.set_defaults(func=_cmd_validate)

    sweep = subcommand(sub, "sweep", help="run a grid of settings x seeds (the report's tables: table-4.1 ...)")
    sweep.add_argument("grid", metavar="GRID.toml", help="a grid file, or table-4.1 ... table-4.6")
    sweep.add_argument("--workers", type=int, help="local worker processes (default: the machine's cores)")
    sweep.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster, e.g. tcp://127.0.0.1:8786")
    sweep.add_argument(
        "--out",
        type=path_arg,
        help="output folder (default runs/sweep-<name>-<UTC time>/); re-running into it skips complete runs",
    )
    sweep.add_argument("--json", action="store_true", help="print one JSON object")
    sweep.set_defaults(func=_cmd_sweep)

    plot = subcommand(sub, "plot", help="redraw a run's figures from its log")
    plot.add_argument("log", type=path_arg, metavar="RUN.mcap")
    plot.add_argument("--out", type=path_arg, help="output folder (default: beside the log)")
    plot.set_defaults(func=_cmd_plot)
    recover = subcommand(sub, "recover", help="a complete, indexed copy of a log cut off by a crash (players open it)")
    recover.add_argument("log", type=path_arg, metavar="RUN.mcap")
    recover.add_argument("-o", "--output", type=path_arg, help="the copy (default: RUN.recovered.mcap beside it)")
    recover.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    recover.set_defaults(func=_cmd_recover)
    suite = subcommand(sub, "suite", help="the benchmark suite: instances with known optima, peers, ECDFs")
    actions = suite.add_subparsers(dest="action", required=True)
    listing = subcommand(actions, "list", help="the suite's instances, targets and E*")
    listing.add_argument("--suite", choices=SUITE_NAMES, default=SUITE_NAMES[0], help="which suite")
    listing.add_argument("--json", action="store_true", help="print one JSON object")
    run = subcommand(actions, "run", help="instances x algorithms x seeds, resumable; IOHprofiler data in OUT/ioh")
    run.add_argument(
        "algorithms",
        nargs="+",
        metavar="ALGORITHM",
        help="peers and ikbench's own (a wrong name lists them), or yours as module:callable",
    )
    run.add_argument("--name", help="the name of your optimiser's runs (default: its import path)")
    run.add_argument(
        "--formulation", choices=("exact", "constrained", "report"), help="what your optimiser solves (default exact)"
    )
    run.add_argument("--out", type=path_arg, required=True, help="output folder; a re-run into it skips complete runs")
    run.add_argument("--instances", nargs="+", metavar="ID", help="ids, numbers or names (default: all of --suite)")
    run.add_argument("--suite", choices=SUITE_NAMES, default=SUITE_NAMES[0], help="the suite whose instances run")
    run.add_argument("--seeds", nargs="+", type=int, help="seeds (default 0 1 2 3 4)")
    run.add_argument("--budget", type=int, help="evaluations per run (default the report's 15300)")
    run.add_argument("--workers", type=int, help="local worker processes (default: the machine's cores)")
    run.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster, e.g. tcp://127.0.0.1:8786")
    run.add_argument("--json", action="store_true", help="print one JSON object")
    verify = subcommand(actions, "verify", help="recompute the shipped E* by the same wide searches and compare")
    verify.add_argument("--instances", nargs="+", metavar="ID", help="ids, numbers or names (default: all of --suite)")
    verify.add_argument("--suite", choices=SUITE_NAMES, default=SUITE_NAMES[0], help="the suite whose E* to verify")
    verify.add_argument("--workers", type=int, default=1, help="processes per search")
    verify.add_argument("--json", action="store_true", help="print one JSON object")
    rep = subcommand(actions, "report", help="the ECDF, the fixed-budget table and the workspace map of a suite run")
    rep.add_argument("dir", type=path_arg, metavar="DIR", help="the folder of ikbench suite run --out")
    rep.add_argument("--against", metavar="ARCHIVE", help="draw and tabulate beside a shipped archive: leaderboard")
    rep.add_argument("--json", action="store_true", help="print one JSON object")
    suite.set_defaults(func=_cmd_suite)
    bench = subcommand(sub, "bench", help="speed benchmarks")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--quick", action="store_true", help="fewer repeats, no GA runs (a smoke test)")
    bench.set_defaults(func=_cmd_bench)
    return parser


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
        if not interrupted_import(exc):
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
