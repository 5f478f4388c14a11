"""The benchmark suite: its instances, the instance API in three formulations, the shipped optima, the
peers, a small suite run end to end (logs validated in MuJoCo, IOHprofiler data read back by
iohinspector, resume), the report and the README's example."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from ikbench.optimize import Transcription
from ikbench.problem import FEASIBLE_M
from ikbench.runlog import read_run
from ikbench.suite import BudgetExhausted, Instance, instance, listing
from ikbench.suite.experiment import TRACE_NAME, anytime, new_bests, read_records, run_cell, suite_run
from ikbench.suite.instances import NAMED, SUITE, shipped_optima, spec, specs
from ikbench.suite.peers import PEERS
from ikbench.validate import validate

ROOT = Path(__file__).resolve().parents[1]


# -- the instances ------------------------------------------------------------------------------
def test_the_suite_has_at_least_24_distinct_reachable_instances_including_the_hard_kinds(arm):
    all_specs = specs()
    assert len(all_specs) >= 24
    assert len({s.id for s in all_specs}) == len(all_specs) == len({s.target for s in all_specs})
    assert [s.name for s in all_specs[: len(NAMED)]] == list(NAMED)
    assert spec("report").target == (1.0, 1.0, 2.0)  # the report's target
    assert spec("behind").target[1] < 0  # the start faces +y
    assert np.linalg.norm(spec("edge").target) >= 0.95 * arm.reach
    assert spec("floor").target[2] <= -arm.lengths[0] + 0.15
    assert spec(7) == spec("07") == spec(f"{SUITE}/07")
    for s in all_specs:
        p = s.problem()
        assert (p.boundary, p.energy, p.quadrature, p.samples, p.duration) == ("rest", "torque-rms", 4, 20, 1.0)


def test_an_unknown_instance_is_refused_naming_what_is_allowed():
    with pytest.raises(Exception, match=r"no instance 'nowhere'.*a number 0-27"):
        spec("nowhere")


def test_every_instance_ships_an_optimum_whose_samples_reproduce_it(arm):
    data = shipped_optima()
    assert data["suite"] == SUITE
    assert data["provenance"]["searches"] and "upper bound" in data["provenance"]["note"]
    for s in specs():
        record = data["instances"][s.id]
        tr = Transcription(arm, s.problem())
        samples = np.array(record["samples"])
        assert np.sqrt(tr.error(samples)) <= FEASIBLE_M  # it reaches the target
        assert float(tr.energy(samples)) == pytest.approx(record["energy"], rel=1e-9)
        assert record["energy"] <= min(r["energy"] for r in record["searches"]) + 1e-9 * record["energy"]


@pytest.mark.slow  # a few seconds
def test_a_small_search_never_beats_a_shipped_optimum(arm):
    from ikbench.suite.optima import verify

    rows = verify(arm, ids=[spec(k).id for k in ("report", "floor")], searches=(("optimize", 8, 5),))
    for row in rows:
        assert row["ratio"] >= 1.0 - 1e-6, row  # E* is the best known: a small search cannot go below it


@pytest.mark.slow  # a few seconds
def test_limit_kicks_end_a_wide_search_from_its_best_and_never_make_it_worse(arm):
    from ikbench.suite.optima import wide_search

    record = wide_search(arm, spec(19), searches=(("optimize", 4, 0), ("kicks", 2, 0)))
    first, kicks = record["searches"]
    assert kicks["method"] == "kicks" and 1 <= kicks["rounds"] <= 2
    assert record["energy"] == pytest.approx(min(first["energy"], kicks["energy"]), rel=1e-12)
    assert kicks["energy"] <= first["energy"] * (1 + 1e-12)
    assert record["energy"] >= listing()[19]["optimum"] * (1 - 1e-9)  # nothing below the shipped E*


def test_listing_names_every_instance_with_its_optimum():
    rows = listing()
    assert [r["id"] for r in rows] == [s.id for s in specs()]
    assert all(r["optimum"] > 0 for r in rows)


# -- the instance API ---------------------------------------------------------------------------
@pytest.mark.parametrize(("formulation", "dimension"), [("exact", 73), ("constrained", 76), ("report", 75)])
def test_a_batch_is_one_call_and_equals_its_rows(arm, formulation, dimension):
    inst = Instance("report", formulation, budget=50)
    assert inst.dimension == dimension and inst.lower.shape == inst.upper.shape == inst.x0.shape == (dimension,)
    assert np.all(inst.lower <= inst.x0) and np.all(inst.x0 <= inst.upper)
    rng = np.random.default_rng(0)
    X = inst.x0 + rng.normal(0.0, 0.05, (7, dimension))
    f = inst(X)
    assert f.shape == (7,) and inst.evaluations == 7 and inst.calls == 1
    rows = np.array([inst(x) for x in X])
    np.testing.assert_allclose(rows, f, rtol=1e-12)
    assert inst.evaluations == 14 and inst.remaining == 36


def test_exact_points_all_reach_and_the_value_is_the_torque_rms(arm):
    inst = Instance(3, "exact", budget=200)
    rng = np.random.default_rng(1)
    X = rng.uniform(inst.lower, inst.upper, (100, inst.dimension))
    f, distance = inst.evaluate(X)
    assert np.all(distance <= FEASIBLE_M)
    tr = Transcription(arm, inst.problem)
    samples = np.array([inst.samples_of(x) for x in X[:5]])
    np.testing.assert_allclose(tr.energy(samples), f[:5], rtol=1e-10)
    assert inst.best_energy == pytest.approx(f.min())
    assert inst.precision() == pytest.approx(f.min() / inst.optimum - 1.0)
    outside = X[:1] + 10.0  # outside the box: f of the nearest point in it
    assert inst(outside)[0] == pytest.approx(inst(np.clip(outside, inst.lower, inst.upper))[0])


def test_the_budget_is_enforced_before_anything_is_evaluated():
    inst = Instance(0, "exact", budget=10)
    inst(np.tile(inst.x0, (8, 1)))
    with pytest.raises(BudgetExhausted, match="3 evaluations asked, 2 left of the budget of 10"):
        inst(np.tile(inst.x0, (3, 1)))
    assert inst.evaluations == 8
    inst(np.tile(inst.x0, (2, 1)))
    assert inst.remaining == 0


@pytest.mark.parametrize(
    ("X", "message"),
    [(np.zeros((2, 5)), r"X must be \(P, 73\)"), (np.full((1, 73), np.nan), "NaN or infinite")],
)
def test_bad_points_are_refused_and_not_counted(X, message):
    inst = Instance(0, "exact", budget=10)
    with pytest.raises(ValueError, match=message):
        inst(X)
    assert inst.evaluations == 0


def test_bad_settings_are_refused_naming_the_value():
    with pytest.raises(Exception, match="formulation must be one of exact, constrained, report"):
        Instance(0, "penalised")
    with pytest.raises(Exception, match="budget must be a whole number"):
        Instance(0, "exact", budget=0)


def test_constrained_gradient_and_jacobian_match_finite_differences(arm):
    inst = Instance(1, "constrained", budget=1000)
    rng = np.random.default_rng(2)
    x = inst.x0 + rng.normal(0.0, 0.05, inst.dimension)
    g, jac = inst.gradient(x), inst.constraint_jacobian(x)
    h = 1e-6
    for i in rng.choice(inst.dimension, 6, replace=False):
        e = np.zeros(inst.dimension)
        e[i] = h
        fd = (inst(x + e) - inst(x - e)) / (2 * h)
        assert g[i] == pytest.approx(fd, rel=1e-5, abs=1e-7)
        np.testing.assert_allclose(jac[:, i], (inst.constraint(x + e) - inst.constraint(x - e)) / (2 * h), atol=1e-8)
    # only reaching points (within 1 micrometre) count as the best
    assert inst.improvements == [] or np.linalg.norm(inst.constraint(inst.best_x)) <= FEASIBLE_M
    inst(inst.x0)  # the start point reaches: the blend ends on the IK set
    assert inst.best_energy == pytest.approx(float(inst(inst.x0)))


def test_an_external_result_writes_a_run_log_that_mujoco_validates(tmp_path):
    inst = Instance("report", "exact", budget=400)
    rng = np.random.default_rng(3)
    for _ in range(4):
        inst(inst.x0 + rng.normal(0.0, 0.01, (100, inst.dimension)))
    summary = inst.write_log(tmp_path / "ext", optimizer="my-random-walk", seed=3)
    assert summary["algorithm"] == "external" and summary["optimizer"] == "my-random-walk"
    assert summary["torque_rms"] == pytest.approx(inst.best_energy, rel=1e-12)
    assert summary["precision"] == pytest.approx(inst.precision(), rel=1e-9)
    run = read_run(summary["log"])
    assert [g["evaluations"] for g in run.generations] == [e for e, _ in inst.trace()]
    checked = validate(summary["log"], figures=False)
    assert checked["passed"], checked


# -- peers and ikbench's own, end to end ---------------------------------------------------------
@pytest.mark.parametrize("name", sorted(PEERS))
def test_every_peer_stays_within_the_budget_and_finds_a_reaching_point(name):
    inst = Instance(0, PEERS[name].formulation, budget=240)
    PEERS[name].run(inst, 0)
    assert 0 < inst.evaluations <= inst.budget
    assert inst.improvements, f"{name} found no point that reaches the target"
    inst2 = Instance(0, PEERS[name].formulation, budget=240)
    PEERS[name].run(inst2, 0)
    assert inst2.trace() == inst.trace()  # seeded


@pytest.mark.slow
def test_a_small_suite_run_end_to_end_with_ioh_data_and_resume(tmp_path):
    import iohinspector

    out = tmp_path / "suite"
    algorithms = ["random", "ikbench-exact"]
    first = suite_run(algorithms, out, instances=["report", "floor"], seeds=[0, 1], budget=600, workers=2)
    assert first["status"] == "completed" and first["runs"] == 8 and first["reused"] == 0
    records = read_records(out)
    assert len(records) == 8
    for r in records:
        assert r["evaluations"] <= r["budget"] == 600
        assert r["trace"] and all(a[0] < b[0] and a[1] > b[1] for a, b in zip(r["trace"], r["trace"][1:], strict=False))
        run = read_run(r["log"])  # every run keeps its MCAP log
        assert run.result["torque_rms"] == pytest.approx(r["best_energy"], rel=1e-9)
    assert validate(records[0]["log"], figures=False)["passed"]
    # the IOHprofiler data, read back by iohinspector, holds exactly the traces
    manager = iohinspector.DataManager()
    manager.add_folder(str(out / "ioh"))
    frame = manager.load(monotonic=True, include_meta_data=True)
    assert set(frame["suite"].to_list()) == {"ikb-phys-1"}
    for r in records:
        number = int(r["instance"][-2:])
        name = r["instance"].replace("-", "_").replace("/", "_")  # ikb_phys_1_03
        rows = frame.filter((frame["algorithm_name"] == r["algorithm"]) & (frame["function_id"] == number))
        assert set(rows["function_name"].to_list()) == {name} and set(rows["instance"].to_list()) == {number}
        runs = sorted(set(rows["run_id"].to_list()))
        mine = rows.filter(rows["run_id"] == runs[r["seed"]])
        logged = [(int(e), float(y)) for e, y in zip(mine["evaluations"], mine["raw_y"], strict=True)]
        known = listing()[number]["optimum"]
        assert logged[: len(r["trace"])] == [(e, pytest.approx(v / known - 1.0, rel=1e-9)) for e, v in r["trace"]]
        meta = json.loads((out / "ioh" / r["algorithm"] / f"IOHprofiler_f{number}_{name}.json").read_text())
        best = meta["scenarios"][0]["runs"][r["seed"]]["best"]
        assert best["x"] == r["best_x"] and len(best["x"]) == r["dimension"] and any(best["x"])
    # a re-run reuses every complete run; a run cut off (no trace.json) is run again
    cut = Path(records[0]["log"]).parent
    (cut / TRACE_NAME).unlink()
    again = suite_run(algorithms, out, instances=["report", "floor"], seeds=[0, 1], budget=600, workers=1)
    assert again["reused"] == 7 and again["runs"] == 8
    # a subset run into the folder adds to its IOHprofiler data and never removes the others' runs
    suite_run(["random"], out, instances=["report"], seeds=[0], budget=600, workers=1)
    merged = iohinspector.DataManager()
    merged.add_folder(str(out / "ioh"))
    assert len(merged.overview) == 8
    assert json.loads((cut / TRACE_NAME).read_text())["trace"] == records[0]["trace"]
    with pytest.raises(Exception, match="budget 600, this run asks 900"):
        suite_run(algorithms, out, instances=["report"], seeds=[0], budget=900, workers=1)
    from ikbench.suite.leaderboard import report

    shown = report(out, list(PEERS))
    assert shown["runs"] == 8 and shown["algorithms"] == 2
    assert Path(shown["ecdf"]).stat().st_size > 10_000 and Path(shown["map"]).stat().st_size > 10_000
    assert "| ikbench-exact | 4 |" in shown["table"]


def test_a_new_best_known_is_judged_against_the_optimum_shipped_now_not_the_flag_of_its_run():
    known = listing()[19]["optimum"]
    base = {"algorithm": "ikbench-optimize", "instance": "ikb-phys-1/19", "seed": 4, "log": None}
    stale = {**base, "best_energy": known * (1 + 1e-12), "new_best_known": True}  # E* has caught up with it
    below = {**base, "best_energy": known * 0.99, "new_best_known": False}
    report_ga = {**below, "algorithm": "ikbench-cga"}  # 1 mm reach allows less energy: never a new best
    assert [r["best_energy"] for r in new_bests([stale, below, report_ga])] == [known * 0.99]


def test_anytime_is_the_best_so_far_after_each_evaluation():
    record = {"budget": 6, "trace": [[2, 50.0], [5, 40.0]]}
    np.testing.assert_array_equal(anytime(record), [np.inf, 50.0, 50.0, 50.0, 40.0, 40.0])


def test_native_contenders_are_ikbench_algorithms_and_the_optimizer_through_the_instance_api():
    from ikbench.suite.natives import NATIVES

    assert {"ikbench-cga", "ikbench-exact", "ikbench-exact-polish", "ikbench-nsga2", "ikbench-optimize"} <= set(NATIVES)
    # each is an adapter (instance, seed), as a peer is: the instance counts, stops and records it
    inst = Instance(3, "exact", budget=700)
    NATIVES["ikbench-exact"].run(inst, 1)
    assert 0 < inst.evaluations <= 700 and inst.improvements
    first = inst.improvements[0]
    assert first.evaluations <= 300  # found in the initial population, at its own evaluation number
    assert inst.precision() > 0 and inst.best_energy == inst.improvements[-1].energy


@pytest.mark.parametrize("budget", [1, 700, 2500])
def test_the_optimize_contender_spends_at_most_its_budget(tmp_path, budget):
    # its search needs about 7,000 evaluations on this instance: a smaller budget ends it there,
    # the refinement under way included
    record = run_cell("ikbench-optimize", "0", 0, budget, str(tmp_path / "run"))
    assert 0 < record["evaluations"] <= budget and not record["over_budget"]
    assert all(e <= budget for e, _ in record["trace"])


def test_the_command_line_lists_the_suite_and_refuses_an_unknown_algorithm(tmp_path):
    from commands import cli

    listed = cli("suite", "list", "--json")
    assert listed.returncode == 0
    data = json.loads(listed.stdout)
    assert data["suite"] == SUITE and len(data["instances"]) == len(specs())
    bad = cli("suite", "run", "simulated-annealing", "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and "no algorithm 'simulated-annealing'" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_the_readme_example_runs_as_written(tmp_path, monkeypatch):
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Benchmark your own optimiser") :]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert Path("my-run/run.mcap").is_file()


def test_instance_shortcut_is_the_class():
    inst = instance("edge", "report", budget=5)
    assert isinstance(inst, Instance) and inst.formulation == "report" and inst.budget == 5


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"seeds": [-1]}, r"a seed must be a whole number in \[0, 4294967294\]"),
        ({"seeds": [0, 0]}, "seed given twice: 0"),
        ({"budget": 0}, r"budget must be a whole number of evaluations in \[1, 10,000,000\]"),
        ({"budget": 10**11}, "budget must be a whole number"),
        ({"instances": ["99"]}, "no instance '99'"),
        ({"algorithms": ["random", "random"]}, "algorithm given twice: random"),
        ({"algorithms": []}, "at least one algorithm"),
        ({"scheduler": "nonsense"}, "is not a Dask scheduler address"),
        ({"workers": 0}, "--workers must be >= 1, got 0"),
        ({"algorithms": ["ikbench-exact"], "budget": 100}, "ikbench-exact needs a budget of at least 300"),
        ({"workers": 100_000}, "--workers must be at most"),
        ({"workers": 2, "scheduler": "tcp://127.0.0.1:8786"}, "the Dask cluster decides"),
        ({"seeds": list(range(1001))}, "at most 1000 seeds"),
        ({"seeds": [0] * 1000}, "seed given twice: 0"),
        ({"instances": ["\u00b2"]}, "no instance '\u00b2'"),  # a superscript two passes str.isdigit()
        ({"instances": ["9" * 5000]}, r"no instance '9{40}\.\.\.'"),  # past int()'s 4,300 digits
    ],
)
def test_bad_suite_runs_are_refused_before_any_work(tmp_path, kwargs, message):
    settings = {"algorithms": ["random"], "instances": ["0"], "seeds": [0], "budget": 10, **kwargs}
    with pytest.raises(Exception, match=message):
        suite_run(settings.pop("algorithms"), tmp_path / "out", **settings)
    assert not (tmp_path / "out").exists()  # refused before the folder (and its lock) is made
