"""The shipped archive (issue 33): the leaderboard's anytime data, compact, and a report beside it."""

import gzip
import json

import pytest

from ikbench.errors import InputError
from ikbench.suite.archive import ARCHIVES, archive_bytes, load_archive
from ikbench.suite.experiment import read_records, suite_run
from ikbench.suite.leaderboard import report
from ikbench.suite.peers import PEERS


def test_the_leaderboard_archive_holds_every_run_of_the_leaderboard():
    runs = load_archive("leaderboard")
    assert len(runs) == 1400  # 10 algorithms x 28 instances x 5 seeds, as docs/leaderboard.md
    assert len({r["algorithm"] for r in runs}) == 10 and all(r["algorithm"].endswith(" (leaderboard)") for r in runs)
    assert {r["budget"] for r in runs} == {15_300} and {r["seed"] for r in runs} == set(range(5))
    for r in runs:
        evaluations = [e for e, _ in r["trace"]]
        assert evaluations == sorted(evaluations) and all(1 <= e <= r["budget"] for e in evaluations)


def test_an_unknown_archive_is_refused():
    with pytest.raises(InputError, match="no archive 'nope'; the shipped: leaderboard"):
        load_archive("nope")


@pytest.mark.slow
def test_a_report_against_the_archive_puts_a_users_runs_beside_it(tmp_path):
    out = tmp_path / "mine"
    suite_run(["random"], out, instances=["0"], seeds=[0, 1], budget=300, workers=1)
    shown = report(out, list(PEERS), against="leaderboard")
    assert shown["algorithms"] == 11 and "| random | 2 |" in shown["table"]
    assert "| cma-ipop (leaderboard) | 140 |" in shown["table"]
    assert "archive <code>leaderboard</code>" in (out / "report.html").read_text()
    # the archive of a run folder round-trips its traces (to 7 digits)
    data = json.loads(gzip.decompress(archive_bytes(read_records(out), "mine", "two runs")))
    assert [run["e"] for run in data["runs"]] == [[e for e, _ in r["trace"]] for r in read_records(out)]
    assert set(ARCHIVES) == {"leaderboard"}
