"""Figures of a run, drawn from its log alone (``ikbench plot RUN.mcap``): what they show is read from the
log by :mod:`ikbench.figures`, and drawn here with matplotlib (alone: a process that only draws
imports nothing else heavy).

- ``joints.png``: joint angles (deg) over time, dense q(t) and the samples, with limits.
- ``arm.png``: the arm at the start and at the end with the target, side and top views
  (like the report's figures 4.2-4.4).
- ``convergence.png``: best and mean fitness per generation; best error and energy.
- for ``optimize``, ``convergence.png`` shows its starts; ``front.png`` (NSGA-II, ``--front``); a sweep's
  ``error_vs_energy.png``; a validation's ``torques.png`` and ``tracking.png``.

Each is rendered by Agg and written by :func:`png`; pixels are those ``savefig`` gives.
"""

from __future__ import annotations

import functools
import struct
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator

from ikbench.figures import (
    ArmFigure,
    ConvergenceFigure,
    FrontFigure,
    JointsFigure,
    StartsFigure,
    SweepFigure,
    TorquesFigure,
    TrackingFigure,
    run_figures,
)
from ikbench.files import prepare_out_dir, write_atomic

if TYPE_CHECKING:
    from ikbench.runlog import RunLog

JOINT_COLORS = ("tab:blue", "tab:green", "tab:red", "tab:purple")
DPI = 110


class _InView:
    """A locator's ticks within the view only: matplotlib makes a tick (five artists) for every location its
    locator gives, and most locators give one beyond each end, never drawn."""

    axis: Any

    def __call__(self) -> Any:
        locs = np.asarray(super().__call__())  # type: ignore[misc]
        lo, hi = sorted(self.axis.get_view_interval())
        # looser than matplotlib's own test of a tick in view (1e-10 of the view, on linear or log axes): a
        # tick it draws is never dropped, and one too many is only not drawn
        slack = 1e-6 * max(abs(lo), abs(hi))
        return locs[(locs >= lo - slack) & (locs <= hi + slack)]


class _Linear(_InView, MaxNLocator):
    pass


class _Log(_InView, LogLocator):
    pass


def _figure(
    rows: int, cols: int, size: tuple[float, float], margins: dict[str, float], **kw: Any
) -> tuple[Figure, Any]:
    """A figure of ``rows`` x ``cols`` panels with fixed ``margins`` (fractions of the figure, as
    ``subplots_adjust`` takes them): no pyplot state, and no layout engine, which cost more than the
    drawing (a third of a second a figure)."""
    fig = Figure(figsize=size, dpi=DPI)
    axes = fig.subplots(rows, cols, **kw)
    fig.subplots_adjust(**margins)
    for ax in np.atleast_1d(axes).flat:  # fewer, rounder ticks: each tick is several artists to draw
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_locator(_Linear(nbins=6, steps=[1, 2, 2.5, 5, 10]))
    return fig, axes


def _title(ax: Axes, text: str) -> None:
    """``text`` as the panel's title, at a fixed height: matplotlib otherwise measures every tick label to
    place it, at each draw (half the drawing time of a figure)."""
    ax.set_title(text, y=1.0)


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def power_of_ten(value: float, _position: object = None) -> str:
    """A log axis's tick label, 10ⁿ in plain text (matplotlib's own is typeset as math, which costs a
    tenth of a second a figure); a tick off the powers of ten keeps its value."""
    if not np.isfinite(value) or value <= 0:
        return ""
    exponent = float(np.log10(value))
    if abs(exponent - round(exponent)) > 1e-9:
        return f"{value:g}"
    return "10" + str(round(exponent)).translate(_SUPERSCRIPT)


def _log_scale(ax: Axes, x: bool = False, y: bool = True) -> None:
    """Log scales on the axes asked for, with major ticks only, labelled by :func:`power_of_ten` (a log
    axis's minor ticks are most of a figure's drawing time)."""
    for on, axis, scale in ((x, ax.xaxis, ax.set_xscale), (y, ax.yaxis, ax.set_yscale)):
        if on:
            scale("log")
            axis.set_major_locator(_Log())
            axis.set_major_formatter(FuncFormatter(power_of_ten))
    ax.minorticks_off()


