"""The suite report (issue 33): targets fitted to the data, the fixed-budget table at the run's own budget
with rank-sum tests, and report.html, one self-contained page."""

import base64
import re

import numpy as np
import pytest

from ikbench.suite.experiment import suite_run
from ikbench.suite.instances import optimum
from ikbench.suite.leaderboard import _holm, fitted_targets, fixed_budget_rows, rank_tests, report, table_markdown
from ikbench.suite.peers import PEERS


def _record(algorithm: str, seed: int, precision: float, instance: str = "ikb-phys-1/00", budget: int = 600) -> dict:
    known = optimum(instance)
    return {
        "algorithm": algorithm,
        "instance": instance,
        "seed": seed,
        "budget": budget,
        "evaluations": budget,
        "trace": [[1, known * (1 + 10 * precision)], [budget // 2, known * (1 + precision)]],
    }


def test_targets_are_fitted_so_that_the_worst_and_the_best_curves_show():
    records = [_record("random", 0, 253.0), _record("optimize", 0, 3e-7)]
    targets = fitted_targets(records)
    assert targets[0] == 1e3 and targets[-1] == 1e-7  # the decade above 253, the decade of 3e-7
    assert np.allclose(np.diff(np.log10(targets)), -0.2)  # five a decade


def test_holm_adjusts_in_step_down_order():
    assert _holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])


def test_rank_tests_tell_a_clear_difference_from_none():
    records = [_record("good", s, 0.01 * (1 + s / 10)) for s in range(8)]
    records += [_record("same", s, 0.01 * (1 + s / 10)) for s in range(8)]
    records += [_record("bad", s, 5.0 * (1 + s / 10)) for s in range(8)]
    tests = rank_tests(records, [600])[600]
    assert tests["best"] in ("good", "same") and tests["p"]["bad"] < 0.01
    assert max(tests["p"].get("good", 1.0), tests["p"].get("same", 1.0)) == 1.0
    table = table_markdown(fixed_budget_rows(records), {600: tests})
    assert re.search(r"\| same \| 8 \| [^|]*≈", table) or re.search(r"\| good \| 8 \| [^|]*≈", table)
    assert "| bad | 8 |" in table and "5.5 ≈" not in table


def test_the_table_has_a_column_at_the_runs_own_budget():
    rows = fixed_budget_rows([_record("random", 0, 2.0, budget=2500)])
    assert list(rows[0]["median"]) == [1000, 2500]


@pytest.mark.slow
def test_report_html_is_one_self_contained_page_with_every_figure(tmp_path):
    out = tmp_path / "suite"
    suite_run(["random", "ikbench-exact"], out, instances=["0", "5"], seeds=[0, 1], budget=300, workers=1)
    shown = report(out, list(PEERS))
    html = (out / "report.html").read_text()
    images = re.findall(r'<img src="data:image/png;base64,([^"]+)"', html)
    assert len(images) == 2 and all(base64.b64decode(i)[:8] == b"\x89PNG\r\n\x1a\n" for i in images)
    assert not re.search(r"(src|href)=\"(https?:)?//", html)  # nothing fetched from a network
    assert "random" in html and "ikbench-exact" in html and "ikbench-cga" not in html  # not run: not shown
    assert "<th>best peer</th>" in html and "<td>random</td>" in html  # which peer is the map's, per instance
    assert shown["html"] == str(out / "report.html") and "median f/E*-1 at 300" in shown["table"]
