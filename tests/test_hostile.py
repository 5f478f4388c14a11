"""Hostile but realistic use, through the real command line: every bad input is refused with exit 2,
a message naming the value and no traceback; races, signals and kills never corrupt or mix results."""

import contextlib
import csv
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from commands import cli, start

from ikbench.config import CONFIG_SCHEMA
from ikbench.errors import InputError
from ikbench.runlog import McapLog, read_run

pytestmark = pytest.mark.slow  # the command line under hostile use: a subprocess a case

TINY = ["--population", "12", "--generations", "2", "--samples", "6"]
GRID = """
[base]
algorithm = "cga"
population = 16
generations = {generations}
samples = 6
starts = 2

[axes]
lambda = [0.1, 0.01]
pmc = [0.2, 0.1]

[run]
seeds = [1, 2]
"""


def refused(out: subprocess.CompletedProcess, *words: str) -> None:
    assert out.returncode == 2, (out.returncode, out.stderr[-2000:])
    assert "Traceback" not in out.stderr, out.stderr
    for w in words:
        assert w in out.stderr, (w, out.stderr)


# -- item 6: file-system errors --------------------------------------------------------------


def test_config_naming_a_folder_or_a_missing_file(tmp_path):
    refused(cli("evolve", "--config", str(tmp_path)), "is a folder")
    refused(cli("evolve", "--config", str(tmp_path / "nope.toml")), "not found")
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe not utf-8 \x00")
    refused(cli("evolve", "--config", str(bad)), "not UTF-8 text")


@pytest.mark.parametrize("kind", ["file", "under-file", "dev-null", "empty", "read-only-fs"])
def test_out_that_cannot_be_a_folder(tmp_path, kind):
    a_file = tmp_path / "a_file"
    a_file.write_text("keep me")
    out = {
        "file": str(a_file),
        "under-file": str(a_file / "run"),
        "dev-null": "/dev/null",
        "empty": "",
        "read-only-fs": "/proc/ikbench-run",
    }[kind]
    result = cli("evolve", *TINY, "--out", out)
    refused(result, "--out")
    assert a_file.read_text() == "keep me"  # nothing already written is lost


def test_validate_and_plot_out_naming_a_file(tmp_path):
    run = tmp_path / "r"
    assert cli("evolve", *TINY, "--out", str(run)).returncode == 0
    target = tmp_path / "f"
    target.write_text("x")
    refused(cli("validate", str(run / "run.mcap"), "--out", str(target)), "is a file, not a folder")
    refused(cli("plot", str(run / "run.mcap"), "--out", str(target)), "is a file, not a folder")
    refused(cli("validate", str(run)), "MCAP log file " + str(run) + " is a folder, not a file")
    assert target.read_text() == "x"


# -- item 7, 8: sizes and numbers -------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--population", "10000000"], ["population must be <= 100000"]),
        (["--duration", "1e6"], ["duration must be in [0.01, 60] s"]),
        (["--population", "100000", "--samples", "1000", "--quadrature", "16"], ["GiB of memory", "population 100000"]),
        (["--fitness", "correntropy", "--sigma-energy", "1e200"], ["sigma_energy must be in"]),
        (["--seed", "12345678901234567890123"], ["seed must be a whole number in [0, 18446744073709551615]"]),
        (["--start", "90", "-inf", "0", "0"], ["start[1] must be finite"]),
        (["--quadrature", "99"], ["quadrature must be 0"]),
        (["--boundary", "loose"], ["invalid choice: 'loose'"]),
    ],
)
def test_bad_values_are_refused_up_front(tmp_path, args, words):
    result = cli("evolve", *args, "--out", str(tmp_path / "o"))
    refused(result, *words)
    assert not (tmp_path / "o" / "run.mcap").exists()  # refused before a log was started


def test_a_grid_with_a_huge_population_is_refused(tmp_path):
    grid = tmp_path / "g.toml"
    text = GRID.format(generations=2).replace("population = 16\n", "")
    grid.write_text(text.replace("lambda = [0.1, 0.01]", "population = [30, 1e10]"))
    refused(cli("sweep", str(grid), "--out", str(tmp_path / "o")), "population must be <= 100000")
    assert not (tmp_path / "o").exists()


