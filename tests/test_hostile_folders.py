"""Hostile suite folders and records (issue 35): links, FIFOs and devices planted where a command reads or
writes, records that are not ours, a folder moved elsewhere, a stop in the middle of a run. Each is refused
in one line, naming the path, and nothing the command did not create is written, truncated or deleted."""

import json
import os
import shutil
import signal

import pytest

from ikbench.console import Stop
from ikbench.errors import InputError
from ikbench.evaluation import Evaluations, Interrupted
from ikbench.files import LOCK_NAME
from ikbench.runlog import recover
from ikbench.suite import instance
from ikbench.suite.experiment import TRACE_NAME, cell_dir, read_records, run_cell, suite_run
from ikbench.suite.leaderboard import report
from ikbench.suite.peers import PEERS

TINY = {"instances": ["0"], "seeds": [0], "budget": 12, "workers": 1}


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """A complete one-run suite folder (the random peer, 12 evaluations), copied by each test that changes it."""
    out = tmp_path_factory.mktemp("suite") / "done"
    suite_run(["random"], out, **TINY)
    return out


def _copy(done, tmp_path):
    return shutil.copytree(done, tmp_path / "copy", symlinks=True)


def _victim(tmp_path):
    victim = tmp_path / "elsewhere"
    victim.mkdir()
    (victim / "keep.txt").write_text("mine")
    return victim


def test_an_algorithm_folder_that_is_a_link_is_refused_and_its_target_kept(tmp_path):
    victim = _victim(tmp_path)
    out = tmp_path / "out"
    (out / "runs").mkdir(parents=True)
    (out / "runs" / "random").symlink_to(victim)
    (victim / "ikb-phys-1").mkdir()
    leftover = cell_dir(out, "random", "ikb-phys-1/00", 0)  # through the link: would be replaced
    (victim / leftover.name).mkdir()
    (victim / leftover.name / "keep.txt").write_text("mine")
    with pytest.raises(InputError, match="is a symbolic link"):
        suite_run(["random"], out, **TINY)
    assert (victim / "keep.txt").read_text() == "mine" and (victim / leftover.name / "keep.txt").exists()


def test_a_lock_that_is_a_link_is_refused_and_its_target_not_truncated(tmp_path):
    victim = _victim(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_NAME).symlink_to(victim / "keep.txt")
    with pytest.raises(InputError, match="symbolic link"):
        suite_run(["random"], out, **TINY)
    assert (victim / "keep.txt").read_text() == "mine"


@pytest.mark.parametrize("plant", ["fifo", "dev-zero", "link-out"])
def test_a_planted_trace_is_refused_by_run_and_report_without_blocking(done, tmp_path, plant):
    out = _copy(done, tmp_path)
    trace = cell_dir(out, "random", "ikb-phys-1/00", 0) / TRACE_NAME
    trace.unlink()
    if plant == "fifo":
        os.mkfifo(trace)
    elif plant == "dev-zero":
        trace.symlink_to("/dev/zero")
    else:
        trace.symlink_to(_victim(tmp_path) / "keep.txt")
    for call in (lambda: suite_run(["random"], out, **TINY), lambda: report(out, list(PEERS))):
        with pytest.raises(InputError, match=r"trace record .* (not a regular file|symbolic link)"):
            call()


@pytest.mark.parametrize(
    ("record", "message"),
    [
        ([1, 2, 3], "the message: .* is not of type 'object'"),
        ({"name": "another tool's results"}, "'suite' is a required property"),
        ({"algorithm": "evil"}, "algorithm 'evil' is none of the suite's"),
        ({"trace": "fast"}, "trace: 'fast' is not of type 'array'"),
        ({"budget": "12"}, "budget: '12' is not of type 'integer'"),
        ({"budget": 10**15}, "budget: .* is greater than the maximum"),
        ({"trace": [[3, -1.0]]}, "trace/0/1: -1.0 is less than the minimum of 0"),
        ({"trace": [[13, 50.0]]}, "evaluations must rise within the budget of 12"),
        ({"instance": "ikb-phys-1/99"}, "no instance 'ikb-phys-1/99'"),
    ],
)
def test_a_record_that_is_not_ours_is_refused_by_report_naming_the_file(done, tmp_path, record, message):
    out = _copy(done, tmp_path)
    path = cell_dir(out, "random", "ikb-phys-1/00", 0) / TRACE_NAME
    ours = json.loads(path.read_text())
    path.write_text(json.dumps(record if isinstance(record, list) or "name" in record else {**ours, **record}))
    with pytest.raises(InputError, match=message) as refused:
        report(out, list(PEERS))
    assert str(path) in str(refused.value) or "instance" in message


