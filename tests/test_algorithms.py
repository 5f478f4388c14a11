"""Every registered algorithm keeps the contract of a run: a new algorithm is tested by being registered.

Each one runs on a small budget through ``evolve`` and must write the run log every reader relies
on (config, a record and a best per generation, the result, the playback), a summary whose figures
follow from the logged trajectory, the evaluations it says it spent, the same numbers for the same
seed, and stop cleanly when asked.
"""

import dataclasses
import itertools

import jsonschema
import numpy as np
import pytest

from ikbench.config import CONFIG_SCHEMA, SETTING_SCHEMAS, make_config
from ikbench.run import evolve
from ikbench.runlog import read_run, sampled
from ikbench.schemas import SCHEMAS
from ikbench.solvers import NAMES, registry
from ikbench.trajectory import trajectory_from_dict

SMALL = {"population": 12, "generations": 3, "samples": 6}
CHANNELS = {
    "/ikbench/config",
    "/ikbench/generation",
    "/ikbench/best",
    "/ikbench/result",
    "/plan/tf",
    "/plan/joint_states",
}


@pytest.mark.parametrize("name", NAMES)
def test_entry_is_complete(name):
    entry = registry()[name]
    assert entry.name == name and entry.summary
    params = entry.params()  # every parameter has a default ...
    assert dataclasses.is_dataclass(params) and entry.params.__dataclass_params__.frozen
    for field in dataclasses.fields(params):  # ... a description, and is a setting people can write
        assert field.metadata["doc"], field.name
        assert field.name in SETTING_SCHEMAS
    assert set(entry.refuses) <= set(SETTING_SCHEMAS)


@pytest.mark.parametrize("name", NAMES)
def test_algorithm_keeps_the_run_contract(arm, tmp_path, name):
    cfg = make_config({**SMALL, "algorithm": name, "seed": 5}, arm)
    summary = evolve(cfg, tmp_path / "a", arm, figures=False)
    run = read_run(summary["log"])
    assert set(run.contents.messages) >= CHANNELS
    jsonschema.validate(run.config, CONFIG_SCHEMA)
    assert run.config["algorithm"] == name and run.config["generations"] == SMALL["generations"]
    for record in run.generations:
        jsonschema.validate(record, SCHEMAS["ikbench.Generation"])
    assert [g["index"] for g in run.generations] == list(range(SMALL["generations"] + 1))
    assert len(run.bests) == len(run.generations)
    assert summary["status"] == "completed" and summary["generations"] == SMALL["generations"]
    spent = SMALL["population"] * (SMALL["generations"] + 1) + summary["polish_evaluations"]
    assert summary["evaluations"] == run.generations[-1]["evaluations"] == spent
    # a single-objective search's best never gets worse (a front's pick trades error for energy)
    if "/ikbench/front" not in run.contents.messages:
        sign = -1.0 if run.config["fitness"] == "mse" else 1.0
        best = [sign * g["best_fitness"] for g in run.generations]
        assert all(b >= a for a, b in itertools.pairwise(best))
    # the summary's figures are those of the logged trajectory
    result = run.result
    jsonschema.validate(result, SCHEMAS["ikbench.Result"])
    t, q, qd, qdd = sampled(result, SMALL["samples"])
    rebuilt = trajectory_from_dict(result["representation"]).evaluate(t)
    np.testing.assert_allclose(rebuilt[0], q, atol=1e-12)
    assert summary["error"] == pytest.approx(float(((arm.effector(q[-1]) - cfg.problem.target) ** 2).sum()))
    assert summary["simple_energy"] == pytest.approx(float(arm.simple_energy(q, qd)), rel=1e-9)
    assert summary["torque_rms"] == pytest.approx(float(arm.torque_rms(q, qd, qdd)), rel=1e-9)
    # the same seed, the same numbers
    again = evolve(cfg, tmp_path / "b", arm, figures=False)
    assert again["fitness_value"] == summary["fitness_value"] and again["torque_rms"] == summary["torque_rms"]


@pytest.mark.parametrize("name", NAMES)
def test_algorithm_stops_when_asked(arm, tmp_path, name):
    cfg = make_config({**SMALL, "algorithm": name}, arm)
    summary = evolve(cfg, tmp_path / "s", arm, figures=False, should_stop=lambda: True)
    assert summary["status"] == "interrupted" and summary["generations"] == 0
    assert read_run(summary["log"]).result["status"] == "interrupted"
