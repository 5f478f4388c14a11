"""ikbench validate: MuJoCo replays the winner; the check passes on real runs and fails on doctored ones."""

import json
import time
from pathlib import Path

import numpy as np
import pytest
from commands import cli

from ikbench.config import CONFIG_SCHEMA, make_config
from ikbench.run import evolve
from ikbench.runlog import MODEL_ATTACHMENT, McapLog, read_log, read_run
from ikbench.validate import validate

SMALL = {"population": 30, "generations": 5, "samples": 10}

RUN_SCHEMAS = {"ikbench.RunConfig": CONFIG_SCHEMA}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from ikbench import Arm

    arm = Arm.load()
    root = tmp_path_factory.mktemp("runs")
    out = {}
    for algorithm in ("cga", "poly"):
        for energy in ("simple", "torque-rms"):
            cfg = make_config({**SMALL, "algorithm": algorithm, "energy": energy, "seed": 2}, arm)
            out[algorithm, energy] = Path(evolve(cfg, root / f"{algorithm}-{energy}", arm, figures=False)["log"])
    return out


@pytest.mark.parametrize("algorithm", ["cga", "poly"])
@pytest.mark.parametrize("energy", ["simple", "torque-rms"])
def test_real_runs_pass_and_the_simulation_tracks_the_plan(runs, tmp_path, algorithm, energy):
    summary = validate(runs[algorithm, energy], tmp_path, figures=False)
    assert summary["passed"]
    assert summary["relative_difference"] <= 1e-9
    assert summary["max_abs_torque_difference"] <= 1e-9 * max(summary["torque_rms_mujoco"], 1)
    assert summary["final_distance_to_plan_mm"] < 1.0
    assert summary["tracking_rms_deg"] < 0.1
    assert 0 <= summary["feedback_share"] < 0.05
    assert summary["open_loop_final_distance_mm"] >= 0
    assert np.isfinite(summary["discretization_gap_percent"])
    log = read_log(summary["log"])
    for topic in (
        "/validation/summary",
        "/validation/torques",
        "/sim/joint_states",
        "/sim/tf",
        "/sim/tf_static",
        "/sim/scene",
        "/log",
    ):
        assert topic in log.messages, topic
    assert len(log.messages["/validation/torques"]) == 10
    assert log.one("/validation/summary")["passed"] is True


def _doctor(src: Path, dst: Path, *, model_xml: str | None = None, result=None) -> Path:
    """Copy a run log, with another attached model and/or the result message changed by ``result``."""
    run = read_run(src)
    log = McapLog(dst, model_xml if model_xml is not None else run.model_xml, schemas=RUN_SCHEMAS)
    for topic, msgs in run.contents.messages.items():
        for msg, ns in zip(msgs, run.contents.log_times[topic], strict=True):
            if topic == "/ikbench/result" and result is not None:
                msg = result(msg)
            if run.contents.encodings[topic] == "protobuf":
                log.write_proto(topic, msg, ns)
            else:
                log.write(topic, run.contents.schemas[topic], msg, ns)
    log.close()
    return dst


def _heavier(xml: str) -> str:
    out = xml.replace(
        '<geom name="link3" fromto="0 0 0 1.0 0 0"/>', '<geom name="link3" fromto="0 0 0 1.0 0 0" mass="1.5"/>'
    )
    assert out != xml
    return out


@pytest.mark.slow
def test_a_log_whose_torque_rms_was_changed_by_one_percent_fails(runs, tmp_path):
    doctored = _doctor(
        runs["cga", "simple"], tmp_path / "run.mcap", result=lambda m: {**m, "torque_rms": m["torque_rms"] * 1.01}
    )
    out = cli("validate", str(doctored), "--json")
    assert out.returncode == 1, out.stderr
    summary = json.loads(out.stdout)
    assert not summary["passed"]
    assert summary["relative_difference"] == pytest.approx(0.01 / 1.0, rel=0.02)


@pytest.mark.slow
def test_a_log_whose_attached_model_has_a_heavier_link_fails(runs, tmp_path):
    src = runs["poly", "torque-rms"]
    doctored = _doctor(src, tmp_path / "run.mcap", model_xml=_heavier(read_run(src).model_xml))
    assert MODEL_ATTACHMENT in read_log(doctored).attachments
    out = cli("validate", str(doctored), "--json")
    assert out.returncode == 1, out.stderr
    assert json.loads(out.stdout)["relative_difference"] > 1e-3


def test_a_log_whose_attached_model_is_broken_exits_2(runs, tmp_path):
    _doctor(runs["cga", "simple"], tmp_path / "run.mcap", model_xml="<mujoco><worldbody><body></mujoco>")
    out = cli("validate", str(tmp_path / "run.mcap"))
    assert out.returncode == 2 and "attached model cannot be used" in out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.slow
def test_the_tolerance_option_is_honoured(runs, tmp_path):
    doctored = _doctor(
        runs["cga", "simple"], tmp_path / "run.mcap", result=lambda m: {**m, "torque_rms": m["torque_rms"] * 1.01}
    )
    assert cli("validate", str(doctored), "--tolerance", "0.05").returncode == 0


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["missing", "garbage", "empty", "foreign", "folder"])
def test_bad_files_exit_2(runs, tmp_path, kind):
    path = tmp_path / "x.mcap"
    if kind == "garbage":
        path.write_bytes(b"this is not an mcap file at all" * 10)
    elif kind == "folder":
        path.mkdir()
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "foreign":
        log = McapLog(path, "<mujoco/>")
        log.write("/other", "ikbench.Generation", {"x": 1})
        log.close()
        # and without the model attachment too: a plain MCAP with an unrelated channel
    out = cli("validate", str(path))
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    assert str(path) in out.stderr or "not found" in out.stderr


