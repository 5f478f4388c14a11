"""The command line's options: generated from the settings' schemas, and argparse's small helpers.

An algorithm's new parameter (a field of its parameter dataclass, :func:`ikbench.solvers.base.setting`)
is a setting, and so a flag of ``ikbench evolve``, with its type, choices and help, and its refusal
by :func:`ikbench.config.make_config` (its bounds), without a line here or in :mod:`ikbench.cli`.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from ikbench.solvers import NAMES as ALGORITHMS


def number_or_rule(text: str) -> float | str:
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
            kwargs.update(type=number_or_rule, metavar=f"S|{RULE_OR_NUMBER[name]}")
        elif schema["type"] == "string" and "enum" in schema:  # evolve runs the algorithms (optimize its own)
            kwargs["choices"] = list(ALGORITHMS) if name == "algorithm" else list(schema["enum"])
        elif schema["type"] == "string":
            kwargs.update(metavar=name.upper())
        elif schema["type"] == "array":
            fixed = schema["minItems"] == schema["maxItems"]
            kwargs.update(nargs=schema["minItems"] if fixed else "+", type=float, metavar=name.upper())
        else:
            kwargs["type"] = int if schema["type"] == "integer" else float
        options["--" + name.replace("_", "-")] = (name, kwargs)
    return options


def settings_of(args: argparse.Namespace, options: dict[str, tuple[str, dict]]) -> dict:
    """The config file's settings, overridden by the options given."""
    from ikbench.config import read_toml

    settings = read_toml(args.config) if args.config else {}
    for option, (name, _) in options.items():
        value = getattr(args, option.lstrip("-").replace("-", "_"))
        if value is not None:
            settings[name] = value
    return settings


NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


def numbers_may_be_negative(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser._negative_number_matcher = NEGATIVE_NUMBER
    return parser


def path_arg(text: str) -> Path:
    """An argparse type for file and folder options: an empty name is refused (Path("") is ".")."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty name is not a path")
    return Path(text)


def subcommand(sub: argparse._SubParsersAction, name: str, **kwargs: Any) -> argparse.ArgumentParser:
    return numbers_may_be_negative(sub.add_parser(name, **kwargs))
