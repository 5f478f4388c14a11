"""The ``ikbench`` command line: parsing and printing only; the work is library calls."""

from __future__ import annotations

import argparse
import json
import sys

from ikbench.errors import InputError


def _cmd_bench(args: argparse.Namespace) -> int:
    from ikbench.arm import Arm
    from ikbench.bench import bench_dynamics

    figures = {"dynamics": bench_dynamics(Arm.load(), repeats=3 if args.quick else 20)}
    if args.json:
        print(json.dumps(figures))
    else:
        for section, values in figures.items():
            print(f"[{section}]")
            for key, value in values.items():
                print(f"  {key:45s} {value:.4g}" if isinstance(value, float) else f"  {key:45s} {value}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser for every subcommand."""
    parser = argparse.ArgumentParser(prog="ikbench", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser("bench", help="speed benchmarks")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--quick", action="store_true", help="fewer repeats, no GA runs (a smoke test)")
    bench.set_defaults(func=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"ikbench {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
