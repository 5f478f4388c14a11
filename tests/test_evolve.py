"""ikbench evolve end to end: the run log, reproducibility, bad input, Ctrl-C, figures."""

import itertools
import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from commands import cli, start

from ikbench.config import make_config
from ikbench.run import evolve
from ikbench.runlog import read_log, read_run, sampled
from ikbench.trajectory import trajectory_from_dict

SMALL = {"population": 30, "generations": 4, "samples": 10}
CHANNELS = {
    "/ikbench/config",
    "/ikbench/generation",
    "/ikbench/best",
    "/ikbench/result",
    "/plan/tf",
    "/plan/tf_static",
    "/plan/scene",
    "/plan/joint_states",
    "/robot_description",
    "/log",
}
# Every field of evolve's summary, in its order (the --json object keeps all of them, in this order)
SUMMARY_KEYS = (
    "status",
    "algorithm",
    "fitness",
    "energy",
    "boundary",
    "quadrature",
    "seed",
    "target",
    "effector",
    "error",
    "distance_mm",
    "simple_energy",
    "torque_rms",
    "torque_rms_dense",
    "fitness_value",
    "log",
    "foxglove_layout",
    "generations",
    "evaluations",
    "polish_evaluations",
    "elapsed_s",
    "stop",
)
JS_CHECK = Path(__file__).parent / "js" / "check_mcap.mjs"


@pytest.mark.parametrize("algorithm", ["cga", "poly"])
@pytest.mark.parametrize("energy", ["simple", "torque-rms"])
def test_log_has_every_channel_and_the_result_matches_the_summary(arm, tmp_path, algorithm, energy):
    cfg = make_config({**SMALL, "algorithm": algorithm, "energy": energy, "seed": 3}, arm)
    summary = evolve(cfg, tmp_path / "run", arm, figures=False)
    run = read_run(summary["log"])
    assert set(run.contents.messages) >= CHANNELS
    assert run.contents.schemas["/plan/tf"] == run.contents.schemas["/plan/tf_static"] == "foxglove.FrameTransforms"
    assert run.contents.schemas["/plan/scene"] == "foxglove.SceneUpdate"
    assert run.metadata["ikbench.mujoco"] and run.metadata["ikbench.python"]
    assert run.model_xml == arm.xml
    assert run.config["algorithm"] == algorithm and run.config["generations"] == 4
    assert len(run.generations) == len(run.bests) == 5  # the initial population and 4 generations
    assert [g["index"] for g in run.generations] == list(range(5))
    assert run.generations[-1]["evaluations"] == summary["evaluations"] == 5 * 30
    result = run.result
    for key in SUMMARY_KEYS:
        assert result[key] == summary[key], key
    assert summary["status"] == "completed"
    # the logged samples are the logged representation's, and the figures follow from them
    traj = trajectory_from_dict(result["representation"])
    t, q_logged, qd_logged, qdd_logged = sampled(result, cfg.problem.samples)
    q, qd, qdd = traj.evaluate(t)
    np.testing.assert_allclose(q, q_logged, atol=1e-12)
    np.testing.assert_allclose(qd, qd_logged, atol=1e-9)
    np.testing.assert_allclose(qdd, qdd_logged, atol=1e-7)
    torque = np.asarray([s["torque"] for s in result["samples"]])
    np.testing.assert_allclose(torque, arm.torques(q_logged, qd_logged, qdd_logged), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(arm.effector(q[-1]), summary["effector"], atol=1e-12)
    assert summary["error"] == pytest.approx(float(((arm.effector(q[-1]) - cfg.problem.target) ** 2).sum()))
    assert summary["torque_rms"] == pytest.approx(float(arm.torque_rms(q, qd, qdd)), rel=1e-9)
    assert summary["simple_energy"] == pytest.approx(float(arm.simple_energy(q, qd)), rel=1e-9)
    assert summary["distance_mm"] == pytest.approx(np.sqrt(summary["error"]) * 1000)
    # playback (the /plan/tf after the search): the links move, the effector is a fixed frame on the last
    search_end = max(run.contents.log_times["/ikbench/result"])
    moving, times = run.contents.messages["/plan/tf"], run.contents.log_times["/plan/tf"]
    tf = [m for m, t in zip(moving, times, strict=True) if t > search_end]
    assert len(tf) == 101
    assert {t.child_frame_id for t in tf[-1].transforms} == {"link1", "link2", "link3", "link4"}
    (fixed,) = run.contents.messages["/plan/tf_static"]
    assert [(t.parent_frame_id, t.child_frame_id) for t in fixed.transforms] == [("link4", "effector")]
    joints = run.contents.messages["/plan/joint_states"]
    assert len(joints) == 101 and [j.name for j in joints[-1].joints] == ["joint1", "joint2", "joint3", "joint4"]
    np.testing.assert_allclose([j.position for j in joints[-1].joints], q[-1], atol=1e-12)


def test_elitism_never_loses_the_best(arm, tmp_path):
    cfg = make_config({**SMALL, "generations": 15, "seed": 5}, arm)
    run = read_run(evolve(cfg, tmp_path / "r", arm, figures=False)["log"])
    best = [g["best_fitness"] for g in run.generations]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(best))  # mse is minimised
    assert best[-1] < best[0]


