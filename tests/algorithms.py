"""An algorithm as a run builds it, for tests that look inside one (its encoding, its variation)."""

from ikbench.config import RunConfig
from ikbench.solvers import make_algorithm


def algorithm_of(cfg: RunConfig, arm):
    """The algorithm of ``cfg`` with its parameters, problem, objective and seed."""
    return make_algorithm(cfg.algorithm, cfg.params, cfg.problem, arm, cfg.objective(), cfg.seed)


class GAView:
    """A GA's variation and encoding in one object: ``initialize``/``vary`` are its operators, the rest
    (``final``, ``samples``, ``trajectories``, ``representation``, ...) its encoding's."""

    def __init__(self, ga) -> None:
        self.variation, self.encoding = ga.variation, ga.encoding

    def initialize(self, rng):
        return self.variation.initialize(rng)

    def vary(self, parents, rng):
        return self.variation.vary(parents, rng)

    def __getattr__(self, name: str):
        return getattr(self.encoding, name)


def ga_of(cfg: RunConfig, arm) -> GAView:
    """The GA of ``cfg`` (the CGA or the polynomial GA) as a :class:`GAView`."""
    return GAView(algorithm_of(cfg, arm))
