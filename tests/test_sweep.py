"""ikbench sweep: grid checking, the report's grids, local and Dask execution, resuming."""

import csv
import json
from pathlib import Path

import pytest
from commands import cli

from ikbench.chain import Chain
from ikbench.config import make_config
from ikbench.errors import InputError
from ikbench.figures import sweep_figure
from ikbench.optimize import optimize
from ikbench.plot import draw
from ikbench.runlog import read_run
from ikbench.sweep import builtin_grids, load_grid, run_dir, sweep

GRID = """
[base]
algorithm = "cga"
population = 20
generations = 3
samples = 6

[axes]
lambda = [0.1, 0.01]
pmc = [0.2, 0.1]

[run]
seeds = [1, 2]
"""


@pytest.fixture
def grid_file(tmp_path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(GRID)
    return path


def _figures(result: dict) -> list[tuple]:
    with open(result["summary_csv"]) as f:
        return [
            (r["lambda"], r["pmc"], r["seed"], r["error"], r["simple_energy"], r["torque_rms"])
            for r in csv.DictReader(f)
        ]


def test_the_six_report_grids_ship_and_match_the_report(arm):
    assert builtin_grids() == ["beyond", "solution-quality", *(f"table-4.{i}" for i in range(1, 7))]
    for name in builtin_grids()[2:]:
        grid = load_grid(name, arm)
        assert len(grid.cells()) == 16 and grid.seeds == [1, 2, 3, 4] and len(grid.runs) == 64
        assert grid.base["population"] == 300 and grid.base["samples"] == 20
        assert grid.base["generations"] == (70 if grid.base["algorithm"] == "poly" else 50)
        assert grid.report_table == name.removeprefix("table-")
        assert grid.base["boundary"] == "free" and grid.base["quadrature"] == 0  # the report's problem, pinned


@pytest.mark.slow
def test_local_runs_write_the_tables_and_resume(grid_file, tmp_path, arm):
    grid = load_grid(str(grid_file), arm)
    first = sweep(grid, tmp_path / "out", workers=2)
    assert first["runs"] == 8 and first["skipped"] == 0
    rows = _figures(first)
    assert len(rows) == 8
    table = Path(first["table_md"]).read_text()
    assert table.count("\n| 0.") == 4  # one row per cell
    assert Path(first["figure"]).stat().st_size > 10_000
    assert [c["runs"] for c in first["cells"]] == [2, 2, 2, 2]
    # an interrupted sweep: one run never started, one left a truncated log
    cells = grid.cells()
    missing = run_dir(tmp_path / "out", cells[0], 1)
    truncated = run_dir(tmp_path / "out", cells[1], 2) / "run.mcap"
    for p in missing.iterdir():
        p.unlink()
    missing.rmdir()
    truncated.write_bytes(truncated.read_bytes()[:1000])
    again = sweep(grid, tmp_path / "out", workers=1)
    assert again["runs"] == 8 and again["skipped"] == 6
    assert _figures(again) == rows


def test_the_sweep_figure_shows_each_completed_cell_on_its_energy_with_each_problems_optimum(tmp_path):
    def cell(lam, runs, e_star, kind="torque-rms"):
        return {
            "lambda": lam,
            "pmc": 0.1,
            "runs": runs,
            "energy_kind": kind,
            "reference_energy": e_star,
            "baseline_energy": 10 * e_star,
            **{
                f"{f}_{s}": v
                for f, v in (("error", 1e-4), ("simple_energy", 3.0), ("torque_rms", 2.0))
                for s in ("mean", "std")
            },
        }

    cells = [cell(0.1, 4, 1.5), cell(0.01, 0, 1.5), cell(0.001, 2, 1.7)]
    fig = sweep_figure("mine", ["lambda"], cells)
    assert [c.label for c in fig.cells] == ["lambda=0.1", "lambda=0.001"]  # the cell without a run is left out
    assert {c.energy for c in fig.cells} == {2.0} and fig.energy.startswith("torque RMS")  # the energy optimised
    assert fig.references == ((1.5, 15.0), (1.7, 17.0))  # each problem's E* and baseline, once
    mixed = sweep_figure("mine", ["lambda"], [cells[0], cell(0.2, 1, 9.0, kind="simple")])
    assert {c.energy for c in mixed.cells} == {3.0} and mixed.references == ((9.0, 90.0),)  # on the simple energy
    path = draw(fig, tmp_path / "error_vs_energy.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_same_numbers_on_a_dask_cluster(grid_file, tmp_path, arm):
    distributed = pytest.importorskip("distributed")
    grid = load_grid(str(grid_file), arm)
    local = sweep(grid, tmp_path / "local", workers=1)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=None
    ) as cluster:
        remote = sweep(grid, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert remote["scheduler"].startswith("tcp://127.0.0.1")
    assert _figures(remote) == _figures(local)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("text", "message"),
    [
        (GRID + "\n[extra]\nx = 1\n", "unknown table(s) extra"),
        (GRID.replace("population = 20", "populaton = 20"), "unknown setting(s) in [base]: populaton"),
        (GRID.replace("lambda = [0.1, 0.01]", "lambda = [0.1, 2.0]"), "lambda must be in (0, 1)"),
        (GRID.replace("pmc = [0.2, 0.1]", "pmc = 0.2"), "must be a non-empty list"),
        (GRID.replace("seeds = [1, 2]", "seeds = [-1]"), "seeds must be a list of whole numbers"),
        (GRID.replace("[run]", "[run]\nrepeat = 3"), "unknown key(s) in [run]"),
        ("[base\n", "not valid TOML"),
        (GRID.replace("lambda = [0.1, 0.01]", 'lambda = ["a", "b"]'), "lambda must be a number, got 'a'"),
        (GRID.replace("lambda = [0.1, 0.01]", "lambda = [{x = 1}, {y = 2}]"), "lambda must be a number, got {'x': 1}"),
        (GRID.replace("lambda = [0.1, 0.01]", "lambda = " + "[" * 100 + "]" * 100), "nested 100 deep"),
    ],
)
def test_bad_grids_are_refused_before_anything_runs(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = cli("sweep", str(path), "--out", str(tmp_path / "out"))
    assert out.returncode == 2
    assert message in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_cli_json_and_unknown_grid(grid_file, tmp_path):
    out = cli("sweep", str(grid_file), "--workers", "2", "--out", str(tmp_path / "o"), "--json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert {"summary_csv", "table_md", "figure", "cells", "wall_s"} <= set(result)
    assert all("error_mean" in c and "simple_energy_mean" in c for c in result["cells"])
    bad = cli("sweep", "table-9.9")
    assert bad.returncode == 2 and "table-4.1" in bad.stderr
    assert cli("sweep", str(grid_file), "--workers", "0").returncode == 2


@pytest.mark.slow
def test_a_rerun_with_other_settings_is_refused_before_any_work(grid_file, tmp_path, arm):
    """A complete run made with generations = 3 is not reused for a grid that now asks 5."""
    sweep(load_grid(str(grid_file), arm), tmp_path / "out", workers=2)
    before = {p: p.stat().st_mtime_ns for p in (tmp_path / "out").rglob("run.mcap")}
    changed = tmp_path / "changed.toml"
    changed.write_text(GRID.replace("generations = 3", "generations = 5"))
    out = cli("sweep", str(changed), "--out", str(tmp_path / "out"))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "generations = 3" in out.stderr and "asks 5" in out.stderr and "run.mcap" in out.stderr
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "out").rglob("run.mcap")} == before  # nothing touched


@pytest.mark.slow
@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("seeds = [1, 2]", "seeds = [1, 1]", "[run] seeds lists 1 twice"),
        ("lambda = [0.1, 0.01]", "lambda = [0.1, 0.1]", "[axes] lambda lists 0.1 twice"),
    ],
)
def test_duplicate_seeds_or_axis_values_are_refused(tmp_path, old, new, message):
    path = tmp_path / "dup.toml"
    path.write_text(GRID.replace(old, new))
    out = cli("sweep", str(path), "--out", str(tmp_path / "out"))
    assert out.returncode == 2 and message in out.stderr and "Traceback" not in out.stderr


