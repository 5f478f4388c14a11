"""A run's result, typed: what ``evolve``, ``optimize`` and a suite instance's log return.

:class:`RunSummary` is a dataclass with one field a figure (units in the comments); it reads as the
mapping it replaces (``summary["torque_rms"]``, ``"reference" in summary``), and :meth:`RunSummary.to_dict`
is the JSON object that ``--json`` prints and the ``/ikbench/result`` message holds: the fields that are
set, in this order, with the reference optimiser's search figures and a suite instance's fields in it.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

# Fields that hold a block or figure only some runs have: left out of to_dict() while None.
_OPTIONAL = ("polish_evaluations", "solver_status", "stop", "front", "reference", "figures", "validation")


@dataclass(eq=False)
class RunSummary(Mapping[str, Any]):
    """One run's result: its settings, the best trajectory's figures, how the search went and ended."""

    status: str  # "completed" | "interrupted"
    algorithm: str  # the algorithm, "optimize" or "external"
    fitness: str  # the fitness form (optimize: "energy")
    energy: str  # the energy minimised
    boundary: str
    quadrature: int
    seed: int
    target: list[float]  # m
    effector: list[float]  # the best trajectory's final effector position, m
    error: float  # squared distance to the target, m^2
    distance_mm: float
    simple_energy: float  # on the evaluation grid
    torque_rms: float  # N m, on the evaluation grid
    torque_rms_dense: float  # N m, on a 1 ms grid
    fitness_value: float
    log: str  # the run.mcap path
    foxglove_layout: str  # the layout file's path
    generations: int = 0
    evaluations: int = 0
    polish_evaluations: int | None = None  # evolve: the memetic polish's share of ``evaluations``
    elapsed_s: float = 0.0  # the search's wall time, s
    solver_status: str | None = None  # optimize: "converged" | "not converged" | "infeasible"
    stop: str | None = None  # why the search ended: one of ikbench.evaluation.STOP_REASONS
    search: dict[str, Any] = field(default_factory=dict)  # optimize: starts, local optima, baseline, ...
    front: list[dict[str, float]] | None = None  # optimize --front: the error-energy front, point by point
    reference: dict | None = None  # evolve --reference: graded against E*
    figures: list[str] | None = None  # the figures' paths, when drawn
    validation: dict | None = None  # --validate: the MuJoCo check's summary
    extra: dict[str, Any] = field(default_factory=dict)  # a suite instance's: optimizer, instance, precision, ...

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of this result (the ``--json`` output and the result message's fields)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("search", "extra"):
                out.update(value)
            elif value is not None or f.name not in _OPTIONAL:
                out[f.name] = value
        return out

    def update(self, **values: Any) -> None:
        """Set fields by name; a name that is not a field goes to ``extra`` (a suite instance's figures)."""
        names = {f.name for f in fields(self)} - {"extra"}
        for key, value in values.items():
            if key in names:
                setattr(self, key, value)
            else:
                self.extra[key] = value

    def __getitem__(self, key: str) -> Any:
        return self.to_dict()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.to_dict())

    def __len__(self) -> int:
        return len(self.to_dict())