def test_a_results_folder_can_be_moved_and_still_reports(done, tmp_path):
    moved = _copy(done, tmp_path)
    (record,) = read_records(moved)
    assert record["log"] == str(cell_dir(moved, "random", "ikb-phys-1/00", 0) / "run.mcap")
    assert json.loads((cell_dir(moved, "random", "ikb-phys-1/00", 0) / TRACE_NAME).read_text())["log"] == "run.mcap"
    assert report(moved, list(PEERS))["runs"] == 1


def test_a_report_figure_that_is_a_link_is_refused_and_its_target_kept(done, tmp_path):
    out = _copy(done, tmp_path)
    victim = _victim(tmp_path)
    (out / "ecdf.png").unlink(missing_ok=True)
    (out / "ecdf.png").symlink_to(victim / "keep.txt")
    with pytest.raises(InputError, match=r"ecdf\.png is a symbolic link"):
        report(out, list(PEERS))
    assert (victim / "keep.txt").read_text() == "mine"


def test_recover_never_writes_through_a_planted_temporary_name(done, tmp_path):
    log = tmp_path / "p.mcap"
    shutil.copy(cell_dir(done, "random", "ikb-phys-1/00", 0) / "run.mcap", log)
    size = log.stat().st_size
    (tmp_path / ".p.recovered.mcap.partial").symlink_to(log)  # the name an earlier recover used
    recover(log, tmp_path / "p.recovered.mcap")
    assert log.stat().st_size == size and (tmp_path / "p.recovered.mcap").stat().st_size > 0


def test_a_stopped_run_ends_between_batches_and_leaves_no_trace(tmp_path):
    calls = []

    def stop() -> bool:
        calls.append(1)
        return len(calls) > 3  # the fourth batch is refused

    folder = tmp_path / "cell"
    assert run_cell("random", "ikb-phys-1/00", 0, 5000, str(folder), stop) is None
    assert not (folder / TRACE_NAME).exists()  # run again on a resume
    counter = Evaluations(100)
    counter.interrupt = lambda: True
    with pytest.raises(Interrupted):
        counter.claim(1)
    assert counter.spent == 0 and counter.interrupted


def test_an_interrupted_instance_refuses_every_later_batch():
    inst = instance("0", budget=100)
    inst.counter.interrupt = lambda: True
    with pytest.raises(Interrupted):
        inst(inst.x0)
    assert inst.evaluations == 0


def test_a_second_signal_stops_at_once():
    with Stop() as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.stop and stop.signum == signal.SIGTERM
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)


@pytest.mark.slow
@pytest.mark.parametrize("workers", ["1", "2"])
def test_sigterm_stops_a_long_suite_run_between_batches(tmp_path, workers):
    """A run of 10,000,000 evaluations stops within seconds of SIGTERM, in this process or in a worker, exits
    143 and leaves no trace (the run is resumed, from the start, next time)."""
    import time

    from commands import start

    out = tmp_path / "long"
    proc = start(
        *("suite", "run", "random", "--instances", "0", "--seeds", "0", "--budget", "10000000"),
        *("--workers", workers, "--out", str(out)),
    )
    deadline = time.monotonic() + 60
    while not (out / LOCK_NAME).exists() or not (out / LOCK_NAME).read_text():
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.stderr else ""
        time.sleep(0.05)
    time.sleep(1.0)  # inside the run by now
    signalled = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 143, err
    assert time.monotonic() - signalled < 10
    assert not list(out.glob(f"runs/*/*/{TRACE_NAME}"))


@pytest.mark.slow
def test_evolve_never_writes_a_figure_through_a_planted_link(tmp_path):
    from commands import cli

    victim = _victim(tmp_path)
    out = tmp_path / "run"
    out.mkdir()
    (out / "convergence.png").symlink_to(victim / "keep.txt")
    done = cli("evolve", "--population", "10", "--generations", "1", "--samples", "6", "--out", str(out))
    assert done.returncode == 2 and "convergence.png is a symbolic link" in done.stderr
    assert (victim / "keep.txt").read_text() == "mine" and (out / "convergence.png").is_symlink()