def save_figure(fig: Figure, path: Path, dpi: float | None = None) -> Path:
    """The figure as a PNG at ``path``, whole or not at all, rendered at ``dpi`` (None: the figure's own),
    as ``savefig`` renders it."""
    own = fig.dpi
    if dpi is not None:
        fig.set_dpi(dpi)
    try:
        canvas = FigureCanvasAgg(fig)
        # Text unhinted: FreeType's autohinter (matplotlib's default) is a fifth of a figure's drawing time,
        # and unhinted glyphs read as well at these sizes. Set for the drawing only, not for the process.
        with matplotlib.rc_context({"text.hinting": "no_hinting"}):
            canvas.draw()
        return write_atomic(path, png(np.asarray(canvas.buffer_rgba())))
    finally:
        fig.set_dpi(own)


_SOFTWARE = f"Software\0matplotlib {matplotlib.__version__} (ikbench)".encode("latin-1")


def png(rgba: np.ndarray) -> bytes:
    """An image ``(H, W, 4)`` uint8 as PNG bytes (8-bit RGBA).

    Each row is stored as its difference from the row above (PNG's "Up" filter: a figure's rows are mostly
    like their neighbours) and compressed at zlib's fastest level. Pillow, which savefig uses, tries
    five filters on every row: three times the time, for files of about the same size."""
    height, width, channels = rgba.shape
    if channels != 4 or rgba.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 4) uint8 image, got {rgba.shape} {rgba.dtype}")
    rows = np.ascontiguousarray(rgba).reshape(height, 4 * width)
    filtered = np.empty((height, 4 * width + 1), np.uint8)
    filtered[:, 0] = 2  # Up; the first row is stored as it is (filter 0)
    filtered[0, 0], filtered[0, 1:] = 0, rows[0]
    np.subtract(rows[1:], rows[:-1], out=filtered[1:, 1:])  # modulo 256, as PNG's filters are

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)  # 8 bits, RGBA, deflate, filtered, whole
    return b"".join(
        (
            b"\x89PNG\r\n\x1a\n",
            chunk(b"IHDR", header),
            chunk(b"tEXt", _SOFTWARE),
            chunk(b"IDAT", zlib.compress(filtered.tobytes(), 1)),
            chunk(b"IEND", b""),
        )
    )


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
    return save_figure(fig, path)


def draw_joints(fig_: JointsFigure, path: Path) -> Path:
    """Joint angles in degrees over time, with the joint limits."""
    fig, axes = _joint_panels()
    for j, ax in enumerate(axes.flat):
        ax.plot(fig_.t, fig_.q[:, j], color=JOINT_COLORS[j], label="q(t)")
        ax.plot(fig_.ts, fig_.qs[:, j], "o", ms=3, color=JOINT_COLORS[j], label="samples")
        for limit in (fig_.lower[j], fig_.upper[j]):
            ax.axhline(limit, color="0.5", ls="--", lw=0.8)
        _title(ax, f"θ{j + 1}")
        ax.set_ylabel("deg")
    return _finish_joint_panels(fig, axes, fig_.title, path)


def draw_arm(fig_: ArmFigure, path: Path) -> Path:
    """Side view (horizontal reach r vs z) and top view (x vs y) at start and end, with the target."""
    margins = {"left": 0.07, "right": 0.98, "bottom": 0.11, "top": 0.87, "wspace": 0.22}
    fig, axes = _figure(1, 2, (11, 5), margins)
    for k, ax in enumerate(axes):
        for label, views, style in (("start", fig_.start, "--"), ("end", fig_.end, "-")):
            ax.plot(views[k].x, views[k].y, style, marker="o", label=f"arm at {label}")
        ax.plot(fig_.path[k].x, fig_.path[k].y, ":", color="0.4", label="effector path")
        ax.plot(fig_.target[k].x, fig_.target[k].y, "s", color="tab:purple", ms=10, label="target")
    side, top = axes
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
    fig.suptitle(f"Arm at start and end — final distance to target {fig_.distance_mm:.1f} mm")
    return save_figure(fig, path)


def draw_starts(fig_: StartsFigure, path: Path) -> Path:
    """The reference optimiser's starts: each start's local optimum and the best so far."""
    fig, ax = _figure(1, 1, (8, 4.5), {"left": 0.1, "right": 0.97, "bottom": 0.12, "top": 0.9})
    i, feasible = fig_.index, fig_.feasible
    ax.plot(i[feasible], fig_.value[feasible], "o", label="local optimum of the start")
    if (~feasible).any():
        ax.plot(i[~feasible], fig_.value[~feasible], "x", color="tab:red", label="start that missed the target")
    ax.step(i, fig_.best, where="post", color="k", label="best so far")
    if fig_.baseline is not None:
        ax.axhline(fig_.baseline, color="0.5", ls=":", lw=1, label="trivial baseline")
    ax.set_xlabel("start")
    ax.set_ylabel(f"energy ({fig_.energy})")
    _title(ax, f"Reference optimiser: {len(i)} starts")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return save_figure(fig, path)


