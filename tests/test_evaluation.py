"""The evaluated problem: one counter with its budget, the stop rules and their reasons, observers with a life."""

from __future__ import annotations

import itertools
import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ikbench import Arm
from ikbench.config import SETTING_SCHEMAS, make_config
from ikbench.errors import InputError
from ikbench.evaluation import (
    STOP_REASONS,
    Anytime,
    BudgetExhausted,
    Evaluations,
    Observer,
    StopAtEnergy,
    check_budget,
)
from ikbench.run import evolve, search
from ikbench.runlog import read_run
from ikbench.suite import instance
from ikbench.suite.instance import CHUNK_ROWS

ARM = Arm.load()
SMALL = {"population": 20, "samples": 8, "seed": 2}


def test_a_claim_past_the_budget_counts_nothing_and_a_cap_narrows_it_for_a_while():
    counter = Evaluations(10)
    assert counter.claim(4) == 0 and counter.claim(6) == 4 and counter.exhausted
    with pytest.raises(BudgetExhausted, match="1 evaluation"):
        counter.claim(1)
    assert counter.spent == 10
    free = Evaluations()
    with free.capped(3):
        free.claim(3)
        with pytest.raises(BudgetExhausted):
            free.claim(1)
    free.claim(100)  # the cap is gone
    assert free.spent == 103 and free.remaining is None


@pytest.mark.parametrize("budget", [0, -1, 10_000_001, 2.5, True, "100"])
def test_a_budget_out_of_range_is_refused_naming_the_value(budget):
    with pytest.raises(InputError, match="budget must be a whole number of evaluations"):
        check_budget(budget)


def test_threads_sharing_one_instance_never_spend_past_its_budget():
    inst = instance(3, "exact", budget=2000)
    rng = np.random.default_rng(0)
    X = rng.uniform(inst.lower, inst.upper, (37, inst.dimension))
    refused = []

    def hammer() -> None:
        while True:
            try:
                inst(X)
            except BudgetExhausted:
                refused.append(1)
                return

    threads = [threading.Thread(target=hammer) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert inst.evaluations <= 2000 and inst.evaluations == 37 * (2000 // 37)
    assert len(refused) == 4
    evaluations = [m.evaluations for m in inst.improvements]
    assert evaluations == sorted(evaluations) and all(1 <= e <= inst.evaluations for e in evaluations)
    energies = [m.energy for m in inst.improvements]
    assert all(b < a for a, b in itertools.pairwise(energies))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 50), st.floats(1.0, 100.0)), min_size=1, max_size=12))
def test_the_anytime_record_is_the_best_so_far_by_evaluation_whatever_order_batches_come_in(batches):
    record = Anytime()
    for first, energy in batches:
        e = np.array([energy])
        record.offer(first, np.zeros((1, 2)), e, e, np.array([True]))
    # the expected record: each evaluation number's least energy, kept where it beats every earlier one
    best: dict[int, float] = {}
    for first, energy in batches:
        best[first + 1] = min(energy, best.get(first + 1, np.inf))
    expected, low = [], np.inf
    for at in sorted(best):
        if best[at] < low:
            expected.append((at, best[at]))
            low = best[at]
    assert [(m.evaluations, m.energy) for m in record.improvements] == expected


def test_a_large_batch_is_evaluated_in_chunks_with_the_same_values():
    inst = instance(0, "exact", budget=100_000)
    X = np.random.default_rng(1).uniform(inst.lower, inst.upper, (CHUNK_ROWS + 5, inst.dimension))
    whole = inst(X)
    parts = np.concatenate([inst(X[:7]), inst(X[7:])])
    np.testing.assert_array_equal(whole, parts)


def test_a_budget_alone_ends_a_ga_run_and_the_run_says_why(tmp_path):
    cfg = make_config({"population": 30, "samples": 8, "budget": 200}, ARM)
    assert cfg.evaluation_budget == 200 and cfg.generations > 50  # the generations no longer decide
    summary = evolve(cfg, tmp_path / "b", ARM, figures=False)
    assert summary["stop"] == "budget" and summary["evaluations"] == 180  # the next 30 would pass 200
    result = read_run(summary["log"]).result
    assert result["stop"] == "budget" and result["evaluations"] == 180
    default = evolve(make_config({**SMALL, "generations": 3}, ARM), tmp_path / "g", ARM, figures=False)
    assert default["stop"] == "generations" and default["evaluations"] == 20 * 4