@pytest.mark.slow
@pytest.mark.parametrize("fraction", [0.35, 0.5, 0.62, 0.77, 0.9, 0.999])
def test_a_log_cut_off_by_a_crash_validates_its_best_so_far_and_says_truncated(runs, tmp_path, fraction):
    """A file cut at any byte after its first generation (kill -9, a full disk): exit 0 or 1, never 2."""
    data = runs["cga", "torque-rms"].read_bytes()
    path = tmp_path / "cut" / "run.mcap"
    path.parent.mkdir()
    path.write_bytes(data[: int(len(data) * fraction)])
    run = read_run(path)
    assert (run.contents.truncated and run.status == "truncated") or run.result is not None
    out = cli("validate", str(path), "--json")
    assert out.returncode in (0, 1), out.stderr
    assert "Traceback" not in out.stderr
    summary = json.loads(out.stdout)
    assert summary["run_status"] in ("truncated", "completed")
    assert summary["recovered"].startswith("truncated: recovered ")
    assert "up to generation" in summary["recovered"]
    plain = cli("validate", str(path))
    assert "truncated: recovered" in plain.stdout


def test_an_interrupted_run_validates_its_best_so_far_and_says_so(runs, tmp_path):
    _doctor(runs["cga", "simple"], tmp_path / "run.mcap", result=lambda m: {**m, "status": "interrupted"})
    summary = validate(tmp_path / "run.mcap", tmp_path, figures=False)
    assert summary["passed"] and summary["run_status"] == "interrupted"
    assert "best-so-far" in summary["validated"]


@pytest.mark.slow
def test_evolve_validate_and_figures_and_render(tmp_path):
    out = cli(
        "evolve",
        "--population",
        "20",
        "--generations",
        "3",
        "--samples",
        "8",
        "--out",
        str(tmp_path / "r"),
        "--validate",
        "--json",
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["validation"]["passed"]
    assert (tmp_path / "r" / "validation.mcap").is_file()
    assert (tmp_path / "r" / "torques.png").stat().st_size > 10_000
    assert (tmp_path / "r" / "tracking.png").stat().st_size > 10_000
    render = cli("validate", summary["log"], "--render", str(tmp_path / "move.gif"), "--out", str(tmp_path / "v"))
    if "OpenGL" in render.stderr or "EGL" in render.stderr:
        pytest.skip(f"no headless OpenGL here: {render.stderr[-300:]}")
    assert render.returncode == 0, render.stderr
    import imageio.v3 as iio

    frames = iio.imread(tmp_path / "move.gif")
    assert frames.shape[0] >= 20 and frames.shape[-1] == 3
    # the arm is drawn thick enough to see: first and last frames differ by several grey levels
    assert frames[0].std() > 0 and np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 2.0
    video = cli("validate", summary["log"], "--render", str(tmp_path / "move.mp4"), "--out", str(tmp_path / "v2"))
    assert video.returncode == 0, video.stderr
    import imageio.v2 as iio2

    with iio2.get_reader(tmp_path / "move.mp4") as reader:
        assert reader.count_frames() == len(frames) and reader.get_data(0).shape == frames[0].shape
    started = time.perf_counter()
    wrong = cli("validate", summary["log"], "--render", str(tmp_path / "x.avi"), "--out", str(tmp_path / "v3"))
    assert wrong.returncode == 2 and "must end in .gif or .mp4" in wrong.stderr
    assert not (tmp_path / "v3").exists()  # refused before any work
    assert time.perf_counter() - started < 30


@pytest.mark.slow
def test_a_render_streams_its_frames_so_memory_does_not_grow_with_the_motion(arm, tmp_path):
    """Frames go to ffmpeg as they are rendered: a motion of 8 s (200 frames, 0.9 MB each as arrays) peaks
    at no more Python-side memory than one of 0.5 s (13 frames), within a few frames' worth."""
    import tracemalloc

    from ikbench.render import render_motion

    try:
        render_motion(arm, np.array([0.0, 0.1]), np.zeros((2, 4)), np.array([0.3, 0.0, 0.3]), tmp_path / "a.gif")
    except Exception as exc:  # no headless OpenGL on this machine
        pytest.skip(f"no headless OpenGL here: {exc}")
    peaks = {}
    for seconds in (0.5, 8.0):
        t = np.linspace(0.0, seconds, 50)
        q = np.linspace(np.zeros(4), np.array([1.0, 0.5, -0.5, 0.3]), 50)
        tracemalloc.start()
        path = render_motion(arm, t, q, np.array([0.3, 0.0, 0.3]), tmp_path / f"m{seconds}.gif")
        peaks[seconds] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        import imageio.v3 as iio

        assert iio.imread(path).shape[0] == round(seconds * 25) + 1  # every frame is in the file
    assert peaks[8.0] - peaks[0.5] < 5 * 640 * 480 * 3  # 187 more frames held would be 170 MB
