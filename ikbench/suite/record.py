"""A suite instance's run as a run log: what an external optimiser did, in evolve's ``run.mcap`` layout."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ikbench.config import EXTERNAL, RunConfig, make_config
from ikbench.errors import InputError
from ikbench.evaluation import Improvement
from ikbench.run import bests_of_samples, record_run
from ikbench.solvers.driver import Generation
from ikbench.suite.instances import START_DEG, InstanceSpec
from ikbench.summary import RunSummary

if TYPE_CHECKING:
    from ikbench.robot import AnyArm


class Searched(Protocol):
    """What a run log of a search on an instance is written from (a :class:`~ikbench.suite.instance.Instance`)."""

    spec: InstanceSpec
    arm: AnyArm
    formulation: str
    optimum: float | None

    @property
    def id(self) -> str: ...
    @property
    def evaluations(self) -> int: ...
    @property
    def improvements(self) -> list[Improvement]: ...
    def samples_of(self, x: np.ndarray) -> np.ndarray: ...


def instance_settings(spec: InstanceSpec, seed: int = 0) -> dict:
    """The run settings of a suite instance's problem (the report's fitness settings)."""
    p = spec.problem()
    return {
        "model": spec.model,
        "target": list(p.target),
        "start": list(START_DEG) if spec.start is None else [float(a) for a in np.degrees(spec.start)],
        "samples": p.samples,
        "duration": p.duration,
        "boundary": p.boundary,
        "energy": p.energy,
        "quadrature": p.quadrature,
        "seed": seed,
    }


def instance_config(instance: Searched, seed: int = 0) -> RunConfig:
    """The run config of an external optimiser's run on a suite instance (algorithm ``external``)."""
    return make_config({**instance_settings(instance.spec, seed), "algorithm": EXTERNAL})


def write_instance_log(instance: Searched, out_dir: str | Path, optimizer: str, seed: int = 0) -> RunSummary:
    """``out_dir/run.mcap`` of what ``instance`` saw: one generation per improvement, the best as the result."""
    if not instance.improvements:
        raise InputError(f"{instance.id}: no evaluation reached the target yet; there is no result to log")
    cfg = instance_config(instance, seed)
    arm = instance.arm
    found = instance.improvements
    samples = np.stack([instance.samples_of(m.x) for m in found])
    sigmas = (cfg.fitness.sigma_error, cfg.fitness.sigma_energy)
    history = [
        (Generation.of_best(k, m.evaluations, best, m.batch_mean, m.batch_worst, m.elapsed_s, sigmas), best)
        for k, (m, best) in enumerate(
            zip(found, bests_of_samples(cfg, arm, samples, [m.value for m in found]), strict=True)
        )
    ]
    final = history[-1][1]
    extra = {
        "optimizer": optimizer,
        "instance": instance.id,
        "formulation": instance.formulation,
        "generations": len(history) - 1,
        "evaluations": instance.evaluations,
        "elapsed_s": instance.improvements[-1].elapsed_s,
        "fitness_value": instance.improvements[-1].value,
    }
    if instance.optimum is not None:
        extra.update(optimum=instance.optimum, precision=float(np.float64(final.torque_rms) / instance.optimum - 1.0))
    return record_run(cfg, arm, history, final, extra, out_dir)
