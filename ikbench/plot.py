"""Figures of a run, drawn from its log alone (``ikbench plot RUN.mcap``).

- ``joints.png``: joint angles (deg) over time, dense q(t) and the samples, with limits.
- ``arm.png``: the arm at the start and at the end with the target, side and top views
  (like the report's figures 4.2-4.4).
- ``convergence.png``: best and mean fitness per generation; best error and energy.
- ``starts.png`` (optimize), ``front.png`` (NSGA-II, ``--front``); a sweep's ``error_vs_energy.png``.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ikbench.arm import Arm
from ikbench.errors import InputError
from ikbench.files import prepare_out_dir, write_atomic
from ikbench.problem import ENERGIES, REACHED_M, distance_mm
from ikbench.runlog import TOPIC_FRONT, TOPIC_START, RunLog, sampled
from ikbench.trajectory import trajectory_from_dict

JOINT_COLORS = ("tab:blue", "tab:green", "tab:red", "tab:purple")
DPI = 110


def _figure(
    rows: int, cols: int, size: tuple[float, float], margins: dict[str, float], **kw: Any
) -> tuple[Figure, Any]:
    """A figure of ``rows`` x ``cols`` panels with fixed ``margins`` (fractions of the figure, as
    ``subplots_adjust`` takes them): no pyplot state, and no layout engine, which cost more than the
    drawing (a third of a second a figure)."""
    fig = Figure(figsize=size)
    axes = fig.subplots(rows, cols, **kw)
    fig.subplots_adjust(**margins)
    for ax in np.atleast_1d(axes).flat:  # fewer, rounder ticks: each tick is several artists to draw
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_locator(MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10]))
    return fig, axes


def _title(ax: Axes, text: str) -> None:
    """``text`` as the panel's title, at a fixed height: matplotlib otherwise measures every tick label to
    place it, at each draw (half the drawing time of a figure)."""
    ax.set_title(text, y=1.0)


def _save(fig: Figure, path: Path) -> Path:
    """The figure as a PNG at ``path``, whole or not at all."""
    image = io.BytesIO()
    fig.savefig(image, dpi=DPI, format="png")
    return write_atomic(path, image.getvalue())


def _joint_panels() -> tuple[Figure, np.ndarray]:
    """A 2 x 2 figure, one panel per joint, sharing the time axis."""
    margins = {"left": 0.08, "right": 0.98, "bottom": 0.09, "top": 0.88, "hspace": 0.28, "wspace": 0.22}
    return _figure(2, 2, (10, 6), margins, sharex=True)


def _finish_joint_panels(fig: Figure, axes: np.ndarray, title: str, path: Path) -> Path:
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def plot_joints(run: RunLog, arm: Arm, path: Path) -> Path:
    """Joint angles in degrees over time, with the joint limits."""
    msg = run.latest_trajectory()
    traj = trajectory_from_dict(msg["representation"])
    t = np.linspace(0.0, traj.duration, 400)
    q = np.degrees(traj.evaluate(t)[0])
    ts, qs, _, _ = sampled(msg, int(run.config["samples"]))
    qs = np.degrees(qs)
    fig, axes = _joint_panels()
    for j, ax in enumerate(axes.flat):
        ax.plot(t, q[:, j], color=JOINT_COLORS[j], label="q(t)")
        ax.plot(ts, qs[:, j], "o", ms=3, color=JOINT_COLORS[j], label="samples")
        for limit in (arm.lower[j], arm.upper[j]):
            ax.axhline(np.degrees(limit), color="0.5", ls="--", lw=0.8)
        _title(ax, f"θ{j + 1}")
        ax.set_ylabel("deg")
    title = f"Joint trajectories ({run.config['algorithm']}, seed {run.config['seed']})"
    return _finish_joint_panels(fig, axes, title, path)


def _in_plane(points: np.ndarray, theta1: float | np.ndarray) -> np.ndarray:
    """Signed horizontal distance of ``points`` ``(..., 3)`` along the direction theta1."""
    return points[..., 0] * np.cos(theta1) + points[..., 1] * np.sin(theta1)


def plot_arm(run: RunLog, arm: Arm, path: Path) -> Path:
    """Side view (horizontal reach r vs z) and top view (x vs y) at start and end, with the target."""
    msg = run.latest_trajectory()
    q = sampled(msg, int(run.config["samples"]))[1]
    target = np.asarray(run.config["target"], dtype=float)
    effector_path = arm.effector(q)
    margins = {"left": 0.07, "right": 0.98, "bottom": 0.11, "top": 0.87, "wspace": 0.22}
    fig, (side, top) = _figure(1, 2, (11, 5), margins)
    for label, qk, style in (("start", q[0], "--"), ("end", q[-1], "-")):
        pts = arm.joint_positions(qk)
        side.plot(_in_plane(pts, qk[0]), pts[:, 2], style, marker="o", label=f"arm at {label}")
        top.plot(pts[:, 0], pts[:, 1], style, marker="o", label=f"arm at {label}")
    side.plot(_in_plane(effector_path, q[:, 0]), effector_path[:, 2], ":", color="0.4", label="effector path")
    top.plot(effector_path[:, 0], effector_path[:, 1], ":", color="0.4", label="effector path")
    side.plot(_in_plane(target, q[-1, 0]), target[2], "s", color="tab:purple", ms=10, label="target")
    top.plot(target[0], target[1], "s", color="tab:purple", ms=10, label="target")
    side.set_xlabel("r: horizontal distance along the arm's plane [m]")
    side.set_ylabel("z [m]")
    _title(side, "side view (in the arm's plane)")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    _title(top, "top view")
    for ax in (side, top):
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    distance = distance_mm(msg["error"])
    fig.suptitle(f"Arm at start and end — final distance to target {distance:.1f} mm")
    return _save(fig, path)


def _reference_line(ax: Axes, run: RunLog) -> None:
    """E* (and the baseline) as horizontal lines, when the result carries a reference block."""
    ref = (run.result or {}).get("reference")
    if ref:
        ax.axhline(ref["energy"], color="k", ls="--", lw=1, label=f"E* = {ref['energy']:.4g} (reference optimum)")
        ax.axhline(ref["baseline"]["energy"], color="0.5", ls=":", lw=1, label="trivial baseline")


def plot_starts(run: RunLog, path: Path) -> Path:
    """The reference optimiser's starts: each start's local optimum and the best so far."""
    starts = run.contents.messages.get(TOPIC_START, [])
    if not starts:
        raise InputError(f"{run.path} has no {TOPIC_START} messages to plot")
    fig, ax = _figure(1, 1, (8, 4.5), {"left": 0.1, "right": 0.97, "bottom": 0.12, "top": 0.9})
    i = np.array([s["index"] for s in starts])
    energy = np.array([s["energy"] for s in starts])
    feasible = np.array([s["feasible"] for s in starts])
    ax.plot(i[feasible], energy[feasible], "o", label="local optimum of the start")
    if (~feasible).any():
        ax.plot(i[~feasible], energy[~feasible], "x", color="tab:red", label="start that missed the target")
    best = [s.get("best_energy", np.nan) for s in starts]  # absent until a full-resolution one is feasible
    ax.step(i, best, where="post", color="k", label="best so far")
    baseline = (run.result or {}).get("baseline")
    if baseline:
        ax.axhline(baseline["energy"], color="0.5", ls=":", lw=1, label="trivial baseline")
    ax.set_xlabel("start")
    ax.set_ylabel(f"energy ({run.config['energy']})")
    _title(ax, f"Reference optimiser: {len(starts)} starts")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_convergence(run: RunLog, path: Path) -> Path:
    """Best and mean fitness per generation, and the best individual's error and energy (log scales).

    A reference-optimiser log (no generations) gets its starts instead (:func:`plot_starts`).
    """
    gens = run.generations
    if not gens and run.config.get("algorithm") == "optimize":
        return plot_starts(run, path)
    if not gens:
        raise InputError(f"{run.path} has no /ikbench/generation messages to plot")
    g = np.array([r["index"] for r in gens])
    margins = {"left": 0.07, "right": 0.98, "bottom": 0.12, "top": 0.9, "wspace": 0.2}
    fig, (fit, parts) = _figure(1, 2, (11, 4.5), margins)
    best = np.array([r["best_fitness"] for r in gens])
    mean = np.array([r["mean_fitness"] for r in gens])
    fit.plot(g, best, label="best fitness")
    fit.plot(g, mean, label="mean fitness")
    if (best > 0).all() and (mean > 0).all():
        fit.set_yscale("log")
    fit.set_xlabel("generation")
    _title(fit, f"fitness ({run.config['fitness']})")
    parts.semilogy(g, np.maximum([r["best_error"] for r in gens], 1e-300), label="best: error e [m²]")
    parts.semilogy(g, [r["best_simple_energy"] for r in gens], label="best: simple energy")
    parts.semilogy(g, [r["best_torque_rms"] for r in gens], label="best: torque RMS [N m]")
    _reference_line(parts, run)
    parts.set_xlabel("generation")
    _title(parts, "best individual")
    for ax in (fit, parts):
        ax.minorticks_off()  # a log axis's minor ticks are most of the figure's drawing time
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_front(run: RunLog, path: Path) -> Path:
    """NSGA-II's final front (error vs energy, log scales), with E* when the run was graded."""
    fronts = run.contents.messages.get(TOPIC_FRONT, [])
    reference = (run.result or {}).get("front")
    if not fronts and not reference:
        raise InputError(f"{run.path} has no {TOPIC_FRONT} messages or reference front to plot")
    fig, ax = _figure(1, 1, (8, 5.5), {"left": 0.11, "right": 0.97, "bottom": 0.1, "top": 0.92})
    if reference:
        ax.plot(
            [p["energy"] for p in reference],
            [max(p["error"], 1e-30) for p in reference],
            "s--",
            ms=4,
            color="k",
            label="reference front (epsilon-constraint, ikbench optimize --front)",
        )
    shown = ((fronts[0], "x", "initial front"), (fronts[-1], "o-", "final front")) if fronts else ()
    for front, style, label in shown:
        e = [max(m["error"], 1e-30) for m in front["members"]]
        f = [m["energy"] for m in front["members"]]
        note = f"generation {front['index']}, hypervolume {front['hypervolume']:.4g}"
        ax.plot(f, e, style, ms=4, label=f"{label} ({note})")
    if run.result:
        ax.plot(
            run.result[ENERGIES[run.config["energy"]].field],
            max(run.result["error"], 1e-30),
            "*",
            ms=14,
            color="tab:red",
            label="the run's best (within 1 mm)",
        )
        ref = run.result.get("reference")
        if ref:
            ax.axvline(ref["energy"], color="k", ls="--", lw=1, label=f"E* = {ref['energy']:.4g} (exact reach)")
    ax.axhline(REACHED_M**2, color="0.5", ls=":", lw=1, label=f"{REACHED_M * 1000:g} mm from the target")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.minorticks_off()
    ax.set_xlabel(f"energy ({run.config['energy']})")
    ax.set_ylabel("error e [m²]")
    _title(ax, "The error-energy front")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_run(log: str | Path | RunLog, out_dir: str | Path | None = None, split: bool = False) -> list[Path]:
    """Draw ``joints.png``, ``arm.png`` and ``convergence.png`` from a run log into ``out_dir`` (default:
    beside the log); returns their paths. A path is read as a log from anywhere (checked,
    :func:`ikbench.inputs.checked_run`); a log already read is trusted. With ``split`` a forked
    process draws the first two while this one draws the rest (a figure is one core's work)."""
    if isinstance(log, RunLog):
        run = log
        try:
            arm = Arm.from_xml(run.model_xml)
        except ValueError as exc:
            raise InputError(f"{run.path}: the attached model cannot be used ({exc})") from None
    else:
        from ikbench.inputs import checked_run

        run, _, arm = checked_run(log)
    out = prepare_out_dir(out_dir if out_dir is not None else run.path.parent)

    def first() -> list[Path]:
        return [plot_joints(run, arm, out / "joints.png"), plot_arm(run, arm, out / "arm.png")]

    def rest() -> list[Path]:
        paths = [plot_convergence(run, out / "convergence.png")]
        if run.contents.messages.get(TOPIC_FRONT) or (run.result or {}).get("front"):
            paths.append(plot_front(run, out / "front.png"))
        return paths

    if split:
        from ikbench.standby import forked

        drawing = forked(first)
        try:
            mine = rest()
        finally:  # the other figures are complete (or their error raised) before this returns
            theirs = drawing()
        return [*theirs, *mine]
    return [*first(), *rest()]


