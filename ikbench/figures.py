"""What a run's figures show, read from its log: plain arrays and labels, no drawing (:mod:`ikbench.plot`
draws them).

Reading a log needs the run log's reader, the trajectory and the arm; drawing needs matplotlib alone.
Kept apart, a run's figures are read by the process that wrote the log (which has the first three
loaded) and drawn by one that imported matplotlib meanwhile (:mod:`ikbench.standby`). So this module
imports nothing heavy at its top: the drawing process unpickles these classes and needs none of it.

Angles are in degrees, lengths in metres, times in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ikbench.errors import InputError

if TYPE_CHECKING:
    from ikbench.robot import AnyArm
    from ikbench.runlog import RunLog


@dataclass(frozen=True)
class JointsFigure:
    """``joints.png``: the joint angles over time, dense q(t) and the samples, with the limits."""

    title: str
    t: np.ndarray  # (T,) s, dense
    q: np.ndarray  # (T, 4) deg
    ts: np.ndarray  # (N,) s, the samples
    qs: np.ndarray  # (N, 4) deg
    lower: np.ndarray  # (4,) deg
    upper: np.ndarray  # (4,) deg


@dataclass(frozen=True)
class View:
    """One view's points: ``x`` and ``y`` ``(K,)`` m (side view: r, the horizontal distance along the arm's
    plane, and z; top view: x and y)."""

    x: np.ndarray
    y: np.ndarray


@dataclass(frozen=True)
class ArmFigure:
    """``arm.png``: the arm at the start and at the end, its effector's path and the target, side and top."""

    distance_mm: float  # the final distance to the target
    start: tuple[View, View]  # (side, top): the joint positions at the start
    end: tuple[View, View]
    path: tuple[View, View]  # the effector at the samples
    target: tuple[View, View]


@dataclass(frozen=True)
class ConvergenceFigure:
    """``convergence.png``: best and mean fitness per generation; the best individual's error and energies."""

    fitness: str  # the fitness's name
    generation: np.ndarray  # (G,)
    best: np.ndarray  # (G,) fitness
    mean: np.ndarray
    error: np.ndarray  # (G,) m^2, the best individual's
    simple_energy: np.ndarray
    torque_rms: np.ndarray  # N m
    reference: tuple[float, float] | None  # (E*, the trivial baseline's energy) when the run was graded


@dataclass(frozen=True)
class StartsFigure:
    """``convergence.png`` of a reference-optimiser run: each start's local optimum and the best so far."""

    energy: str  # the energy's name
    index: np.ndarray  # (S,)
    value: np.ndarray  # (S,) each start's local optimum
    feasible: np.ndarray  # (S,) bool: it reached the target
    best: np.ndarray  # (S,) the best so far (NaN until one at full resolution is feasible)
    baseline: float | None  # the trivial baseline's energy


@dataclass(frozen=True)
class FrontSeries:
    """One front of NSGA-II's: its members' energies and errors (m^2), and its legend's note."""

    energy: np.ndarray
    error: np.ndarray
    note: str


@dataclass(frozen=True)
class FrontFigure:
    """``front.png``: NSGA-II's initial and final fronts, the reference front, the run's best and E*."""

    energy: str  # the energy's name
    reference_front: FrontSeries | None
    fronts: tuple[FrontSeries, ...]  # (initial, final), or none
    best: tuple[float, float] | None  # the run's best: (energy, error m^2)
    reference_energy: float | None  # E*
    reached_m: float  # the distance to the target within which a run reaches it


@dataclass(frozen=True)
class TorquesFigure:
    """``torques.png`` of a validation: the analytic torques (ours, at the samples) against MuJoCo's (at the
    samples and dense), per joint, N m."""

    ts: np.ndarray  # (N,) s
    analytic: np.ndarray  # (N, 4)
    mujoco: np.ndarray  # (N, 4)
    t_dense: np.ndarray  # (T,) s
    mujoco_dense: np.ndarray  # (T, 4)


@dataclass(frozen=True)
class TrackingFigure:
    """``tracking.png`` of a validation: the planned against the forward-simulated joint angles, deg."""

    t: np.ndarray  # (T,) s
    planned: np.ndarray  # (T, 4) deg
    simulated: np.ndarray  # (T, 4) deg
    lower: np.ndarray  # (4,) deg
    upper: np.ndarray  # (4,) deg


