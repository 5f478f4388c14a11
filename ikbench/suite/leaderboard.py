"""What a suite experiment shows (``ikbench suite report``): the COCO-style runtime ECDF, the fixed-budget
table with rank-sum tests and the map of the workspace, from the runs' trace records, with precision
f / E* - 1 against the shipped optima.

- ECDF: for each algorithm, the fraction of (instance, precision target, seed) triples whose target
  the best-so-far has reached, against evaluations (log scale); the targets log-spaced, five a decade,
  fitted to the data (:func:`fitted_targets`: from the decade above the worst final precision down to
  the best reached, within 10^4 .. 10^-8), so that every algorithm's curve shows; over all instances
  and per group of instances (the four named targets, the spiral's).
- Fixed budget: the median precision at 1,000, 5,000 and 15,300 evaluations and at the run's own
  budget (inf: the median run has not reached the target by then), the share of runs within 1% of E*
  at the end, and at each budget a two-sided Mann-Whitney U test of each algorithm against the best
  there, Holm-corrected over the comparisons at that budget (:func:`rank_tests`).
- Map: each instance's target seen from above and from the side, coloured by the best of the peers
  run (each panel names the algorithms it shows) and, when it ran, the report GA's median E / E*.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ikbench.files import write_atomic
from ikbench.model import planar_joints
from ikbench.suite.instances import CHAIN_SUITE, SUITE, InstanceSpec, optimum, spec

FIXED_BUDGETS = (1_000, 5_000, 15_300)
WITHIN = 0.01  # "within 1% of E*"
TARGET_RANGE = (1e4, 1e-8)  # the fitted precision targets stay within these
TARGETS_A_DECADE = 5
ALPHA = 0.05  # the rank-sum tests' level, after Holm's correction
GROUPS: dict[str, Callable[[InstanceSpec], bool]] = {
    "named targets": lambda s: s.suite == SUITE and not s.name.startswith("spiral"),
    "spiral targets": lambda s: s.suite == SUITE and s.name.startswith("spiral"),
    "planar chains": lambda s: s.suite == CHAIN_SUITE and planar_joints(s.model) is not None,
    "real arms": lambda s: s.suite == CHAIN_SUITE and planar_joints(s.model) is None,
}


def fitted_targets(records: Sequence[dict]) -> np.ndarray:
    """Precision targets, log-spaced, five a decade, from the decade above the worst final precision of
    a run that reached the target down to the decade of the best precision reached (within
    :data:`TARGET_RANGE`): every algorithm's runs meet some of them."""
    finals = np.array([precision_curve(r, [r["budget"]])[0] for r in records]) if records else np.array([])
    finite = finals[np.isfinite(finals)]
    if not len(finite):
        return np.logspace(0, -3, 3 * TARGETS_A_DECADE + 1)
    hi = min(math.ceil(math.log10(max(float(finite.max()), 1e-8))), round(math.log10(TARGET_RANGE[0])))
    positive = finite[finite > 0]
    best = float(positive.min()) if len(positive) else TARGET_RANGE[1]
    lo = max(math.floor(math.log10(best)), round(math.log10(TARGET_RANGE[1])))
    hi = max(hi, lo + 1)
    return np.logspace(hi, lo, (hi - lo) * TARGETS_A_DECADE + 1)


def precision_curve(record: dict, budgets: Sequence[int] | np.ndarray) -> np.ndarray:
    """The best-so-far precision of a run at each of ``budgets`` (inf before it reaches the target)."""
    known = optimum(record["instance"])
    out = np.full(len(budgets), math.inf)
    if not known:
        return out
    for e, v in record["trace"]:
        out[np.asarray(budgets) >= e] = v / known - 1.0
    return out


