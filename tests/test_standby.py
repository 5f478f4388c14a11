"""The standby process that draws a run's figures while the run searches (ikbench.standby.Standby)."""

import os
import time
from pathlib import Path

import pytest

from ikbench.config import make_config
from ikbench.errors import InputError
from ikbench.forking import forked
from ikbench.run import evolve
from ikbench.standby import Standby, plotting_standby

SMALL = {"population": 20, "generations": 3, "samples": 8, "seed": 2}


def test_the_standby_runs_the_task_in_its_own_process():
    with Standby(lambda: os.getpid) as standby:
        child = standby.run()
    assert child != os.getpid()  # done by the forked process, which has now exited
    assert standby.pid is None


def test_a_task_that_fails_in_the_standby_is_run_here_for_its_own_error():
    def load():
        from ikbench.inputs import checked_run

        return checked_run

    with Standby(load) as standby, pytest.raises(InputError, match="nothing-here"):
        standby.run("/nothing-here/run.mcap")


def test_an_unused_standby_is_ended_at_once_not_waited_for_while_it_imports(tmp_path, monkeypatch):
    """A refused run closes its standby unused: the process is killed then, even mid-import (here an import
    that would take a minute)."""
    (tmp_path / "slow_to_import.py").write_text("import time\ntime.sleep(60)\ndef task():\n    return 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    start = time.perf_counter()

    def load():
        import slow_to_import

        return slow_to_import.task

    with Standby(load) as standby:
        time.sleep(0.2)  # the standby is importing
    assert time.perf_counter() - start < 3.0 and standby.pid is None  # waiting would take 5 s, then kill


def test_a_forked_task_runs_beside_this_process_and_fails_over_to_it():
    child = forked(os.getpid)
    assert child() != os.getpid()
    here = os.getpid()

    def fails_there() -> int:  # raises in the child, so the waiting function runs it here
        if os.getpid() != here:
            raise RuntimeError("in the child")
        return 7

    assert forked(fails_there)() == 7


def test_figures_drawn_beside_the_run_on_two_processes_are_those_drawn_in_it(arm, tmp_path):
    from ikbench.plot import plot_run

    cfg = make_config(SMALL, arm)
    with plotting_standby() as painter:
        beside = evolve(cfg, tmp_path / "beside", arm, figures=painter)
    here = evolve(cfg, tmp_path / "here", arm, figures=False)
    assert [os.path.basename(p) for p in beside["figures"]] == ["joints.png", "arm.png", "convergence.png"]
    drawn = plot_run(tmp_path / "here" / "run.mcap")  # one process
    for a, b in zip(beside["figures"], drawn, strict=True):
        assert Path(a).read_bytes() == b.read_bytes()  # the same pixels from the same log
    assert here["torque_rms"] == beside["torque_rms"]


def test_the_drawing_process_imports_matplotlib_but_not_the_log_reader_nor_mujoco():
    """What the standby imports to draw (ikbench.plot, and ikbench.figures to unpickle what it is sent) leaves
    out the run log's reader, the trajectory (scipy) and MuJoCo: those are the writing process's."""
    import subprocess
    import sys

    code = "import sys, ikbench.plot, ikbench.figures; print(' '.join(sorted(sys.modules)))"
    loaded = set(
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    )
    assert "matplotlib.figure" in loaded
    assert not {"ikbench.runlog", "ikbench.trajectory", "mujoco", "scipy", "mcap"} & loaded


def test_four_figures_drawn_on_four_processes_are_those_drawn_on_one(arm, tmp_path):
    from ikbench.figures import run_figures
    from ikbench.plot import draw_figures
    from ikbench.runlog import read_run

    cfg = make_config({**SMALL, "algorithm": "nsga2"}, arm)
    evolve(cfg, tmp_path / "run", arm, figures=False)
    figures = run_figures(read_run(tmp_path / "run" / "run.mcap"))
    assert list(figures) == ["joints.png", "arm.png", "convergence.png", "front.png"]
    split = draw_figures(figures, tmp_path / "split", split=True)
    one = draw_figures(figures, tmp_path / "one")
    assert [p.name for p in split] == list(figures)
    for a, b in zip(split, one, strict=True):
        assert a.read_bytes() == b.read_bytes()


def test_the_summary_is_handed_on_while_the_figures_are_drawn_and_they_are_complete_on_return(arm, tmp_path):
    """``on_summary`` gets the finished summary (figure paths included) while the standby draws; evolve
    returns, or re-raises what the hook raised, only once every figure is written."""
    cfg = make_config(SMALL, arm)
    seen: list[dict] = []
    summary = evolve(cfg, tmp_path / "a", arm, on_summary=lambda s: seen.append(dict(s)))
    assert seen[0]["torque_rms"] == summary["torque_rms"] and seen[0]["figures"] == summary["figures"]
    assert all(Path(p).stat().st_size > 10_000 for p in summary["figures"])

    def fails(_: dict) -> None:
        raise RuntimeError("the hook failed")

    with pytest.raises(RuntimeError, match="the hook failed"):
        evolve(cfg, tmp_path / "b", arm, on_summary=fails)
    assert sorted(p.name for p in (tmp_path / "b").glob("*.png")) == ["arm.png", "convergence.png", "joints.png"]


def test_importing_turns_the_collector_off_and_back_as_it_was():
    """Imports run with the garbage collector off; after them it is as it was, on or off."""
    import gc

    from ikbench.standby import importing

    assert gc.isenabled()
    with importing():
        assert not gc.isenabled()
    assert gc.isenabled()
    gc.disable()
    try:
        with importing():
            assert not gc.isenabled()
        assert not gc.isenabled()  # a caller's own choice is kept
    finally:
        gc.enable()
    with pytest.raises(ImportError), importing():
        import ikbench_no_such_module  # noqa: F401
    assert gc.isenabled()  # and after a failed import