@dataclass(frozen=True)
class CellPoint:
    """One cell of a sweep: its label (the axes' values) and the means and stds over its seeds."""

    label: str
    energy: float
    energy_std: float
    error: float  # m^2
    error_std: float


@dataclass(frozen=True)
class SweepFigure:
    """``error_vs_energy.png`` of a sweep: each cell's mean error against its mean energy, with the E* and
    trivial baseline of each problem."""

    name: str  # the sweep's
    energy: str  # the energy axis's label
    cells: tuple[CellPoint, ...]  # the cells with a completed run
    references: tuple[tuple[float, float], ...]  # (E*, the baseline's energy) of each problem on this energy
    legend: bool  # few enough cells to name each


def sweep_figure(name: str, axes: list[str], cells: list[dict]) -> SweepFigure:
    """The figure of a sweep ``name`` over ``axes`` from its cells' statistics
    (:func:`ikbench.sweep.tables.cell_statistics`). The energy axis is the one the cells optimised (the
    simple energy when they differ)."""
    from ikbench.problem import ENERGIES

    kinds = {c.get("energy_kind", "simple") for c in cells}
    kind = ENERGIES[kinds.pop() if len(kinds) == 1 else "simple"]
    references: dict[float, float] = {}
    for c in cells:
        if c.get("energy_kind") == kind.name:
            references.setdefault(float(c["reference_energy"]), float(c["baseline_energy"]))
    return SweepFigure(
        name=name,
        energy=f"{kind.label} (mean over seeds)",
        cells=tuple(
            CellPoint(
                label=", ".join(f"{k}={v}" for k, v in c.items() if k in axes),
                energy=float(c[f"{kind.field}_mean"]),
                energy_std=float(c[f"{kind.field}_std"]),
                error=float(c["error_mean"]),
                error_std=float(c["error_std"]),
            )
            for c in cells
            if c["runs"]  # a cell with no completed run has nothing to draw
        ),
        references=tuple(references.items()),
        legend=len(cells) <= 20,
    )


def _in_plane(points: np.ndarray, theta1: float | np.ndarray) -> np.ndarray:
    """Signed horizontal distance of ``points`` ``(..., 3)`` along the direction theta1."""
    return points[..., 0] * np.cos(theta1) + points[..., 1] * np.sin(theta1)


def _views(points: np.ndarray, theta1: float | np.ndarray) -> tuple[View, View]:
    """``points`` ``(K, 3)`` m in the side view (in the plane of theta1) and the top view."""
    points = np.atleast_2d(points)
    return View(np.atleast_1d(_in_plane(points, theta1)), points[:, 2]), View(points[:, 0], points[:, 1])


def joints_figure(run: RunLog, arm: AnyArm) -> JointsFigure:
    """The joint angles of the run's latest trajectory."""
    from ikbench.runlog import sampled
    from ikbench.trajectory import trajectory_from_dict

    msg = run.latest_trajectory()
    traj = trajectory_from_dict(msg["representation"])
    t = np.linspace(0.0, traj.duration, 400)
    ts, qs, _, _ = sampled(msg, int(run.config["samples"]))
    return JointsFigure(
        title=f"Joint trajectories ({run.config['algorithm']}, seed {run.config['seed']})",
        t=t,
        q=np.degrees(traj.evaluate(t)[0]),
        ts=ts,
        qs=np.degrees(qs),
        lower=np.degrees(arm.lower),
        upper=np.degrees(arm.upper),
    )


def arm_figure(run: RunLog, arm: AnyArm) -> ArmFigure:
    """The arm at the start and at the end of the run's latest trajectory, with the target."""
    from ikbench.problem import distance_mm
    from ikbench.runlog import sampled

    msg = run.latest_trajectory()
    q = sampled(msg, int(run.config["samples"]))[1]
    target = np.asarray(run.config["target"], dtype=float)
    from ikbench.robot import side_headings

    plane = side_headings(arm, q, target)  # the side view's plane at each sample
    return ArmFigure(
        distance_mm=distance_mm(msg["error"]),
        start=_views(arm.joint_positions(q[0]), plane[0]),
        end=_views(arm.joint_positions(q[-1]), plane[-1]),
        path=_views(arm.effector(q), plane),
        target=_views(target, plane[-1]),
    )