def draw_convergence(fig_: ConvergenceFigure, path: Path) -> Path:
    """Best and mean fitness per generation, and the best individual's error and energy (log scales)."""
    g = fig_.generation
    margins = {"left": 0.07, "right": 0.98, "bottom": 0.12, "top": 0.9, "wspace": 0.2}
    fig, (fit, parts) = _figure(1, 2, (11, 4.5), margins)
    fit.plot(g, fig_.best, label="best fitness")
    fit.plot(g, fig_.mean, label="mean fitness")
    _log_scale(fit, y=bool((fig_.best > 0).all() and (fig_.mean > 0).all()))
    fit.set_xlabel("generation")
    _title(fit, f"fitness ({fig_.fitness})")
    parts.plot(g, np.maximum(fig_.error, 1e-300), label="best: error e [m²]")
    parts.plot(g, fig_.simple_energy, label="best: simple energy")
    parts.plot(g, fig_.torque_rms, label="best: torque RMS [N m]")
    _log_scale(parts)
    if fig_.reference is not None:
        energy, baseline = fig_.reference
        parts.axhline(energy, color="k", ls="--", lw=1, label=f"E* = {energy:.4g} (reference optimum)")
        parts.axhline(baseline, color="0.5", ls=":", lw=1, label="trivial baseline")
    parts.set_xlabel("generation")
    _title(parts, "best individual")
    for ax in (fit, parts):
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    return save_figure(fig, path)


def draw_front(fig_: FrontFigure, path: Path) -> Path:
    """NSGA-II's final front (error vs energy, log scales), with E* when the run was graded."""
    fig, ax = _figure(1, 1, (8, 5.5), {"left": 0.11, "right": 0.97, "bottom": 0.1, "top": 0.92})
    if fig_.reference_front is not None:
        ref = fig_.reference_front
        label = "reference front (epsilon-constraint, ikbench optimize --front)"
        ax.plot(ref.energy, ref.error, "s--", ms=4, color="k", label=label)
    for front, style, label in zip(fig_.fronts, ("x", "o-"), ("initial front", "final front"), strict=False):
        ax.plot(front.energy, front.error, style, ms=4, label=f"{label} ({front.note})")
    if fig_.best is not None:
        ax.plot(*fig_.best, "*", ms=14, color="tab:red", label="the run's best (within 1 mm)")
    if fig_.reference_energy is not None:
        energy = fig_.reference_energy
        ax.axvline(energy, color="k", ls="--", lw=1, label=f"E* = {energy:.4g} (exact reach)")
    reached = f"{fig_.reached_m * 1000:g} mm from the target"
    ax.axhline(fig_.reached_m**2, color="0.5", ls=":", lw=1, label=reached)
    _log_scale(ax, x=True)
    ax.set_xlabel(f"energy ({fig_.energy})")
    ax.set_ylabel("error e [m²]")
    _title(ax, "The error-energy front")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return save_figure(fig, path)


def draw_torques(fig_: TorquesFigure, path: Path) -> Path:
    """Analytic (ours, at the samples) vs MuJoCo (dense curve and samples) torques per joint."""
    fig, axes = _joint_panels()
    for j, ax in enumerate(axes.flat):
        ax.plot(fig_.t_dense, fig_.mujoco_dense[:, j], color=JOINT_COLORS[j], lw=1, label="MuJoCo, dense")
        ax.plot(fig_.ts, fig_.mujoco[:, j], "o", ms=6, mfc="none", color="k", label="MuJoCo, samples")
        ax.plot(fig_.ts, fig_.analytic[:, j], "x", ms=5, color=JOINT_COLORS[j], label="analytic (17), samples")
        _title(ax, f"joint {j + 1}")
        ax.set_ylabel("τ [N m]")
    return _finish_joint_panels(fig, axes, "Joint torques: Lagrangian model vs MuJoCo inverse dynamics", path)


def draw_tracking(fig_: TrackingFigure, path: Path) -> Path:
    """Planned vs simulated joint angles (deg) over time."""
    fig, axes = _joint_panels()
    for j, ax in enumerate(axes.flat):
        ax.plot(fig_.t, fig_.planned[:, j], color=JOINT_COLORS[j], label="planned")
        ax.plot(fig_.t, fig_.simulated[:, j], "--", color="k", lw=1, label="simulated (MuJoCo)")
        for limit in (fig_.lower[j], fig_.upper[j]):
            ax.axhline(limit, color="0.5", ls=":", lw=0.8)
        _title(ax, f"θ{j + 1}")
        ax.set_ylabel("deg")
    return _finish_joint_panels(fig, axes, "Tracking: planned vs forward-simulated motion", path)