def test_variants_take_their_settings_together(arm):
    grid = load_grid("beyond", arm)
    assert grid.axes["variant"] == ["report-cga", "exact", "exact-polish", "nsga2", "cmaes"]
    assert len(grid.cells()) == 5 * 2 * 4 and grid.seeds == list(range(1, 9))
    cell = {"variant": "exact-polish", "boundary": "rest", "target": [1.0, 1.0, 2.0]}
    settings = grid.settings(cell, 3)
    assert settings["reach"] == "exact" and settings["polish"] == 10 and settings["population"] == 100
    assert settings["boundary"] == "rest" and settings["seed"] == 3 and "variant" not in settings
    assert "variant=exact-polish" in run_dir(Path("x"), cell, 3).name


def _fails(x: int) -> int:
    raise RuntimeError(f"run {x} broke")


@pytest.mark.slow
def test_failed_runs_on_a_dask_cluster_are_one_line_and_their_tracebacks_go_to_the_log(tmp_path, capfd):
    distributed = pytest.importorskip("distributed")
    from ikbench.errors import InputError
    from ikbench.workers import run_on_dask

    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=None
    ) as cluster:
        capfd.readouterr()
        log = tmp_path / "dask.log"
        with pytest.raises(InputError, match=r"2 run\(s\) failed .*RuntimeError: run [0-9] broke.*dask\.log"):
            run_on_dask([(0, (0,)), (1, (1,))], _fails, cluster.scheduler_address, lambda: False, print, log)
        assert "Traceback" not in capfd.readouterr().err  # the worker's "Compute Failed" is in the log
    assert "broke" in log.read_text()


CHAIN_GRID = """
[base]
model = "planar-3"
algorithm = "cga"
population = 20
generations = 3
samples = 6
energy = "torque-rms"
boundary = "rest"
quadrature = 4
starts = 2

[axes]
lambda = [0.1, 0.01]

[run]
seeds = [1]
"""


@pytest.mark.slow  # a few seconds
def test_a_sweep_runs_on_the_arm_its_base_names_and_grades_against_that_arms_optimum(tmp_path):
    path = tmp_path / "chain.toml"
    path.write_text(CHAIN_GRID)
    grid = load_grid(str(path))
    assert grid.model == "planar-3"
    result = sweep(grid, tmp_path / "out", workers=1)
    assert result["runs"] == 2
    chain = Chain.shipped("planar-3")
    for cell in grid.cells():
        run = read_run(run_dir(tmp_path / "out", cell, 1) / "run.mcap")
        assert run.config["model"] == "planar-3" and run.model_xml == chain.xml
    settings = grid.settings(grid.cells()[0], 1)
    reference = optimize(chain, make_config(settings, chain).problem, starts=2).energy
    assert [c["reference_energy"] for c in result["cells"]] == pytest.approx([reference] * 2, rel=1e-9)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (CHAIN_GRID.replace("lambda = [0.1, 0.01]", 'model = ["panda", "ur5e"]'), "give model in [base]"),
        (CHAIN_GRID.replace("[run]", '[run]\nreport_table = "4.2"'), "this grid's model is 'planar-3'"),
        (CHAIN_GRID.replace('model = "planar-3"', 'model = "kuka"'), "no shipped arm 'kuka'"),
    ],
)
def test_a_grids_model_is_one_arm_in_its_base_and_checked(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_grid(str(path))
