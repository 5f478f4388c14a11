"""What a suite experiment shows (``ikbench suite report``): the COCO-style runtime ECDF, the fixed-budget
table and the map of the workspace, from the runs' trace records, with precision f / E* - 1 against
the shipped optima.

- ECDF: for each algorithm, the fraction of (instance, precision target, seed) triples whose target
  the best-so-far has reached, against evaluations (log scale); targets 10^0 .. 10^-3 in precision,
  13 of them, log-spaced (COCO's way of aggregating over targets).
- Fixed budget: the median precision at 1,000, 5,000 and 15,300 evaluations (inf: no run reached the
  target by then), and the share of runs within 1% of E* at the end.
- Map: each instance's target seen from above and from the side, coloured by the best peer's and the
  report GA's median E / E*.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ikbench.files import write_atomic
from ikbench.suite.instances import optimum, spec

TARGETS = np.logspace(0, -3, 13)  # precision targets f / E* - 1
FIXED_BUDGETS = (1_000, 5_000, 15_300)
WITHIN = 0.01  # "within 1% of E*"


def precision_curve(record: dict, budgets: Sequence[int] | np.ndarray) -> np.ndarray:
    """The best-so-far precision of a run at each of ``budgets`` (inf before it reaches the target)."""
    known = optimum(record["instance"])
    out = np.full(len(budgets), math.inf)
    if not known:
        return out
    for e, v in record["trace"]:
        out[np.asarray(budgets) >= e] = v / known - 1.0
    return out


def ecdf(records: Sequence[dict], grid: np.ndarray) -> np.ndarray:
    """The fraction of (run, target) pairs reached by each evaluation count in ``grid``."""
    if not records:
        return np.zeros(len(grid))
    curves = np.array([precision_curve(r, grid) for r in records])  # (R, G)
    reached = curves[:, None, :] <= TARGETS[None, :, None]  # (R, T, G)
    return reached.mean(axis=(0, 1))


def by_algorithm(records: Sequence[dict]) -> dict[str, list[dict]]:
    """Records grouped by algorithm, in first-seen order."""
    out: dict[str, list[dict]] = {}
    for r in records:
        out.setdefault(r["algorithm"], []).append(r)
    return out


def fixed_budget_rows(records: Sequence[dict]) -> list[dict]:
    """Per algorithm: median precision at each fixed budget, the share within 1% at the end, runs, and
    the most evaluations a run spent; sorted by the median at the largest budget."""
    rows = []
    for name, mine in by_algorithm(records).items():
        budgets = [b for b in FIXED_BUDGETS if b <= max(r["budget"] for r in mine)] or [mine[0]["budget"]]
        curves = np.array([precision_curve(r, budgets) for r in mine])
        final = np.array([precision_curve(r, [r["budget"]])[0] for r in mine])
        rows.append(
            {
                "algorithm": name,
                "runs": len(mine),
                "median": {b: float(np.median(curves[:, k])) for k, b in enumerate(budgets)},
                "within_1pct": float(np.mean(final <= WITHIN)),
                "max_evaluations": max(r["evaluations"] for r in mine),
                "budget": mine[0]["budget"],
            }
        )
    last = FIXED_BUDGETS[-1]
    return sorted(rows, key=lambda r: r["median"].get(last, next(iter(r["median"].values()))))


def _cell(value: float) -> str:
    return "not reached" if not math.isfinite(value) else f"{value:.3g}"


def table_markdown(rows: Sequence[dict]) -> str:
    """The fixed-budget table as Markdown."""
    budgets = sorted({b for r in rows for b in r["median"]})
    head = (
        "| algorithm | runs | "
        + " | ".join(f"median f/E*-1 at {b:,}" for b in budgets)
        + " | within 1% | most evaluations |"
    )
    lines = [head, "|" + "---|" * (len(budgets) + 4)]
    for r in rows:
        cells = " | ".join(_cell(r["median"].get(b, math.inf)) for b in budgets)
        lines.append(
            f"| {r['algorithm']} | {r['runs']} | {cells} | {100 * r['within_1pct']:.0f}% | {r['max_evaluations']:,} |"
        )
    return "\n".join(lines) + "\n"


def plot_ecdf(path: Path, records: Sequence[dict]) -> Path:
    """The runtime ECDF figure (one curve per algorithm, evaluations on a log axis)."""
    from matplotlib.figure import Figure

    from ikbench.plot import save_figure

    budget = max(r["budget"] for r in records)
    grid = np.unique(np.logspace(0, math.log10(budget), 200).astype(int))
    fig = Figure(figsize=(7.5, 4.8))
    ax = fig.add_subplot()
    groups = by_algorithm(records)
    order = sorted(groups, key=lambda n: -ecdf(groups[n], grid)[-1])
    for name in order:
        ax.step(grid, ecdf(groups[name], grid), where="post", label=name)
    ax.set_xscale("log")
    ax.set_ylim(0, 1)
    ax.set_xlabel("evaluations")
    ax.set_ylabel("fraction of (instance, target, seed) reached")
    ax.set_title(f"runtime ECDF, precision targets 1 .. 1e-3 ({len({r['instance'] for r in records})} instances)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def final_results(records: Sequence[dict]) -> dict[str, list[tuple[float, float]]]:
    """Per instance, each run's final (torque RMS / E*, distance to the target in mm), from its log's
    result: what a run ends with, whether it reaches the target or not."""
    from ikbench.runlog import read_run

    out: dict[str, list[tuple[float, float]]] = {}
    for r in records:
        known = optimum(r["instance"])
        if not r.get("log") or not known:
            continue
        result = read_run(r["log"]).result or {}
        if "torque_rms" in result:
            out.setdefault(r["instance"], []).append((result["torque_rms"] / known, result["distance_mm"]))
    return out


def plot_map(path: Path, records: Sequence[dict], peers: Sequence[str], report: str = "ikbench-cga") -> Path:
    """The workspace map: each instance's target from above (x, y) and from the side (x, z), coloured by
    the best peer's median E / E* (grey: no run reached the target) and by the report GA's median final
    E / E* (circled in red where its median run ends more than 1 mm from the target)."""
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    from ikbench.plot import save_figure

    ratios: dict[str, dict[str, list[float]]] = {}
    for r in records:
        p = precision_curve(r, [r["budget"]])[0]
        ratios.setdefault(r["algorithm"], {}).setdefault(r["instance"], []).append(1.0 + p)
    median = {a: {i: float(np.median(v)) for i, v in d.items()} for a, d in ratios.items()}
    instances = sorted({r["instance"] for r in records})
    best_peer = {
        i: min((median[a].get(i, math.inf) for a in peers if a in median), default=math.inf) for i in instances
    }
    finals = final_results([r for r in records if r["algorithm"] == report])
    report_ratio = {i: float(np.median([f[0] for f in v])) for i, v in finals.items()}
    report_miss = {i: float(np.median([f[1] for f in v])) for i, v in finals.items()}
    panels = [("best peer", best_peer, {}), (f"{report} (final)", report_ratio, report_miss)]
    fig = Figure(figsize=(9.5, 8))
    norm = LogNorm(1.0, 10.0)
    pts = np.array([spec(i).target for i in instances])
    for row, (label, values, miss) in enumerate(panels):
        v = np.array([values.get(i, math.inf) for i in instances])
        missed = np.array([miss.get(i, 0.0) > 1.0 for i in instances])
        ok = np.isfinite(v)
        for col, (a, b, names) in enumerate(((0, 1, "from above (x, y m)"), (0, 2, "from the side (x, z m)"))):
            ax = fig.add_subplot(2, 2, 2 * row + col + 1)
            ax.scatter(pts[~ok, a], pts[~ok, b], c="lightgrey", s=40, edgecolors="k", linewidths=0.4)
            edge = np.where(missed[ok], "red", "black")
            sc = ax.scatter(
                pts[ok, a],
                pts[ok, b],
                c=np.clip(v[ok], 1.0, 10.0),
                norm=norm,
                cmap="viridis_r",
                s=55,
                edgecolors=edge.tolist(),
                linewidths=np.where(missed[ok], 1.6, 0.4).tolist(),
            )
            ax.plot([0], [0], "r+", ms=10)
            ax.set_aspect("equal")
            extra = f"\nred ring: ends > 1 mm off ({int(missed.sum())} of {len(instances)})" if miss else ""
            ax.set_title(f"{label}, {names}{extra}", fontsize=8)
            fig.colorbar(sc, ax=ax, label="median E / E*")
    fig.tight_layout()
    return save_figure(fig, path, dpi=100)


def report(out: str | Path, peers: Sequence[str]) -> dict:
    """The ECDF figure, the map, the fixed-budget table (Markdown and JSON) of the runs under ``out``."""
    import json

    from ikbench.suite.experiment import new_bests, read_records

    out = Path(out)
    records = read_records(out)
    if not records:
        from ikbench.errors import InputError

        raise InputError(f"{out} holds no complete suite run (runs/*/*/trace.json); run ikbench suite run first")
    from ikbench.files import writable_file

    for name in ("fixed_budget.md", "fixed_budget.json", "ecdf.png", "workspace_map.png"):
        writable_file(
            out / name
        )  # before any is written: a link, a FIFO or a device there is refused, never written through
    rows = fixed_budget_rows(records)
    table = table_markdown(rows)
    write_atomic(out / "fixed_budget.md", table)
    write_atomic(out / "fixed_budget.json", json.dumps(rows, indent=1) + "\n")
    return {
        "runs": len(records),
        "algorithms": len(rows),
        "instances": len({r["instance"] for r in records}),
        "ecdf": str(plot_ecdf(out / "ecdf.png", records)),
        "map": str(plot_map(out / "workspace_map.png", records, peers)),
        "table_md": str(out / "fixed_budget.md"),
        "table": table,
        "rows": rows,
        "new_best_known": new_bests(records),
    }