def plot_written(log_path: str | Path) -> list[Path]:
    """:func:`plot_run` of a log this run has just written and closed (read, not checked again), on two
    processes."""
    from ikbench.runlog import read_run

    return plot_run(read_run(log_path), split=True)


def warm_up() -> None:
    """Load what a process's first figure loads (fonts, the renderer, a log axis's labels) by drawing a
    small one: a standby does this while the run it will draw for is still searching."""
    fig, ax = _figure(1, 1, (2, 2), {})
    ax.semilogy([0.0, 1.0], [1.0, 10.0], "o-", label="x")
    ax.set_xlabel("t [s]")
    _title(ax, "θ1 [m²]")
    ax.legend(fontsize=8)
    fig.suptitle("—")
    fig.savefig(io.BytesIO(), dpi=DPI, format="png")


def plot_torques(
    path: Path,
    ts: np.ndarray,
    tau_analytic: np.ndarray,
    tau_mujoco: np.ndarray,
    t_dense: np.ndarray,
    tau_dense: np.ndarray,
) -> Path:
    """Analytic (ours, at the samples) vs MuJoCo (dense curve and samples) torques per joint."""
    fig, axes = _joint_panels()
    for j, ax in enumerate(axes.flat):
        ax.plot(t_dense, tau_dense[:, j], color=JOINT_COLORS[j], lw=1, label="MuJoCo, dense")
        ax.plot(ts, tau_mujoco[:, j], "o", ms=6, mfc="none", color="k", label="MuJoCo, samples")
        ax.plot(ts, tau_analytic[:, j], "x", ms=5, color=JOINT_COLORS[j], label="analytic (17), samples")
        _title(ax, f"joint {j + 1}")
        ax.set_ylabel("τ [N m]")
    return _finish_joint_panels(fig, axes, "Joint torques: Lagrangian model vs MuJoCo inverse dynamics", path)


