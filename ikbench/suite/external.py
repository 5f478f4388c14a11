"""Anyone's optimiser through the whole benchmark: a callable given an instance (and a seed), named by its
import path (``my_module:optimise``, as ``ikbench suite run`` takes it) or passed as an object
(:func:`ikbench.suite.run`).

It becomes a contender like the peers (:class:`~ikbench.suite.peers.Peer`): its runs get the trace, the
IOHprofiler data, the MCAP log under its name, the resume and the workers. A module or a callable that does
not exist, an optimiser that raises or that evaluates nothing, are each refused in one line.
"""

from __future__ import annotations

import contextlib
import inspect
import re
import sys
from collections.abc import Callable
from importlib import import_module
from pathlib import Path
from typing import Any

from ikbench.errors import InputError
from ikbench.evaluation import BudgetExhausted
from ikbench.suite.instance import FORMULATIONS, Instance
from ikbench.suite.natives import NATIVES
from ikbench.suite.peers import PEERS, Peer

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")  # a contender's name: it names its folders
_PATH = re.compile(r"(?P<module>[A-Za-z_][\w.]*):(?P<attr>[A-Za-z_][\w.]*)")
EXTERNAL_LIBRARY = "external"  # a Peer's library for an outside optimiser (nothing to install)

_REGISTERED: dict[str, Peer] = {}  # this process's outside contenders, found by name in forked workers too


def is_import_path(text: str) -> bool:
    """Whether ``text`` names a callable by its import path (``module:callable``)."""
    return ":" in text


def load(path: str) -> Callable[..., Any]:
    """The callable at ``path`` (``module:callable``, the module found from the working folder too);
    InputError in one line when the module or the callable does not exist, or importing it raises."""
    match = _PATH.fullmatch(path)
    if match is None:
        raise InputError(
            f"{path!r} is not an optimiser's import path; expected module:callable, e.g. my_module:optimise"
        )
    module_name, attribute = match["module"], match["attr"]
    if str(Path.cwd()) not in sys.path and "" not in sys.path:
        sys.path.insert(0, str(Path.cwd()))  # a user's module beside them, as `python -m` would find it
    try:
        module = import_module(module_name)
    except ModuleNotFoundError as exc:
        raise InputError(f"{path}: no module named {exc.name!r} (is it on the Python path?)") from None
    except Exception as exc:
        raise InputError(f"{path}: importing {module_name} raised {type(exc).__name__}: {str(exc)[:200]}") from None
    target: Any = module
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise InputError(f"{path}: module {module_name} has no {attribute!r}")
        target = getattr(target, part)
    if not callable(target):
        raise InputError(f"{path}: {attribute} is a {type(target).__name__}, not a callable")
    return target


def _takes_seed(optimise: Callable[..., Any]) -> bool:
    """Whether ``optimise`` takes a second positional argument (the seed)."""
    try:
        parameters = list(inspect.signature(optimise).parameters.values())
    except (TypeError, ValueError):
        return True
    positional = [p for p in parameters if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return len(positional) >= 2 or any(p.kind == p.VAR_POSITIONAL for p in parameters)


def contender(optimise: Callable[..., Any] | str, name: str | None = None, formulation: str | None = None) -> Peer:
    """An outside optimiser as a contender, registered in this process under its name (default: the import
    path with ``.`` for ``:``, or the callable's ``__name__``); its formulation ``formulation``, else its
    ``formulation`` attribute, else ``exact``."""
    function = load(optimise) if isinstance(optimise, str) else optimise
    if not callable(function):
        raise InputError(f"an optimiser is a callable given an instance (and a seed), got {type(function).__name__}")
    default = optimise.replace(":", ".") if isinstance(optimise, str) else getattr(function, "__name__", "")
    name = name or default
    if not NAME.fullmatch(name):
        raise InputError(
            f"optimiser name {name[:60]!r} is not allowed; a name is 1-100 letters, digits, '.', '_' or '-' "
            "(it names its folders): give one with --name"
        )
    if name in PEERS or name in NATIVES:
        raise InputError(f"{name!r} is the name of the suite's own contender; give another with --name")
    formulation = formulation or getattr(function, "formulation", "exact")
    if formulation not in FORMULATIONS:
        raise InputError(f"formulation must be one of {', '.join(FORMULATIONS)}, got {formulation!r}")
    seeded = _takes_seed(function)

    def run(instance: Instance, seed: int) -> None:
        with contextlib.suppress(BudgetExhausted):  # the usual end (one that raises: named by the suite run)
            function(instance, seed) if seeded else function(instance)
        if instance.evaluations == 0:
            raise InputError(
                f"{name} evaluated nothing on {instance.id} (seed {seed}): an optimiser calls instance(X) "
                "with a batch of points"
            )

    peer = Peer(name, run, formulation, EXTERNAL_LIBRARY, f"{default} (an outside optimiser)")
    _REGISTERED[name] = peer
    return peer


def registered(name: str) -> Peer | None:
    """The outside contender registered under ``name`` in this process (or the one it was forked from)."""
    return _REGISTERED.get(name)
