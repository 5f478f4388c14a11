"""``report.html``: a suite report as one self-contained page (the figures inlined as PNG data, the tables
as HTML, no script and nothing fetched from a network), written by :func:`ikbench.suite.leaderboard.report`
beside the PNGs and the Markdown table."""

from __future__ import annotations

import base64
import math
from collections.abc import Sequence
from html import escape
from pathlib import Path

import numpy as np

from ikbench.suite.instances import SUITE, spec

_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 60rem; margin: 2rem auto; padding: 0 1rem; color: #222; }
table { border-collapse: collapse; margin: 1rem 0; font-size: 0.9rem; }
th, td { border: 1px solid #ccc; padding: 0.25rem 0.6rem; text-align: right; }
th:first-child, td:first-child { text-align: left; }
td.best { font-weight: bold; background: #eef6ee; }
figure { margin: 1.5rem 0; } img { max-width: 100%; }
figcaption, .note { font-size: 0.85rem; color: #555; }
"""


def _number(value: float) -> str:
    return "not reached" if not math.isfinite(value) else f"{value:.3g}"


def _image(path: Path, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{escape(alt)}">'


def _fixed_budget_table(rows: Sequence[dict], tests: dict[int, dict], alpha: float) -> str:
    budgets = sorted({b for r in rows for b in r["median"]})
    head = "".join(f"<th>median f/E*&minus;1 at {b:,}</th>" for b in budgets)
    lines = [f"<table><tr><th>algorithm</th><th>runs</th>{head}<th>within 1%</th><th>most evaluations</th></tr>"]
    for r in rows:
        cells = []
        for b in budgets:
            if b not in r["median"]:
                cells.append("<td>-</td>")
                continue
            test = tests.get(b)
            value = _number(r["median"][b])
            if test is not None and test["best"] == r["algorithm"]:
                cells.append(f'<td class="best" title="the best at {b:,}">{value}</td>')
            elif test is not None and r["algorithm"] in test["p"]:
                p = test["p"][r["algorithm"]]
                mark = " &asymp;" if p >= alpha else ""
                cells.append(f'<td title="Holm-adjusted p = {p:.3g} against {escape(test["best"])}">{value}{mark}</td>')
            else:
                cells.append(f"<td>{value}</td>")
        lines.append(
            f"<tr><td>{escape(r['algorithm'])}</td><td>{r['runs']}</td>{''.join(cells)}"
            f"<td>{100 * r['within_1pct']:.0f}%</td><td>{r['max_evaluations']:,}</td></tr>"
        )
    lines.append("</table>")
    return "\n".join(lines)


def _tests_table(tests: dict[int, dict]) -> str:
    names = sorted({a for t in tests.values() for a in t["p"]} | {t["best"] for t in tests.values()})
    head = "".join(f"<th>at {b:,}</th>" for b in sorted(tests))
    lines = [f"<table><tr><th>algorithm</th>{head}</tr>"]
    for name in names:
        cells = []
        for b in sorted(tests):
            t = tests[b]
            cells.append("<td>best</td>" if t["best"] == name else f"<td>{t['p'].get(name, math.nan):.3g}</td>")
        lines.append(f"<tr><td>{escape(name)}</td>{''.join(cells)}</tr>")
    lines.append("</table>")
    return "\n".join(lines)


def _best_peer_table(best: dict[str, tuple[str, float]]) -> str:
    lines = ["<table><tr><th>instance</th><th>name</th><th>best peer</th><th>its median E / E*</th></tr>"]
    for instance_id, (name, ratio) in best.items():
        lines.append(
            f"<tr><td>{escape(instance_id)}</td><td>{escape(spec(instance_id).name)}</td><td>{escape(name)}</td>"
            f"<td>{_number(ratio)}</td></tr>"
        )
    lines.append("</table>")
    return "\n".join(lines)


def report_page(
    out: Path,
    records: Sequence[dict],
    rows: Sequence[dict],
    tests: dict[int, dict],
    targets: np.ndarray,
    best: dict[str, tuple[str, float]],
    figures: Sequence[Path | None],
    alpha: float = 0.05,
    against: str | None = None,
) -> str:
    """The page: what was run, the ECDF, the fixed-budget table with its tests, the map with the best
    peer of each instance, the scaling in dimension (``ikb-chain-1``), and the new bests known; ``figures`` the
    ECDF's, the map's and the scaling plot's PNGs (None: no run of that suite)."""
    from ikbench import __version__
    from ikbench.suite.experiment import new_bests, record_formulation

    algorithms = sorted({r["algorithm"] for r in records})
    formulation = {a: record_formulation(next(r for r in records if r["algorithm"] == a)) for a in algorithms}
    seeds = sorted({r["seed"] for r in records})
    budgets = sorted({r["budget"] for r in records})
    ran = ", ".join(f"{escape(a)} ({formulation[a]})" for a in algorithms)
    news = new_bests([r for r in records if "archive" not in r])
    compared = (
        f" Beside them, the runs of archive <code>{escape(against)}</code> (named"
        f" <i>algorithm ({escape(against)})</i>), shipped with ikbench and not re-run."
        if against
        else ""
    )
    new_list = (
        "<ul>"
        + "".join(
            f"<li>{escape(n['instance'])}: {n['best_energy']:.6g} N m by {escape(n['algorithm'])} (seed {n['seed']}),"
            f" under the shipped {n['optimum']:.6g}</li>"
            for n in news
        )
        + "</ul>"
        if news
        else "<p>None: no run is below a shipped E*.</p>"
    )
    ecdf_png, map_png, scaling_png = figures
    assert ecdf_png is not None
    suites = ", ".join(sorted({str(r.get("suite", SUITE)) for r in records}))
    workspace = (
        f"""<h2>Workspace map</h2>
<figure>{_image(map_png, "workspace map")}<figcaption>Each instance's target from above and from the side,
coloured by the median final E / E*; each panel names the algorithms it shows.</figcaption></figure>
{_best_peer_table(best) if best else "<p>No peer was run.</p>"}"""
        if map_png is not None
        else ""
    )
    scaling = (
        f"""<h2>Scaling in dimension</h2>
<figure>{_image(scaling_png, "scaling")}<figcaption>COCO's scaling plot on ikb-chain-1: the expected running
time to a precision of 1, 0.1 and 0.01 (the evaluations of every run, each to its success or its budget, over
the successes) against the dimension of the arm's formulations (joints x 9); an algorithm with no success at
a dimension has no point there.</figcaption></figure>"""
        if scaling_png is not None
        else ""
    )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>ikbench suite {suites}: {escape(out.name)}</title>
<style>{_STYLE}</style></head>
<body>
<h1>ikbench suite {suites}: {len(records)} runs</h1>
<p>{len(algorithms)} algorithms (formulation in brackets): {ran}.
{len({r["instance"] for r in records})} instances, seeds {", ".join(map(str, seeds))},
budget {", ".join(f"{b:,}" for b in budgets)} evaluations a run. Precision is f / E* &minus; 1, E* each
instance's shipped best known optimum; a run counts only points that reach the target.{compared}</p>
<h2>Runtime ECDF</h2>
<figure>{_image(ecdf_png, "runtime ECDF")}<figcaption>The fraction of (instance, precision target, seed) triples
whose target the best so far has reached, against evaluations; {len(targets)} targets log-spaced from
{targets[0]:g} to {targets[-1]:g}, fitted to these runs; every instance, then each group of instances.</figcaption>
</figure>
<h2>Fixed budget</h2>
{_fixed_budget_table(rows, tests, alpha)}
<p class="note">Bold: the best median at that budget. &asymp;: not different from it by a two-sided
Mann&ndash;Whitney U test at {alpha:g}, Holm-corrected over the comparisons at that budget (hover a cell for
its p-value). A run that has not reached the target by then ranks last.</p>
<h3>Holm-adjusted p-values against the best at each budget</h3>
{_tests_table(tests) if tests else "<p>One algorithm: nothing to compare.</p>"}
{workspace}
{scaling}
<h2>New bests known</h2>
{new_list}
<p class="note">Written by ikbench {escape(__version__)} (<code>ikbench suite report</code>) from the trace records
under {escape(str(out))}; the PNGs and <code>fixed_budget.md</code> beside this page hold the same.</p>
</body></html>
"""
