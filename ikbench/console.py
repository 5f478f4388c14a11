"""The command line's process and its terminal: signals as requests to stop, progress bars on stderr."""

from __future__ import annotations

import json
import math
import signal
import sys
from collections.abc import Mapping
from typing import Any


class Stop:
    """SIGINT and SIGTERM ask the work to stop after the current generation (start, run): the log is
    closed as interrupted and the exit code is 128 + the signal's number (130, 143). A second
    signal (Ctrl-C or SIGTERM) stops at once."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    @property
    def stop(self) -> bool:
        return self.signum is not None

    def _handle(self, signum: int, frame: object) -> None:
        self.signum = signum
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, _at_once)  # a second signal, either one, stops at once
        print(f"\n{signal.Signals(signum).name}: finishing the current step and closing the log", file=sys.stderr)

    def __enter__(self) -> Stop:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)  # type: ignore[arg-type]

    def exit_code(self, interrupted: bool) -> int:
        """0, or 128 + the signal that interrupted the work."""
        return 128 + self.signum if interrupted and self.signum is not None else (130 if interrupted else 0)


def _at_once(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


class Bar:
    """A tqdm progress bar on stderr when stderr is a terminal; silent otherwise (never on stdout)."""

    def __init__(self, total: int | None, unit: str) -> None:
        self._bar = None
        if sys.stderr.isatty():
            from tqdm import tqdm

            self._bar = tqdm(total=total, unit=unit, file=sys.stderr, dynamic_ncols=True, leave=False)

    def update(self, done: int, note: str = "", total: int | None = None) -> None:
        if self._bar is not None:
            if total is not None:
                self._bar.total = total
            self._bar.n = done
            if note:
                self._bar.set_postfix_str(note, refresh=False)
            self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def finite(value: Any) -> Any:
    """``value`` with every non-finite number as None (JSON has no NaN or infinity)."""
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def one_json(summary: Mapping[str, Any]) -> str:
    """One line of strict JSON (a figure that is not a number, such as the mean of no runs, is null)."""
    return json.dumps(finite(dict(summary)), allow_nan=False)


def print_table(rows: dict) -> None:
    width = max(map(len, rows))
    for key, value in rows.items():
        if isinstance(value, float):
            value = f"{value:.6g}"
        elif isinstance(value, list):
            value = "[" + ", ".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in value) + "]"
        print(f"{key:<{width}}  {value}")


def print_sections(figures: dict, indent: str = "") -> None:
    for key, value in figures.items():
        if isinstance(value, dict):
            print(f"{indent}[{key}]")
            print_sections(value, indent + "  ")
        else:
            print(f"{indent}{key:42s} {value:.4g}" if isinstance(value, float) else f"{indent}{key:42s} {value}")


def print_run(summary: Mapping[str, Any], as_json: bool = False) -> None:
    """Print evolve's or optimize's summary: one JSON object, or its tables (the baseline, the grading
    against the reference and the validation in MuJoCo under their own titles)."""
    if as_json:
        print(one_json(summary))
        return
    nested = ("validation", "reference", "baseline")
    print_table({k: v for k, v in summary.items() if k not in nested})
    for key, title in (("baseline", "trivial baseline"), ("reference", "graded against the reference optimum")):
        if key in summary:
            print(f"\n{title}:")
            print_table({k: v for k, v in summary[key].items() if not isinstance(v, dict)})
    if "validation" in summary:
        print("\nvalidation in MuJoCo:")
        print_table(summary["validation"])
