"""The reference optimum E* of a problem (``ikbench optimize``): direct transcription, exact gradients,
SLSQP from many starts, coarse to fine.

- :mod:`~ikbench.optimize.transcription`: the samples as decision variables, the energy's objective
  with its exact gradient, the reach constraint, one local refinement (:func:`refine`);
- :mod:`~ikbench.optimize.starts`: the starts over the IK set's redundancy and the trivial baseline;
- :mod:`~ikbench.optimize.search`: the global coarse-to-fine search and its result (:class:`Optimum`);
- :mod:`~ikbench.optimize.front`: the error-energy front by the epsilon-constraint method.

The names below are loaded on first use (SciPy's optimisers are a tenth of a second to import, and
a GA run that is not graded never needs them).
"""

from importlib import import_module
from typing import TYPE_CHECKING, Any

DEFAULT_STARTS = 48  # starts of the search's first (coarsest) phase

_WHERE = {
    "reference_front": "front",
    "Optimum": "search",
    "optimize": "search",
    "search_size": "search",
    "Baseline": "starts",
    "baseline": "starts",
    "start_set": "starts",
    "LocalResult": "transcription",
    "Transcription": "transcription",
    "refine": "transcription",
}

if TYPE_CHECKING:
    from ikbench.optimize.front import reference_front
    from ikbench.optimize.search import Optimum, optimize, search_size
    from ikbench.optimize.starts import Baseline, baseline, start_set
    from ikbench.optimize.transcription import LocalResult, Transcription, refine


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(import_module(f"ikbench.optimize.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'ikbench.optimize' has no attribute {name!r}")


__all__ = [
    "DEFAULT_STARTS",
    "Baseline",
    "LocalResult",
    "Optimum",
    "Transcription",
    "baseline",
    "optimize",
    "reference_front",
    "refine",
    "search_size",
    "start_set",
]
