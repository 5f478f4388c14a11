"""The second suite, ikb-chain-1 (issue 34): instances that scale in dimension over other arms, the instance
API on chains, a suite run of peers and ikbench's own on it end to end, its IOHprofiler data apart from
ikb-phys-1's, the scaling plot of its report, and its shipped optima."""

import json

import numpy as np
import pytest

from ikbench.chain import Chain
from ikbench.errors import InputError
from ikbench.inverse import ik_solutions
from ikbench.optimize import Transcription
from ikbench.problem import FEASIBLE_M
from ikbench.suite import instance, listing
from ikbench.suite.experiment import suite_run
from ikbench.suite.instance import formulation_on
from ikbench.suite.instances import CHAIN_ARMS, CHAIN_SUITE, shipped_optima, spec, specs
from ikbench.suite.iohdata import function_id
from ikbench.suite.leaderboard import report, scaling_rows


def test_the_chain_suite_scales_from_2_to_40_joints_and_takes_the_real_arms_at_two_durations():
    all_specs = specs(CHAIN_SUITE)
    assert [s.id for s in all_specs] == [f"{CHAIN_SUITE}/{k:02d}" for k in range(len(all_specs))]
    assert {s.model for s in all_specs} == set(CHAIN_ARMS)
    rows = {r["model"]: r["dimension"] for r in listing(CHAIN_SUITE)}
    assert [rows[f"planar-{n}"] for n in (2, 3, 5, 10, 20, 40)] == [18, 27, 45, 90, 180, 360]
    assert rows["panda"] == 63 and rows["ur5e"] == 54
    assert sorted({s.duration for s in all_specs if s.model == "panda"}) == [1.0, 2.0]
    assert len({(s.model, s.target, s.duration) for s in all_specs}) == len(all_specs)
    assert spec("panda-b-2s").id == "ikb-chain-1/15" and spec("ikb-chain-1/15").name == "panda-b-2s"
    assert spec(3).suite == "ikb-phys-1"  # a bare number is the physical suite's, as before


@pytest.mark.parametrize("model", CHAIN_ARMS)
@pytest.mark.slow  # a few seconds
def test_every_chain_instance_starts_at_home_and_its_target_is_reached_within_the_limits(model):
    arm = Chain.shipped(model)
    for s in specs(CHAIN_SUITE):
        if s.model != model:
            continue
        problem = s.problem()
        assert np.allclose(problem.start, arm.home()) and problem.energy == "torque-rms"
        q = ik_solutions(arm, np.asarray(s.target), arm.home()).q
        assert len(q) and ((q >= arm.lower - 1e-12) & (q <= arm.upper + 1e-12)).all()


@pytest.mark.slow  # a second or so
def test_a_chain_instance_offers_the_report_and_constrained_formulations_and_refuses_exact():
    assert formulation_on("exact", spec("ikb-chain-1/12")) == "report"
    assert formulation_on("exact", spec(0)) == "exact"
    with pytest.raises(InputError, match="is on panda: its formulations are constrained and report"):
        instance("ikb-chain-1/12", "exact")
    report_form = instance("ikb-chain-1/12")  # the default on a chain
    assert report_form.formulation == "report" and report_form.dimension == 8 * 7 + 7  # N - 2 rows and the whole end
    for problem in (report_form, instance("ikb-chain-1/12", "constrained")):
        _, distance = problem.evaluate(problem.x0)
        assert distance[0] <= problem.tolerance  # x0 reaches
        X = problem.x0 + 0.01 * np.random.default_rng(0).normal(size=(4, problem.dimension))
        batch = problem(X)
        assert np.allclose(batch, [problem(x) for x in X], rtol=1e-12)  # a batch equals its rows
        assert problem.best_energy < np.inf


@pytest.mark.slow  # a few seconds
def test_peers_and_ikbench_on_chain_instances_end_to_end_with_ioh_data_and_the_scaling_plot(tmp_path):
    chosen = ["ikb-chain-1/00", "ikb-chain-1/02", "ikb-chain-1/12"]
    result = suite_run(["random", "ikbench-cga"], tmp_path, chosen, [0], 900, workers=1)
    assert result["status"] == "completed" and result["runs"] == 6
    records = [json.loads(p.read_text()) for p in sorted(tmp_path.glob("runs/*/*/trace.json"))]
    assert {r["suite"] for r in records} == {CHAIN_SUITE} and {r["formulation"] for r in records} == {"report"}
    assert sorted(p.name for p in (tmp_path / "runs" / "random").iterdir()) == ["c00-s0", "c02-s0", "c12-s0"]
    meta = [json.loads(p.read_text()) for p in (tmp_path / "ioh" / "random").glob("*.json")]
    assert sorted(m["function_id"] for m in meta) == [100, 102, 112] and {m["suite"] for m in meta} == {CHAIN_SUITE}
    assert function_id("ikb-phys-1/02") == 2
    shown = report(tmp_path, ["random"])
    assert shown["map"] is None and shown["scaling"] is not None  # no workspace map across arms
    assert {(r["algorithm"], r["model"], r["dimension"]) for r in shown["scaling_rows"]} >= {("random", "panda", 63)}
    page = (tmp_path / "report.html").read_text()
    assert "Scaling in dimension" in page and "Workspace map" not in page
    assert [r for r in shown["scaling_rows"] if r["precision"] == 0.01] == scaling_rows(records)


def test_an_exact_reach_ga_is_refused_on_a_chain_instance_before_any_work(tmp_path):
    with pytest.raises(InputError, match="ikbench-exact reaches exactly by the 4-DOF arm's closed-form IK set"):
        suite_run(["ikbench-exact"], tmp_path / "out", ["ikb-chain-1/00"], [0], 900)
    assert not (tmp_path / "out").exists()


def test_every_chain_instance_ships_an_optimum_whose_samples_reproduce_it():
    data = shipped_optima(CHAIN_SUITE)
    assert data["suite"] == CHAIN_SUITE and "upper bound" in data["provenance"]["note"]
    for s in specs(CHAIN_SUITE):
        record = data["instances"][s.id]
        assert record["model"] == s.model and record["duration"] == s.duration
        tr = Transcription(Chain.shipped(s.model), s.problem())
        samples = np.array(record["samples"])
        assert np.sqrt(tr.error(samples)) <= FEASIBLE_M  # it reaches the target
        assert float(tr.energy(samples)) == pytest.approx(record["energy"], rel=1e-9)
        assert record["searches"] and all(r["method"] == "optimize" for r in record["searches"])


@pytest.mark.slow  # a few seconds
def test_verify_recomputes_a_chain_instances_shipped_optimum_by_the_searches_it_lists():
    from ikbench.suite.optima import verify

    (row,) = verify(ids=["ikb-chain-1/01"], suite=CHAIN_SUITE)
    assert row["agrees"] and not row["new_best"]


def test_the_command_lines_suite_choices_are_the_suites():
    from ikbench.cli import SUITE_NAMES
    from ikbench.suite import SUITES

    assert SUITE_NAMES == SUITES  # named in cli.py so that parsing imports no suite