def convergence_figure(run: RunLog) -> ConvergenceFigure | StartsFigure:
    """The run's generations; a reference-optimiser log (no generations) gets its starts instead."""
    gens = run.generations
    if not gens and run.config.get("algorithm") == "optimize":
        return starts_figure(run)
    if not gens:
        raise InputError(f"{run.path} has no /ikbench/generation messages to plot")
    ref = (run.result or {}).get("reference")

    def column(key: str) -> np.ndarray:
        return np.array([r[key] for r in gens], dtype=float)

    return ConvergenceFigure(
        fitness=str(run.config["fitness"]),
        generation=np.array([r["index"] for r in gens]),
        best=column("best_fitness"),
        mean=column("mean_fitness"),
        error=column("best_error"),
        simple_energy=column("best_simple_energy"),
        torque_rms=column("best_torque_rms"),
        reference=(float(ref["energy"]), float(ref["baseline"]["energy"])) if ref else None,
    )


def starts_figure(run: RunLog) -> StartsFigure:
    """The reference optimiser's starts."""
    from ikbench.runlog import TOPIC_START

    starts = run.contents.messages.get(TOPIC_START, [])
    if not starts:
        raise InputError(f"{run.path} has no {TOPIC_START} messages to plot")
    baseline = (run.result or {}).get("baseline")
    return StartsFigure(
        energy=str(run.config["energy"]),
        index=np.array([s["index"] for s in starts]),
        value=np.array([s["energy"] for s in starts], dtype=float),
        feasible=np.array([s["feasible"] for s in starts], dtype=bool),
        best=np.array([s.get("best_energy", np.nan) for s in starts], dtype=float),
        baseline=float(baseline["energy"]) if baseline else None,
    )


def front_figure(run: RunLog) -> FrontFigure:
    """NSGA-II's fronts (and the reference front of a graded or ``optimize --front`` run)."""
    from ikbench.problem import ENERGIES, REACHED_M
    from ikbench.runlog import TOPIC_FRONT

    fronts = run.contents.messages.get(TOPIC_FRONT, [])
    reference = (run.result or {}).get("front")
    if not fronts and not reference:
        raise InputError(f"{run.path} has no {TOPIC_FRONT} messages or reference front to plot")

    def series(points: list[dict], note: str) -> FrontSeries:
        energy = np.array([p["energy"] for p in points], dtype=float)
        return FrontSeries(energy, np.maximum([p["error"] for p in points], 1e-30), note)

    shown = (fronts[0], fronts[-1]) if fronts else ()
    result = run.result or {}
    ref = result.get("reference")
    return FrontFigure(
        energy=str(run.config["energy"]),
        reference_front=series(reference, "") if reference else None,
        fronts=tuple(
            series(f["members"], f"generation {f['index']}, hypervolume {f['hypervolume']:.4g}") for f in shown
        ),
        best=(float(result[ENERGIES[run.config["energy"]].field]), max(float(result["error"]), 1e-30))
        if result
        else None,
        reference_energy=float(ref["energy"]) if ref else None,
        reached_m=REACHED_M,
    )


def run_figures(run: RunLog, arm: AnyArm | None = None) -> dict[str, object]:
    """Every figure of a run, by file name: ``joints.png``, ``arm.png``, ``convergence.png`` and, for a run
    with fronts, ``front.png``. ``arm``: the arm of the log's attached model (read from it if not given)."""
    from ikbench.runlog import TOPIC_FRONT

    if arm is None:
        from ikbench.inputs import attached_arm

        arm = attached_arm(run)
    figures: dict[str, object] = {
        "joints.png": joints_figure(run, arm),
        "arm.png": arm_figure(run, arm),
        "convergence.png": convergence_figure(run),
    }
    if run.contents.messages.get(TOPIC_FRONT) or (run.result or {}).get("front"):
        figures["front.png"] = front_figure(run)
    return figures