def draw_sweep(fig_: SweepFigure, path: Path) -> Path:
    """A sweep's cells: mean error vs mean energy (log-log) with std bars; E* and the baseline as lines.

    The bars of all cells are two line collections, not one ``errorbar`` per cell (seven artists each,
    and a legend entry as many): a third of the figure's time."""
    fig, ax = _figure(1, 1, (11, 6), {"left": 0.08, "right": 0.7, "bottom": 0.09, "top": 0.93})
    for k, (energy, baseline) in enumerate(fig_.references):
        ax.axvline(energy, color="k", ls="--", lw=1, label=None if k else "E* (reference optimum)")
        ax.axvline(baseline, color="0.5", ls=":", lw=1, label=None if k else "trivial baseline")
    if fig_.cells:
        colors = [f"C{k % 10}" for k in range(len(fig_.cells))] * 2
        x, xe, y, ye = (
            np.array([getattr(c, f) for c in fig_.cells]) for f in ("energy", "energy_std", "error", "error_std")
        )
        for c, color in zip(fig_.cells, colors, strict=False):
            ax.plot(c.energy, c.error, "o", color=color, zorder=3, label=c.label)
        bars = [*zip(np.c_[x - xe, y], np.c_[x + xe, y], strict=True)]  # x bars, then y bars
        bars += [*zip(np.c_[x, y - ye], np.c_[x, y + ye], strict=True)]
        ax.add_collection(LineCollection(bars, colors=colors, linewidths=1.5))
        ax.scatter(np.r_[x - xe, x + xe], np.r_[y, y], s=16, marker="|", c=colors, linewidths=1.5)  # the caps
        ax.scatter(np.r_[x, x], np.r_[y - ye, y + ye], s=16, marker="_", c=colors, linewidths=1.5)
        _log_scale(ax, x=True)
    else:
        ax.text(0.5, 0.5, "no run completed", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel(fig_.energy)
    ax.set_ylabel("error e [m²] (mean over seeds)")
    _title(ax, f"Sweep {fig_.name}: error vs energy per cell")
    ax.grid(alpha=0.3)
    if fig_.legend:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))  # beside the data, never over it
    return save_figure(fig, path)


DRAWERS: dict[type, Callable[[Any, Path], Path]] = {
    JointsFigure: draw_joints,
    ArmFigure: draw_arm,
    ConvergenceFigure: draw_convergence,
    StartsFigure: draw_starts,
    FrontFigure: draw_front,
    TorquesFigure: draw_torques,
    TrackingFigure: draw_tracking,
    SweepFigure: draw_sweep,
}


def draw(figure: object, path: Path) -> Path:
    """One figure of :mod:`ikbench.figures` as a PNG at ``path``."""
    return DRAWERS[type(figure)](figure, path)


def draw_figures(figures: dict[str, object], out_dir: str | Path, split: bool = False) -> list[Path]:
    """Draw ``figures`` (file name -> figure, :func:`ikbench.figures.run_figures`) into ``out_dir``; returns
    their paths, in order. With ``split`` each figure but the last is drawn by a forked process
    beside this one (a figure is one core's work), and all are complete before this returns."""
    out = prepare_out_dir(out_dir)
    items = [(figure, out / name) for name, figure in figures.items()]
    if not split or len(items) < 2:
        return [draw(figure, path) for figure, path in items]
    from ikbench.forking import forked

    waiting = [forked(functools.partial(draw, figure, path)) for figure, path in items[:-1]]
    try:
        last = draw(*items[-1])
    finally:  # the other figures are complete (or their error raised) before this returns
        theirs = [wait() for wait in waiting]
    return [*theirs, last]


def plot_run(log: str | Path | RunLog, out_dir: str | Path | None = None, split: bool = False) -> list[Path]:
    """Draw ``joints.png``, ``arm.png`` and ``convergence.png`` (and ``front.png`` for a run with fronts) from a
    run log into ``out_dir`` (default: beside the log); returns their paths. A path is read as a log
    from anywhere (checked, :func:`ikbench.inputs.checked_run`); a log already read is trusted. With
    ``split``, on several processes (:func:`draw_figures`)."""
    if isinstance(log, str | Path):
        from ikbench.inputs import checked_run

        run, _, arm = checked_run(log)
        figures = run_figures(run, arm)
    else:
        run, figures = log, run_figures(log)
    return draw_figures(figures, out_dir if out_dir is not None else run.path.parent, split)