def ecdf(records: Sequence[dict], grid: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """The fraction of (run, target) pairs reached by each evaluation count in ``grid``."""
    if not records:
        return np.zeros(len(grid))
    curves = np.array([precision_curve(r, grid) for r in records])  # (R, G)
    reached = curves[:, None, :] <= targets[None, :, None]  # (R, T, G)
    return reached.mean(axis=(0, 1))


def _holm(p: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values of ``p`` (in its order)."""
    order = np.argsort(p)
    adjusted = np.empty(len(p))
    running = 0.0
    for rank, k in enumerate(order):
        running = max(running, min(1.0, (len(p) - rank) * p[k]))
        adjusted[k] = running
    return adjusted.tolist()


def rank_tests(records: Sequence[dict], budgets: Sequence[int]) -> dict[int, dict]:
    """At each budget: the best algorithm (least median precision, then least mean rank) and, for every
    other, the Holm-adjusted p-value of a two-sided Mann-Whitney U test of its runs' precision against the
    best's (a run not reaching the target yet ranks last; an algorithm is tested where both ran)."""
    from scipy.stats import mannwhitneyu

    groups = by_algorithm(records)
    out: dict[int, dict] = {}
    for b in budgets:
        values = {
            a: np.nan_to_num(np.array([precision_curve(r, [b])[0] for r in mine]), posinf=1e300)
            for a, mine in groups.items()
            if all(r["budget"] >= b for r in mine)
        }
        if len(values) < 2:
            continue
        best = min(values, key=lambda a: (float(np.median(values[a])), float(np.mean(values[a]))))
        others = [a for a in values if a != best]
        raw = []
        for a in others:
            same = np.array_equal(np.sort(values[a]), np.sort(values[best]))
            raw.append(1.0 if same else float(mannwhitneyu(values[a], values[best], alternative="two-sided").pvalue))
        out[b] = {"best": best, "p": dict(zip(others, _holm(raw), strict=True))}
    return out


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
        own = max(r["budget"] for r in mine)
        budgets = sorted({b for b in FIXED_BUDGETS if b <= own} | {own})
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


def _marked(row: dict, b: int, tests: dict[int, dict]) -> str:
    """A median's cell: bold for the best at that budget, ``≈`` where the test cannot tell it from the best."""
    cell = _cell(row["median"].get(b, math.inf)) if b in row["median"] else "-"
    test = tests.get(b)
    if test is None or b not in row["median"]:
        return cell
    if row["algorithm"] == test["best"]:
        return f"**{cell}**"
    return f"{cell} ≈" if test["p"].get(row["algorithm"], 0.0) >= ALPHA else cell


def table_markdown(rows: Sequence[dict], tests: dict[int, dict] | None = None) -> str:
    """The fixed-budget table as Markdown: bold the best median at each budget, ``≈`` the medians a
    Holm-corrected rank-sum test at level :data:`ALPHA` cannot tell from it."""
    tests = tests or {}
    budgets = sorted({b for r in rows for b in r["median"]})
    head = (
        "| algorithm | runs | "
        + " | ".join(f"median f/E*-1 at {b:,}" for b in budgets)
        + " | within 1% | most evaluations |"
    )
    lines = [head, "|" + "---|" * (len(budgets) + 4)]
    for r in rows:
        cells = " | ".join(_marked(r, b, tests) for b in budgets)
        lines.append(
            f"| {r['algorithm']} | {r['runs']} | {cells} | {100 * r['within_1pct']:.0f}% | {r['max_evaluations']:,} |"
        )
    if tests:
        lines.append("")
        lines.append(
            f"Bold: the best median at that budget; ≈: not different from it by a two-sided Mann-Whitney U test "
            f"at {ALPHA:g}, Holm-corrected over the comparisons at that budget."
        )
    return "\n".join(lines) + "\n"


def ecdf_panels(records: Sequence[dict]) -> list[tuple[str, list[dict]]]:
    """The ECDF's panels: every instance, then each group of instances that has runs."""
    panels = [(f"all {len({r['instance'] for r in records})} instances", list(records))]
    for label, member in GROUPS.items():
        mine = [r for r in records if member(spec(r["instance"]))]
        if mine and len(mine) < len(records):
            panels.append((f"{label} ({len({r['instance'] for r in mine})})", mine))
    return panels


def plot_ecdf(path: Path, records: Sequence[dict], targets: np.ndarray) -> Path:
    """The runtime ECDF figure: one panel over all instances and one a group of instances, one curve an
    algorithm (named in each panel's legend), evaluations on a log axis, the precision ``targets``
    (:func:`fitted_targets`)."""
    from matplotlib.figure import Figure

    from ikbench.plot import save_figure

    budget = max(r["budget"] for r in records)
    grid = np.unique(np.logspace(0, math.log10(budget), 200).astype(int))
    panels = ecdf_panels(records)
    fig = Figure(figsize=(7.5, 4.2 * len(panels)))
    names = sorted(by_algorithm(records))
    colours = {n: f"C{k % 10}" for k, n in enumerate(names)}
    for k, (label, mine) in enumerate(panels):
        ax = fig.add_subplot(len(panels), 1, k + 1)
        curves = {name: ecdf(runs, grid, targets) for name, runs in by_algorithm(mine).items()}
        for name in sorted(curves, key=lambda n: -curves[n][-1]):
            ax.step(grid, curves[name], where="post", label=name, color=colours[name])
        ax.set_xscale("log")
        ax.set_ylim(0, 1)
        ax.set_xlabel("evaluations")
        ax.set_ylabel("fraction of (instance, target, seed)")
        ax.set_title(
            f"runtime ECDF, {label}: {len(targets)} precision targets {targets[0]:g} .. {targets[-1]:g}", fontsize=9
        )
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def median_ratios(records: Sequence[dict]) -> dict[str, dict[str, float]]:
    """Per algorithm and instance: the median final E / E* of its runs (inf: the median run never reached)."""
    ratios: dict[str, dict[str, list[float]]] = {}
    for r in records:
        ratios.setdefault(r["algorithm"], {}).setdefault(r["instance"], []).append(
            1.0 + precision_curve(r, [r["budget"]])[0]
        )
    return {a: {i: float(np.median(v)) for i, v in d.items()} for a, d in ratios.items()}


def best_peers(records: Sequence[dict], peers: Sequence[str]) -> dict[str, tuple[str, float]]:
    """Per instance: the peer run with the least median final E / E*, and that ratio."""
    median = median_ratios(records)
    out = {}
    for i in sorted({r["instance"] for r in records}):
        ran = [(median[a][i], a) for a in peers if i in median.get(a, {})]
        if ran:
            ratio, name = min(ran)
            out[i] = (name, ratio)
    return out


def plot_map(path: Path, records: Sequence[dict], peers: Sequence[str], report: str = "ikbench-cga") -> Path:
    """The workspace map: each instance's target from above (x, y) and from the side (x, z), coloured by
    the best peer's median final E / E* (grey: its median run reaches no point; the panel names the peers,
    and the report lists the best at each instance) and, when ``report`` ran, by the report GA's."""
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    from ikbench.plot import save_figure

    instances = sorted({r["instance"] for r in records})
    ran = sorted({r["algorithm"] for r in records} & set(peers))
    panels: list[tuple[str, dict[str, float]]] = []
    if ran:
        shown = ", ".join(ran) if len(ran) <= 4 else f"{len(ran)} peers"
        panels.append((f"best per instance of {shown}", {i: v for i, (_, v) in best_peers(records, ran).items()}))
    if report in {r["algorithm"] for r in records}:
        panels.append((report, median_ratios(records)[report]))
    if not panels:  # neither peers nor the report GA: the best of whatever ran
        ours = sorted({r["algorithm"] for r in records})
        panels.append(
            (f"best per instance of {', '.join(ours)}", {i: v for i, (_, v) in best_peers(records, ours).items()})
        )
    fig = Figure(figsize=(9.5, 4 * len(panels)))
    norm = LogNorm(1.0, 10.0)
    pts = np.array([spec(i).target for i in instances])
    for row, (label, values) in enumerate(panels):
        v = np.array([values.get(i, math.inf) for i in instances])
        ok = np.isfinite(v)
        for col, (a, b, names) in enumerate(((0, 1, "from above (x, y m)"), (0, 2, "from the side (x, z m)"))):
            ax = fig.add_subplot(len(panels), 2, 2 * row + col + 1)
            ax.scatter(pts[~ok, a], pts[~ok, b], c="lightgrey", s=40, edgecolors="k", linewidths=0.4)
            sc = ax.scatter(
                pts[ok, a],
                pts[ok, b],
                c=np.clip(v[ok], 1.0, 10.0),
                norm=norm,
                cmap="viridis_r",
                s=55,
                edgecolors="black",
                linewidths=0.4,
            )
            ax.plot([0], [0], "r+", ms=10)
            ax.set_aspect("equal")
            grey = f"\ngrey: the median run reaches no point ({int((~ok).sum())} of {len(instances)})"
            ax.set_title(f"{label}, {names}{grey if (~ok).any() else ''}", fontsize=8)
            fig.colorbar(sc, ax=ax, label="median final E / E*")
    fig.tight_layout()
    return save_figure(fig, path, dpi=100)


def evaluations_to(record: dict, precision: float = WITHIN) -> int | None:
    """The evaluations a run took to reach ``precision`` (f / E* - 1, reaching the target), None: never."""
    known = optimum(record["instance"])
    for e, v in record["trace"]:
        if known and v / known - 1.0 <= precision:
            return int(e)
    return None


SCALING_PRECISIONS = (1.0, 0.1, WITHIN)  # f / E* - 1 of the scaling plot's panels: within 2x, 10% and 1% of E*


def scaling_rows(records: Sequence[dict], precision: float = WITHIN) -> list[dict]:
    """COCO's scaling data of the ``ikb-chain-1`` runs: per algorithm and arm, the dimension d (of every
    formulation there: joints x 9), the runs, those reaching ``precision`` and the expected running time (ERT:
    the evaluations of all runs, each counted to its success or its budget, over the successes; None: none)."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        s = spec(r["instance"])
        if s.suite == CHAIN_SUITE:
            groups.setdefault((r["algorithm"], s.model), []).append(r)
    rows = []
    for (name, model), runs in sorted(groups.items()):
        hits = [evaluations_to(r, precision) for r in runs]
        spent = sum(h if h is not None else min(r["evaluations"], r["budget"]) for h, r in zip(hits, runs, strict=True))
        successes = sum(h is not None for h in hits)
        rows.append(
            {
                "algorithm": name,
                "model": model,
                "dimension": spec(runs[0]["instance"]).dimension,
                "precision": precision,
                "runs": len(runs),
                "successes": successes,
                "ert": spent / successes if successes else None,
            }
        )
    return rows


def plot_scaling(path: Path, rows: Sequence[dict]) -> Path:
    """COCO's scaling plot: ERT against the dimension d, log-log, one panel a precision of ``rows`` (each
    :func:`scaling_rows`' at its own), one line an algorithm over the planar chains (the real arms as open
    squares); an algorithm with no success at some d has no point there."""
    from matplotlib.figure import Figure

    from ikbench.plot import save_figure

    precisions = sorted({r["precision"] for r in rows}, reverse=True)
    names = sorted({r["algorithm"] for r in rows})
    dimensions = [r["dimension"] for r in rows]
    fig = Figure(figsize=(7.5, 3.6 * len(precisions)))
    for row, precision in enumerate(precisions):
        ax = fig.add_subplot(len(precisions), 1, row + 1)
        at = [r for r in rows if r["precision"] == precision]
        for k, name in enumerate(names):
            mine = [r for r in at if r["algorithm"] == name and r["ert"] is not None]
            planar = sorted((r for r in mine if planar_joints(r["model"]) is not None), key=lambda r: r["dimension"])
            real = [r for r in mine if planar_joints(r["model"]) is None]
            colour = f"C{k % 10}"
            ax.plot([r["dimension"] for r in planar], [r["ert"] for r in planar], "o-", color=colour, label=name)
            ax.plot([r["dimension"] for r in real], [r["ert"] for r in real], "s", color=colour, mfc="none")
        ax.set_xscale("log")
        ax.set_xlim(0.8 * min(dimensions), 1.25 * max(dimensions))
        if any(r["ert"] is not None for r in at):
            ax.set_yscale("log")
        else:
            ax.text(
                0.5, 0.5, f"no run reached precision {precision:g}", ha="center", va="center", transform=ax.transAxes
            )
        ax.set_xlabel("dimension d (joints x 9)")
        ax.set_ylabel("ERT (evaluations)")
        ax.set_title(
            f"ikb-chain-1, ERT to f / E* - 1 <= {precision:g}: planar chains joined, Panda and UR5e as squares",
            fontsize=9,
        )
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


REPORT_FILES = (
    "fixed_budget.md",
    "fixed_budget.json",
    "ecdf.png",
    "workspace_map.png",
    "scaling.png",
    "scaling.json",
    "report.html",
)


def report(out: str | Path, peers: Sequence[str], against: str | None = None) -> dict:
    """The ECDF figure, the map, the fixed-budget table (Markdown and JSON) and ``report.html`` (all of
    them in one self-contained page) of the runs under ``out``, beside archive ``against``'s runs
    (:mod:`ikbench.suite.archive`) when given."""
    import json

    from ikbench.errors import InputError
    from ikbench.files import writable_file
    from ikbench.suite.experiment import new_bests, read_records
    from ikbench.suite.page import report_page

    out = Path(out)
    records = read_records(out)
    if not records:
        raise InputError(f"{out} holds no complete suite run (runs/*/*/trace.json); run ikbench suite run first")
    for name in REPORT_FILES:
        writable_file(out / name)  # all checked before any is written
    mine = records
    if against is not None:
        from ikbench.suite.archive import load_archive

        records = [*records, *load_archive(against)]
    rows = fixed_budget_rows(records)
    tests = rank_tests(records, sorted({b for r in rows for b in r["median"]}))
    table = table_markdown(rows, tests)
    write_atomic(out / "fixed_budget.md", table)
    write_atomic(out / "fixed_budget.json", json.dumps({"rows": rows, "tests": tests}, indent=1) + "\n")
    targets = fitted_targets(records)
    ecdf_png = plot_ecdf(out / "ecdf.png", records, targets)
    physical = [r for r in records if spec(r["instance"]).suite == SUITE]  # targets in the 4-DOF arm's frame
    map_png = plot_map(out / "workspace_map.png", physical, peers) if physical else None
    scaling = [row for precision in SCALING_PRECISIONS for row in scaling_rows(records, precision)]
    scaling_png = plot_scaling(out / "scaling.png", scaling) if scaling else None
    if scaling:
        write_atomic(out / "scaling.json", json.dumps({"rows": scaling}, indent=1) + "\n")
    best = best_peers(physical, peers)
    html = report_page(out, records, rows, tests, targets, best, [ecdf_png, map_png, scaling_png], ALPHA, against)
    write_atomic(out / "report.html", html)
    return {
        "runs": len(records),
        "algorithms": len(rows),
        "instances": len({r["instance"] for r in records}),
        "ecdf": str(ecdf_png),
        "map": None if map_png is None else str(map_png),
        "scaling": None if scaling_png is None else str(scaling_png),
        "scaling_rows": scaling,
        "table_md": str(out / "fixed_budget.md"),
        "html": str(out / "report.html"),
        "table": table,
        "rows": rows,
        "new_best_known": new_bests(mine),
        "against": against,
    }
