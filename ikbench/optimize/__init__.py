"""The reference optimum E* of a problem (``ikbench optimize``): direct transcription, exact gradients,
SLSQP from many starts, coarse to fine.

- :mod:`~ikbench.optimize.transcription`: the samples as decision variables, the energy's objective
  with its exact gradient, the reach constraint, one local refinement (:func:`refine`);
- :mod:`~ikbench.optimize.starts`: the starts over the IK set's redundancy and the trivial baseline;
- :mod:`~ikbench.optimize.search`: the global coarse-to-fine search and its result (:class:`Optimum`);
- :mod:`~ikbench.optimize.front`: the error-energy front by the epsilon-constraint method.
"""

from ikbench.optimize.front import reference_front
from ikbench.optimize.search import DEFAULT_STARTS, Optimum, optimize, search_size
from ikbench.optimize.starts import Baseline, baseline, start_set
from ikbench.optimize.transcription import LocalResult, Transcription, refine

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