def test_an_observer_sees_the_run_start_and_may_stop_it_for_a_reason(tmp_path):
    seen: list[str] = []

    class Watch(Observer):
        def start(self, problem) -> None:
            seen.append("start")
            self.problem = problem

        def generation(self, record, best) -> None:
            seen.append("generation")
            if record.index == 2:
                self.problem.request_stop("target")

    cfg = make_config({**SMALL, "generations": 10}, ARM)
    outcome = search(cfg, ARM, [Watch()])
    assert seen == ["start", "generation", "generation", "generation"]
    assert outcome.stop == "target" and outcome.status == "completed" and outcome.generations == 2
    with pytest.raises(InputError, match="a stop reason is one of"):
        search(cfg, ARM, [_Bad()])


class _Bad(Observer):
    def start(self, problem) -> None:
        problem.request_stop("bored")


def test_stop_at_energy_ends_a_run_once_its_best_reaches_with_that_energy():
    cfg = make_config({**SMALL, "generations": 40, "reach": "exact"}, ARM)
    free = search(cfg, ARM)
    goal = free.best.energy * 1.5
    stopped = search(cfg, ARM, [StopAtEnergy(goal, 1e-6)])
    assert stopped.stop == "target" and stopped.best.energy <= goal
    assert stopped.generations < free.generations
    assert set(STOP_REASONS) >= {free.stop, stopped.stop}


def test_every_setting_has_a_command_line_flag_generated_from_its_schema():
    from commands import cli

    from ikbench.options import setting_options

    flags = {name for name, _ in setting_options("evolve").values()}
    assert flags == set(SETTING_SCHEMAS) - {"sigma_error_rule", "sigma_energy_rule", "starts"}
    assert {name for name, _ in setting_options("optimize").values()} >= {"budget", "starts", "target"}
    bad = cli("evolve", "--budget", "0.5")
    assert bad.returncode == 2 and "--budget" in bad.stderr and "Traceback" not in bad.stderr
    over = cli("evolve", "--budget", "20000000")
    assert over.returncode == 2 and "budget must be a whole number of evaluations in [1, 10,000,000]" in over.stderr


def test_every_improvement_inside_a_batch_is_recorded_at_its_own_evaluation():
    from ikbench.evaluation import Anytime

    record = Anytime()
    energy = np.array([5.0, 3.0, 4.0, 9.0, 1.0, 2.0])
    reached = np.array([True, True, True, True, True, False])
    record.offer(10, np.arange(6.0)[:, None], energy, energy, reached)
    assert [(m.evaluations, m.energy) for m in record.improvements] == [(11, 5.0), (12, 3.0), (15, 1.0)]
    assert [float(m.x[0]) for m in record.improvements] == [0.0, 1.0, 4.0]
    # an earlier batch arriving late (another thread's) goes in its place; the later points it beats drop out
    record.offer(0, np.zeros((3, 1)), np.array([6.0, 2.5, 0.5]), np.array([6.0, 2.5, 0.5]), np.ones(3, dtype=bool))
    assert [(m.evaluations, m.energy) for m in record.improvements] == [(1, 6.0), (2, 2.5), (3, 0.5)]
    record.offer(20, np.zeros((2, 1)), np.array([0.7, 0.4]), np.array([0.7, 0.4]), np.ones(2, dtype=bool))
    assert [(m.evaluations, m.energy) for m in record.improvements][-1] == (22, 0.4)  # 0.7 is no improvement


def test_a_budget_below_one_generation_is_refused_in_one_line(arm, tmp_path):
    from ikbench.run import evolve

    with pytest.raises(InputError, match="budget 100 is less than one generation of cga"):
        make_config({"budget": 100})
    cfg = make_config({"algorithm": "cmaes", "budget": 5, "samples": 6})  # cma's own population: 13 here
    with pytest.raises(InputError, match="a budget of 5 evaluations is less than one generation"):
        evolve(cfg, tmp_path / "r", arm, figures=False)