def plot_tracking(
    path: Path, t: np.ndarray, q_plan: np.ndarray, q_sim: np.ndarray, lower_deg: np.ndarray, upper_deg: np.ndarray
) -> Path:
    """Planned vs simulated joint angles (deg) over time."""
    fig, axes = _joint_panels()
    for j, ax in enumerate(axes.flat):
        ax.plot(t, np.degrees(q_plan[:, j]), color=JOINT_COLORS[j], label="planned")
        ax.plot(t, np.degrees(q_sim[:, j]), "--", color="k", lw=1, label="simulated (MuJoCo)")
        for limit in (lower_deg[j], upper_deg[j]):
            ax.axhline(limit, color="0.5", ls=":", lw=0.8)
        _title(ax, f"θ{j + 1}")
        ax.set_ylabel("deg")
    return _finish_joint_panels(fig, axes, "Tracking: planned vs forward-simulated motion", path)


def plot_cells(path: Path, name: str, axes: list[str], cells: list[dict]) -> Path:
    """A sweep's figure: mean error vs mean energy per cell (log-log), with std bars; E* and the baseline
    as lines. ``name`` is the sweep's, ``axes`` its axis names (each cell's label).

    The energy axis is the one the cells optimised (the simple energy when they differ).
    """
    kinds = {c.get("energy_kind", "simple") for c in cells}
    kind = ENERGIES[kinds.pop() if len(kinds) == 1 else "simple"]
    field = kind.field
    fig, ax = _figure(1, 1, (11, 6), {"left": 0.08, "right": 0.7, "bottom": 0.09, "top": 0.93})
    drawn: set[float] = set()
    for c in cells:
        if c.get("energy_kind") == kind.name and c["reference_energy"] not in drawn:
            first = not drawn
            drawn.add(c["reference_energy"])
            ax.axvline(
                c["reference_energy"], color="k", ls="--", lw=1, label="E* (reference optimum)" if first else None
            )
            ax.axvline(c["baseline_energy"], color="0.5", ls=":", lw=1, label="trivial baseline" if first else None)
    for c in (c for c in cells if c["runs"]):  # a cell with no completed run has nothing to draw
        label = ", ".join(f"{k}={v}" for k, v in c.items() if k in axes)
        ax.errorbar(
            c[f"{field}_mean"],
            c["error_mean"],
            xerr=c[f"{field}_std"],
            yerr=c["error_std"],
            fmt="o",
            capsize=2,
            label=label,
        )
    if any(c["runs"] for c in cells):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.minorticks_off()  # a log axis's minor ticks are most of the drawing time
    else:
        ax.text(0.5, 0.5, "no run completed", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel(f"{kind.label} (mean over seeds)")
    ax.set_ylabel("error e [m²] (mean over seeds)")
    _title(ax, f"Sweep {name}: error vs energy per cell")
    ax.grid(alpha=0.3)
    if len(cells) <= 20:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))  # beside the data, never over it
    return _save(fig, path)
