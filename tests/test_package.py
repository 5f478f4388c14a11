"""The installed package finds its model and its console script runs from any folder."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from commands import cli


def test_model_is_found_from_another_folder(tmp_path):
    out = subprocess.run(
        [sys.executable, "-c", "from ikbench.model import default_model_path; print(default_model_path())"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
    )
    path = Path(out.stdout.strip())
    assert path.is_file() and path.name == "arm4dof.xml"


@pytest.mark.slow  # a few seconds: the fast subset keeps its margin under 60 s on a loaded machine
def test_bench_prints_one_json_object(tmp_path):
    out = cli("bench", "--json", "--quick", cwd=tmp_path, check=True)
    figures = json.loads(out.stdout)
    dyn = figures["dynamics"]
    assert dyn["torques_max_relative_difference_vs_mujoco"] < 1e-9
    assert dyn["torques_us_per_sample"] > 0 and dyn["mj_inverse_loop_us_per_sample"] > 0
    assert dyn["torques_with_gradient_us_per_sample"] > 0
    # the machine's own loops: time figures (a ratio under load is taken of each), no ikbench code in them
    assert set(figures["machine"]) == {"python_loop_s", "numpy_tan_s"}
    assert all(v > 0 for v in figures["machine"].values())


def test_version_has_one_source():
    """ikbench.__version__ is the installed package's version, which pyproject.toml sets."""
    import tomllib
    from importlib import metadata

    import ikbench

    assert ikbench.__version__ == metadata.version("ikbench")
    pyproject = Path(__file__).parent.parent / "pyproject.toml"
    if pyproject.is_file():  # a clone (CI); an installed sdist has it too
        assert tomllib.loads(pyproject.read_text())["project"]["version"] == ikbench.__version__


@pytest.mark.slow  # a few seconds: the fast subset keeps its margin under 60 s on a loaded machine
def test_the_readme_python_examples_run_as_written(tmp_path):
    """Every ```python block of the README, in order, in one fresh interpreter (in a scratch folder)."""
    import re

    readme = (Path(__file__).parent.parent / "README.md").read_text()
    code = "\n".join(re.findall(r"```python\n(.*?)```", readme, flags=re.S))
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "('cga', 'poly', 'nsga2', 'cmaes', 'random')" in out.stdout
    assert (tmp_path / "runs" / "from-python" / "run.mcap").is_file()


def test_bench_keeps_each_time_figure_best_over_its_rounds_and_under_load_as_a_ratio():
    from ikbench.bench import best_of, load_ratios

    rounds = [
        {"a_s": 2.0, "n": {"b_us_per_x": 5.0, "workers": 2}, "energy": 1.5},
        {"a_s": 1.0, "n": {"b_us_per_x": 7.0, "workers": 3}, "energy": 9.0},
    ]
    best = best_of(rounds)
    assert best == {"a_s": 1.0, "n": {"b_us_per_x": 5.0, "workers": 2}, "energy": 1.5}  # other figures: round 1
    assert load_ratios(best, {"a_s": 1.5, "n": {"b_us_per_x": 10.0}}) == {"a_s": 1.5, "n": {"b_us_per_x": 2.0}}
