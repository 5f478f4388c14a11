"""ikbench's own algorithms as suite contenders, through the same door as the peers: each is an adapter
``(instance, seed) -> None`` that evaluates only through the instance (its counter, its budget, its
anytime record), so every contender's runs are counted, stopped and recorded by one rule.

The GAs run as ``ikbench evolve`` runs them, on the instance's problem with the report's fitness
settings and the instance's budget alone ending the run (``budget`` without ``generations``); their
batches and their polish are the instance's evaluations
(:meth:`~ikbench.suite.instance.Instance.evaluated`). The reference optimiser runs as ``ikbench
optimize`` does, its refinements charged to the instance's counter, each full-resolution optimum
that reaches the target offered to the instance's record at the evaluation that ended it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ikbench.config import OPTIMIZE, make_config
from ikbench.optimize import LocalResult, optimize
from ikbench.run import search
from ikbench.solvers.base import Params
from ikbench.suite.instance import Instance
from ikbench.suite.peers import Peer
from ikbench.suite.record import instance_settings


def evolved(settings: dict) -> Callable[[Instance, int], None]:
    """The adapter of the registered algorithm ``settings`` name (with its parameters) on an instance."""

    def run(instance: Instance, seed: int) -> None:
        cfg = make_config({**instance_settings(instance.spec, seed), **settings, "budget": instance.budget})
        search(cfg, instance.arm, problem=lambda algorithm: instance.evaluated(cfg.objective(), algorithm.encoding))

    return run


def reference_optimiser(instance: Instance, seed: int) -> None:
    """``ikbench optimize`` (multi-start SLSQP, coarse to fine) on the instance, on one process."""
    cfg = make_config({**instance_settings(instance.spec, seed), "algorithm": OPTIMIZE})
    problem = cfg.problem

    def on_start(_: int, result: LocalResult) -> None:
        if len(result.samples) != problem.samples:  # a coarse phase's: another problem's energy
            return
        x = instance.x_of(result.samples[None])
        energy = np.array([result.energy])
        reached = np.array([result.violation <= instance.tolerance])
        instance.anytime.offer(instance.evaluations - 1, x, energy, energy, reached)

    optimize(instance.arm, problem, cfg.starts, seed, on_start=on_start, evaluations=instance.counter)


GA = Params().population  # a GA's first generation: the least budget it runs on

NATIVES = {
    p.name: p
    for p in (
        Peer("ikbench-cga", evolved({"algorithm": "cga"}), "report", "ikbench", "the report's CGA (lambda 0.001)", GA),
        Peer(
            "ikbench-exact", evolved({"algorithm": "cga", "reach": "exact"}), "exact", "ikbench", "CGA, exact reach", GA
        ),
        Peer(
            "ikbench-exact-polish",
            evolved({"algorithm": "cga", "reach": "exact", "polish": 10}),
            "exact",
            "ikbench",
            "exact reach with the memetic polish every 10 generations",
            GA,
        ),
        Peer("ikbench-nsga2", evolved({"algorithm": "nsga2"}), "report", "ikbench", "NSGA-II on (error, energy)", GA),
        Peer("ikbench-optimize", reference_optimiser, "constrained", "ikbench", "multi-start SLSQP, coarse to fine"),
    )
}
