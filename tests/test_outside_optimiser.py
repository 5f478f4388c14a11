"""Anyone's optimiser through the whole benchmark (issue 33): by import path on the command line and as a
callable from Python, with the trace, the IOHprofiler data, the log under its name, resume and workers;
a module or callable that does not exist, raises or spends nothing is refused in one line."""

import json
import re
import textwrap

import numpy as np
import pytest
from commands import cli

from ikbench.errors import InputError
from ikbench.suite import run
from ikbench.suite.experiment import TRACE_NAME, read_records
from ikbench.suite.leaderboard import report
from ikbench.suite.peers import PEERS
from ikbench.validate import validate

MODULE = textwrap.dedent(
    """
    import numpy as np

    def optimise(instance, seed):
        rng = np.random.default_rng(seed)
        while instance.remaining >= 10:
            instance(rng.uniform(instance.lower, instance.upper, (10, instance.dimension)))

    def broken(instance):
        raise RuntimeError("my bug")

    def idle(instance, seed):
        pass

    not_callable = 3
    """
)


def slsqp_free(instance, seed):
    """A one-point-at-a-time optimiser of the constrained formulation (its x0 and small steps)."""
    x = instance.x0
    for _ in range(instance.budget):
        instance(x)
        x = np.clip(x - 1e-4 * instance.gradient(x), instance.lower, instance.upper)


slsqp_free.formulation = "constrained"  # what it solves, read by the suite


@pytest.fixture
def module_dir(tmp_path):
    (tmp_path / "myopt.py").write_text(MODULE)
    return tmp_path


@pytest.mark.slow
def test_an_optimiser_by_import_path_gets_what_a_registered_one_gets(module_dir):
    args = ("suite", "run", "myopt:optimise", "--instances", "0", "3", "--seeds", "0", "1", "--budget", "60")
    first = cli(*args, "--out", "out", "--json", cwd=module_dir)
    assert first.returncode == 0, first.stderr
    out = module_dir / "out"
    records = read_records(out)
    assert len(records) == 4 and {r["algorithm"] for r in records} == {"myopt.optimise"}
    assert all(r["evaluations"] == 60 and r["library"] == "external" for r in records)
    assert (out / "ioh" / "myopt.optimise" / "IOHprofiler_f3_ikb_phys_1_03.json").is_file()
    assert validate(records[0]["log"], figures=False)["algorithm"] == "myopt.optimise (external)"
    (out / "runs" / "myopt.optimise" / "00-s1" / TRACE_NAME).unlink()  # a run cut off by a kill
    again = cli(*args, "--out", "out", "--json", "--workers", "2", cwd=module_dir)
    assert again.returncode == 0 and json.loads(again.stdout)["reused"] == 3
    assert report(out, list(PEERS))["algorithms"] == 1


@pytest.mark.slow
@pytest.mark.parametrize(
    ("path", "message"),
    [
        ("nomodule:optimise", "nomodule:optimise: no module named 'nomodule'"),
        ("myopt:missing", "module myopt has no 'missing'"),
        ("myopt:not_callable", "not_callable is a int, not a callable"),
        ("myopt:broken", "myopt.broken raised RuntimeError on ikb-phys-1/00 (seed 0): my bug"),
        ("myopt:idle", "myopt.idle evaluated nothing on ikb-phys-1/00"),
    ],
)
def test_a_bad_optimiser_is_refused_in_one_line(module_dir, path, message):
    done = cli("suite", "run", path, "--instances", "0", "--seeds", "0", "--budget", "20", "--out", "o", cwd=module_dir)
    assert done.returncode == 2 and message in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_a_callable_from_python_runs_on_workers_in_its_formulation(tmp_path):
    result = run(slsqp_free, tmp_path / "mine", instances=[3], seeds=[0, 1], budget=30, workers=2)
    assert result["runs"] == 2
    records = read_records(tmp_path / "mine")
    assert {(r["algorithm"], r["formulation"], r["dimension"]) for r in records} == {("slsqp_free", "constrained", 76)}
    # a value and its gradient at one point cost one evaluation: 30 steps in the 30 evaluations
    assert all(r["evaluations"] == 30 for r in records)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"name": "../escape"}, "optimiser name '../escape' is not allowed"),
        ({"name": "random"}, "'random' is the name of the suite's own contender"),
        ({"formulation": "nonsense"}, "formulation must be one of exact, constrained, report"),
    ],
)
def test_bad_names_and_formulations_are_refused_before_any_work(tmp_path, kwargs, message):
    with pytest.raises(InputError, match=re.escape(message)):
        run(slsqp_free, tmp_path / "x", instances=[0], seeds=[0], budget=10, **kwargs)
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_a_callable_runs_on_a_dask_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=None
    ) as cluster:
        result = run(
            slsqp_free, tmp_path / "d", instances=[0], seeds=[0], budget=12, scheduler=cluster.scheduler_address
        )
    assert result["runs"] == 1 and read_records(tmp_path / "d")[0]["evaluations"] == 12
