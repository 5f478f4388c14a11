"""The typed run result: evolve's and a suite instance's summary is a RunSummary whose JSON keeps every field."""

import json

import numpy as np
import pytest
from test_evolve import SUMMARY_KEYS

from ikbench.config import make_config
from ikbench.console import one_json
from ikbench.run import evolve
from ikbench.runlog import read_run
from ikbench.suite import instance
from ikbench.summary import RunSummary

SMALL = {"population": 16, "generations": 2, "samples": 6, "seed": 3}


@pytest.fixture(scope="module")
def summary(tmp_path_factory, arm) -> RunSummary:
    return evolve(make_config(SMALL), tmp_path_factory.mktemp("run"), arm, figures=False)


def test_evolve_returns_a_typed_result_whose_json_has_every_field_in_order(summary):
    assert isinstance(summary, RunSummary)
    assert list(summary.to_dict()) == list(SUMMARY_KEYS)
    assert list(json.loads(one_json(summary))) == list(SUMMARY_KEYS)
    assert summary.evaluations == summary["evaluations"] == 16 * 3 and summary.stop == "generations"
    assert "reference" not in summary and summary.get("validation") is None  # absent blocks are not keys


def test_the_logged_result_is_the_summary_plus_the_trajectory(summary):
    result = read_run(summary.log).result
    assert result is not None
    assert {k: v for k, v in result.items() if k in summary} == json.loads(one_json(summary))
    assert set(result) - set(summary) >= {"samples"}


def test_update_sets_fields_and_keeps_other_names_as_extra(summary):
    copy = RunSummary(**{f: getattr(summary, f) for f in summary.__dataclass_fields__})
    copy.extra = {}
    copy.update(generations=7, optimizer="mine")
    assert copy.generations == 7 and copy.extra == {"optimizer": "mine"}
    assert copy["optimizer"] == "mine" and list(copy)[-1] == "optimizer"


def test_an_instance_log_summary_has_the_instance_fields(tmp_path):
    inst = instance("03", budget=64)
    rng = np.random.default_rng(0)
    inst(np.clip(inst.x0 + 0.01 * rng.standard_normal((64, inst.dimension)), inst.lower, inst.upper))
    summary = inst.write_log(tmp_path, "mine")
    assert isinstance(summary, RunSummary)
    assert summary["optimizer"] == "mine" and summary["instance"] == inst.id and summary.evaluations == 64
    assert "stop" not in summary  # an outside optimiser's reason to stop is its own