def _comparable(path: Path) -> dict:
    log = read_log(path)
    drop = {"elapsed_s", "log"}
    out = {}
    for topic, msgs in log.messages.items():
        out[topic] = [
            {k: v for k, v in m.items() if k not in drop} if topic.startswith("/ikbench") else None for m in msgs
        ]
    return out


def test_same_seed_same_log_and_another_seed_differs(arm, tmp_path):
    runs = []
    for name, seed in (("a", 7), ("b", 7), ("c", 8)):
        cfg = make_config({**SMALL, "algorithm": "poly", "seed": seed}, arm)
        runs.append(_comparable(Path(evolve(cfg, tmp_path / name, arm, figures=False)["log"])))
    assert runs[0] == runs[1]
    assert runs[0]["/ikbench/result"] != runs[2]["/ikbench/result"]


@pytest.mark.slow
def test_cli_json_prints_one_object_and_figures_are_drawn(tmp_path):
    out = cli(
        "evolve", "--population", "20", "--generations", "3", "--samples", "8", "--out", str(tmp_path / "run"), "--json"
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    for key in (*SUMMARY_KEYS, "elapsed_s", "log"):
        assert key in summary
    for name in ("joints.png", "arm.png", "convergence.png"):
        assert (tmp_path / "run" / name).stat().st_size > 10_000
    # plot redraws them from the log alone
    (tmp_path / "again").mkdir()
    shutil.copy(summary["log"], tmp_path / "again" / "run.mcap")
    redraw = cli("plot", str(tmp_path / "again" / "run.mcap"))
    assert redraw.returncode == 0, redraw.stderr
    assert (tmp_path / "again" / "convergence.png").is_file()


@pytest.mark.slow
def test_config_file_and_flags(tmp_path):
    (tmp_path / "c.toml").write_text(
        'algorithm = "poly"\npopulation = 20\ngenerations = 2\nsigma_energy = 50\nsamples = 6\nlambda = 0.2\n'
    )
    out = cli("evolve", "--config", str(tmp_path / "c.toml"), "--lambda", "0.3", "--out", str(tmp_path / "r"), "--json")
    assert out.returncode == 0, out.stderr
    config = read_run(json.loads(out.stdout)["log"]).config
    assert config["algorithm"] == "poly" and config["sigma_energy"] == 50 and config["lambda"] == 0.3


@pytest.mark.slow
@pytest.mark.parametrize(
    ("args", "toml", "message"),
    [
        (["--target", "3", "3", "3"], None, "target"),
        (["--target", "0", "0.5", "-1.5"], None, "below the foot"),
        (["--lambda", "0"], None, "lambda must be in (0, 1)"),
        (["--lambda", "1.5"], None, "lambda"),
        (["--pci", "1.2"], None, "pci"),
        (["--pmc", "-0.1"], None, "pmc"),
        (["--population", "1"], None, "population must be >= 2"),
        (["--generations", "0"], None, "generations must be >= 1"),
        (["--samples", "3"], None, "samples must be in [4, 1000]"),
        (["--start", "0", "100", "0", "0"], None, "start angle 2 = 100"),
        (["--lambda", "nan"], None, "lambda must be finite"),
        (["--target", "inf", "0", "0"], None, "finite"),
        ([], "populaton = 30\n", "unknown setting(s) 'populaton'"),
        ([], "population = 'many'\n", "population must be a number"),
        ([], "not toml = = =\n", "not valid TOML"),
        (["--algorithm", "bogus"], None, "invalid choice"),
    ],
)
def test_bad_input_exits_2_with_a_clear_message(tmp_path, args, toml, message):
    extra = []
    if toml is not None:
        (tmp_path / "bad.toml").write_text(toml)
        extra = ["--config", str(tmp_path / "bad.toml")]
    out = cli("evolve", *args, *extra, "--out", str(tmp_path / "r"))
    assert out.returncode == 2
    assert message in out.stderr
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "r").exists()  # checked before any work