def test_negative_numbers_in_exponent_form_are_numbers(tmp_path):
    result = cli("evolve", *TINY, "--start", "90", "-3e1", "30", "-2.0e1", "--out", str(tmp_path / "o"), "--json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["status"] == "completed"
    assert read_run(tmp_path / "o" / "run.mcap").config["start"] == [90.0, -30.0, 30.0, -20.0]


# -- item 9: foreign logs -----------------------------------------------------------------------


def test_plot_and_validate_of_a_log_whose_model_is_not_the_arm(tmp_path):
    path = tmp_path / "run.mcap"
    xml = "<mujoco><worldbody><body><geom size='1'/></body></worldbody></mujoco>"
    log = McapLog(path, xml, schemas={"ikbench.RunConfig": CONFIG_SCHEMA})
    log.write("/ikbench/config", "ikbench.RunConfig", {"algorithm": "cga", "samples": 6, "target": [1, 1, 2]})
    log.close()
    refused(cli("plot", str(path)), "attached model cannot be used")
    refused(cli("validate", str(path)))


# -- item 2: races -------------------------------------------------------------------------------


def test_simultaneous_runs_into_one_out_exactly_one_wins(tmp_path):
    out = tmp_path / "same"
    procs = [start("evolve", *TINY, "--seed", "3", "--out", str(out)) for _ in range(6)]
    results = [(p.wait(timeout=240), p.stderr.read()) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2, 2, 2, 2, 2], results
    for code, err in results:
        assert "Traceback" not in err
        if code == 2:
            assert "already exists" in err
    run = read_run(out / "run.mcap")  # the winner's log is whole
    assert run.status == "completed" and not run.contents.truncated


# -- item 3, 10: signals ---------------------------------------------------------------------------


def _wait_for(path: Path, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.02)


def _generations_so_far(path: Path) -> list:
    """The generation records a running run has flushed (none while its header is still being written)."""
    try:
        return read_run(path).generations
    except InputError:
        return []


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_finishes_the_generation_and_closes_the_log_as_interrupted(tmp_path, sig, code):
    out = tmp_path / "r"
    proc = start("evolve", "--population", "200", "--generations", "100000", "--samples", "10", "--out", str(out))
    try:
        _wait_for(out / "run.mcap")
        deadline = time.monotonic() + 60.0
        while len(_generations_so_far(out / "run.mcap")) < 3:  # some generations on disk (a loaded machine is slow)
            assert time.monotonic() < deadline, "no generation was logged"
            time.sleep(0.1)
    except BaseException:
        proc.kill()  # a run of 100,000 generations is not left behind
        raise
    proc.send_signal(sig)
    assert proc.wait(timeout=120) == code
    assert "Traceback" not in proc.stderr.read()
    run = read_run(out / "run.mcap")
    assert not run.contents.truncated  # a complete file: summary, footer
    assert run.status == "interrupted" and 0 < run.result["generations"] < 100000


def test_ctrl_c_during_start_up_leaves_no_traceback(tmp_path):
    for delay in (0.15, 0.3, 0.6, 0.9):
        proc = start("evolve", *TINY, "--out", str(tmp_path / f"r{delay}"))
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=60)
        err = proc.stderr.read()
        assert "Traceback" not in err, err
        assert code in (130, -signal.SIGINT, 0), code  # 0: it had already finished


# -- item 4 and the fault test: sweeps stopped and killed, then resumed -----------------------------


def _children(pid: int) -> set[int]:
    out = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError):
            out |= {int(c) for c in (task / "children").read_text().split()}
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().split()[2] != "Z"


def _rows(path: Path) -> list[tuple]:
    with path.open() as f:
        return sorted((r["lambda"], r["pmc"], r["seed"], r["error"], r["torque_rms"]) for r in csv.DictReader(f))


@pytest.fixture(scope="module")
def clean_sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("clean")
    grid = root / "g.toml"
    # runs of about a second each, so that a signal lands while some are queued
    grid.write_text(GRID.format(generations=800).replace("population = 16", "population = 60"))
    out = cli("sweep", str(grid), "--workers", "2", "--out", str(root / "out"), "--json")
    assert out.returncode == 0, out.stderr
    return grid, _rows(root / "out" / "summary.csv")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_a_sweep_stopped_at_a_random_moment_resumes_to_the_clean_numbers(clean_sweep, tmp_path, sig):
    grid, clean = clean_sweep
    out = tmp_path / "out"
    proc = start("sweep", str(grid), "--workers", "2", "--out", str(out), "--json")
    workers: set[int] = set()
    # a random moment while runs are under way: after the second run's log appeared (seeded delays)
    while len(list(out.glob("*/run.mcap"))) < 2 and proc.poll() is None:
        workers |= _children(proc.pid)
        time.sleep(0.02)
    time.sleep(random.Random(int(sig)).uniform(0.0, 0.3))
    workers |= _children(proc.pid)
    proc.send_signal(sig)
    code = proc.wait(timeout=180)
    if sig != signal.SIGKILL:
        assert code == 128 + int(sig), code
        assert "Traceback" not in proc.stderr.read()
        stopped = json.loads(proc.stdout.read())
        assert stopped["status"] == "interrupted" and stopped["runs"] < 8  # what completed, summarised
        with (out / "summary.csv").open() as f:
            assert len(list(csv.DictReader(f))) == stopped["runs"]
    else:
        assert code == -signal.SIGKILL
    assert workers, "the sweep had no worker processes yet"
    deadline = time.monotonic() + 15
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "worker processes outlived the sweep"
    again = cli("sweep", str(grid), "--workers", "2", "--out", str(out), "--json")
    assert again.returncode == 0, again.stderr
    assert _rows(out / "summary.csv") == clean  # same numbers, no duplicate or stale rows


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_optimize_on_worker_processes_stops_cleanly(tmp_path, sig):
    """A signal while the reference optimiser's workers refine: an interrupted but valid run
    (or, killed, no worker left behind)."""
    out = tmp_path / "opt"
    proc = start(
        "optimize", "--boundary", "rest", "--energy", "torque-rms", "--workers", "2", "--out", str(out), "--json"
    )
    workers: set[int] = set()
    deadline = time.monotonic() + 60
    while len(workers) < 2 and proc.poll() is None and time.monotonic() < deadline:
        workers |= _children(proc.pid)
        time.sleep(0.02)
    time.sleep(0.3)
    proc.send_signal(sig)
    code = proc.wait(timeout=120)
    assert len(workers) >= 2, "the optimiser had no worker processes"
    if sig == signal.SIGINT:
        assert code == 130, (code, proc.stderr.read()[-2000:])
        assert "Traceback" not in proc.stderr.read()
        summary = json.loads(proc.stdout.read())
        assert summary["status"] == "interrupted" and summary["error"] <= 1e-12  # the best so far reaches
        assert read_run(out / "run.mcap").status == "interrupted"
    else:
        assert code == -signal.SIGKILL
    deadline = time.monotonic() + 15
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "worker processes outlived the optimiser"