def test_an_existing_run_is_not_overwritten(arm, tmp_path):
    cfg = make_config(SMALL, arm)
    log = Path(evolve(cfg, tmp_path / "r", arm, figures=False)["log"])
    before = log.read_bytes()
    out = cli("evolve", "--population", "20", "--generations", "2", "--out", str(tmp_path / "r"))
    assert out.returncode == 2 and "already exists" in out.stderr
    assert log.read_bytes() == before


@pytest.mark.slow
def test_sigint_leaves_a_readable_interrupted_log(tmp_path):
    log = tmp_path / "r" / "run.mcap"
    proc = start(
        "evolve",
        "--population",
        "50",
        "--generations",
        "100000",
        "--out",
        str(tmp_path / "r"),
        "--json",
    )
    deadline = time.time() + 60
    while time.time() < deadline and (not log.exists() or log.stat().st_size < 100_000):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    summary = json.loads(stdout)
    assert summary["status"] == "interrupted"
    run = read_run(log)
    assert run.status == "interrupted"
    assert 0 < run.result["generations"] < 100000
    assert len(run.generations) == run.result["generations"] + 1
    assert run.result["error"] == summary["error"]


@pytest.mark.skipif(
    shutil.which("node") is None or not (JS_CHECK.parent / "node_modules").is_dir(),
    reason="needs node and `npm install` in tests/js (.ci/run does it)",
)
def test_foxglove_reader_opens_the_log(arm, tmp_path):
    log = evolve(make_config(SMALL, arm), tmp_path / "r", arm, figures=False)["log"]
    out = subprocess.run(["node", str(JS_CHECK), log], capture_output=True, text=True, env={**os.environ})
    assert out.returncode == 0, out.stderr
    digest = json.loads(out.stdout)
    assert digest["chunks"] > 1 and digest["compression"] == ["zstd"]
    assert set(digest["topics"]) >= CHANNELS
    ours = read_log(log)
    for topic, entry in digest["topics"].items():
        # every channel yields all its messages through the index, as the statistics say
        assert entry["count"] == entry["statisticsCount"] == len(ours.messages[topic]) > 0, topic
    for topic, schema in (
        ("/plan/tf", "foxglove.FrameTransforms"),
        ("/plan/tf_static", "foxglove.FrameTransforms"),
        ("/plan/scene", "foxglove.SceneUpdate"),
        ("/plan/joint_states", "foxglove.JointStates"),
        ("/log", "foxglove.Log"),
    ):
        assert digest["topics"][topic]["schema"] == schema
        assert digest["topics"][topic]["schemaEncoding"] == digest["topics"][topic]["messageEncoding"] == "protobuf"
    assert digest["topics"]["/ikbench/result"]["messageEncoding"] == "json"
    assert digest["topics"]["/ikbench/result"]["last"]["status"] == "completed"
    assert digest["schemaIssues"] == []
    assert [a["name"] for a in digest["attachments"]] == ["models/arm4dof.xml"]


def test_other_users_of_random_do_not_change_a_run(arm):
    import random

    from ikbench.evaluation import Observer
    from ikbench.run import search

    cfg = make_config({**SMALL, "seed": 11}, arm)

    class Noisy(Observer):
        def generation(self, record, best) -> None:
            random.random()  # something else draws from `random` every generation

    quiet = search(cfg, arm)
    noisy = search(cfg, arm, [Noisy()])
    np.testing.assert_array_equal(quiet.best.q, noisy.best.q)
