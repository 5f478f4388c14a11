"""The run log as Foxglove and other MCAP readers see it: complete schemas, one timeline, recovery."""

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from commands import cli
from mcap.reader import make_reader

from ikbench.config import CONFIG_SCHEMA, SETTING_NAMES, SETTING_SCHEMAS, make_config
from ikbench.run import evolve, optimize_run
from ikbench.runlog import CHUNK_SIZE, MOTION_START_S, PLAN, SEARCH_SPAN_S, SIM, read_log, read_run
from ikbench.schemas import SCHEMAS as MESSAGE_SCHEMAS
from ikbench.validate import validate

SCHEMAS = {**MESSAGE_SCHEMAS, "ikbench.RunConfig": CONFIG_SCHEMA}  # every JSON channel's

SMALL = {"population": 30, "generations": 12, "samples": 10}


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    from ikbench import Arm

    arm = Arm.load()
    root = tmp_path_factory.mktemp("logs")
    run = Path(evolve(make_config({**SMALL, "boundary": "rest"}, arm), root / "ga", arm, figures=False)["log"])
    opt = optimize_run(
        make_config({"algorithm": "optimize", "samples": 8, "starts": 2, "energy": "torque-rms"}, arm),
        root / "opt",
        arm,
        figures=False,
    )
    return {
        "run": run,
        "optimize": Path(opt["log"]),
        "validation": Path(validate(run, root / "val", figures=False)["log"]),
    }


def _json_channels(path: Path):
    with path.open("rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.message_encoding == "json":
                yield channel.topic, schema, json.loads(message.data)


@pytest.mark.parametrize("which", ["run", "optimize", "validation"])
def test_every_json_message_validates_against_its_own_schema(logs, which):
    seen = set()
    for topic, schema, message in _json_channels(logs[which]):
        assert schema.encoding == "jsonschema"
        spec = json.loads(schema.data)
        assert spec == SCHEMAS[schema.name]  # the file carries the schema the code defines
        jsonschema.validate(message, spec, cls=jsonschema.Draft202012Validator)
        seen.add(topic)
    assert seen


def _walk(node: dict, where: str):
    yield where, node
    for key, child in node.get("properties", {}).items():
        yield from _walk(child, f"{where}.{key}")
    if "items" in node:
        yield from _walk(node["items"], f"{where}[]")


@pytest.mark.parametrize("name", sorted(SCHEMAS))
def test_schemas_are_complete_and_foxglove_parsable(name):
    """Every field typed and described, every object with properties, no array of arrays."""
    for where, node in _walk(SCHEMAS[name], name):
        assert "type" in node, where
        if where != name and not where.endswith("[]"):
            assert node.get("description"), where
        if node["type"] == "object":
            assert node.get("properties"), where
            assert set(node["required"]) <= set(node["properties"]), where
        if node["type"] == "array":
            assert node["items"]["type"] != "array", where


def test_every_setting_has_a_schema():
    assert set(SETTING_SCHEMAS) == set(SETTING_NAMES)


def test_one_timeline_from_the_runs_origin_search_by_progress_then_the_motion(logs):
    run = read_run(logs["run"])
    times, origin = run.contents.log_times, run.origin_ns
    span, motion = round(SEARCH_SPAN_S * 1e9), round(MOTION_START_S * 1e9)
    # the search fills [origin, origin + span] by the evaluations it has spent of the budget
    budget = SMALL["population"] * (SMALL["generations"] + 1)
    stamps = [round(span * g["evaluations"] / budget) for g in run.generations]
    assert [t - origin for t in times["/ikbench/generation"]] == stamps
    assert times["/ikbench/result"] == [origin + span] and times["/ikbench/config"] == [origin]
    # the planned motion: 101 poses at 100 Hz from origin + MOTION_START_S; before it, the start pose at the
    # origin and each new best's end pose, so that the 3D view follows the search
    played = [t - origin for t in times[PLAN.tf] if t - origin >= motion]
    assert played == [motion + 10_000_000 * k for k in range(101)]
    assert min(times[PLAN.tf]) == origin and min(times[PLAN.joint_states]) == origin + motion
    # publish times are the wall clock when written; the data section is in log-time order
    with logs["run"].open("rb") as f:
        messages = [m for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert [m.log_time for m in messages] == sorted(m.log_time for m in messages)
    wall = [m.publish_time for m in messages]
    assert wall == sorted(wall) and wall[0] >= origin


def test_the_validation_plays_mujocos_arm_with_the_plan_whenever_it_ran(logs, tmp_path):
    from ikbench.validate import validate

    run, val = read_log(logs["run"]), read_log(logs["validation"])
    origin = read_run(logs["run"]).origin_ns
    motion = origin + round(MOTION_START_S * 1e9)
    # MuJoCo's arm moves at the very instants the plan does, on the same base, its frames prefixed sim/
    assert val.log_times[SIM.tf] == [t for t in run.log_times[PLAN.tf] if t >= motion]
    assert val.log_times["/validation/summary"] == [origin + round(SEARCH_SPAN_S * 1e9)]
    assert min(val.log_times["/validation/torques"]) == motion
    edges = {(t.parent_frame_id, t.child_frame_id) for m in val.messages[SIM.tf] for t in m.transforms}
    assert edges == {("world", "sim/link1"), *((f"sim/link{k}", f"sim/link{k + 1}") for k in (1, 2, 3))}
    (fixed,) = val.messages[SIM.tf_static]
    assert [(t.parent_frame_id, t.child_frame_id) for t in fixed.transforms] == [("sim/link4", "sim/effector")]
    ghost = {e.id: e for e in val.messages[SIM.scene][0].entities}
    assert {"sim/link1", "sim/link4", "sim/target"} <= set(ghost)
    assert 0 < ghost["sim/link2"].cylinders[0].color.a < 1  # translucent, over the planned arm
    # a validation made later is stamped the same: the pair always plays together
    again = validate(logs["run"], tmp_path / "later", figures=False)
    later = read_log(again["log"])
    assert later.log_times == val.log_times


def test_joint_states_carry_mujoco_joint_names_and_the_analytic_torques(logs):
    from ikbench import Arm
    from ikbench.trajectory import trajectory_from_dict

    run = read_run(logs["run"])
    states = run.contents.messages[PLAN.joint_states]
    times = run.contents.log_times[PLAN.joint_states]
    assert len(states) == 101  # 100 Hz over the 1 s motion
    assert (times[-1] - times[0]) == pytest.approx(1e9, abs=2)
    arm = Arm.from_xml(run.model_xml)
    traj = trajectory_from_dict(run.result["representation"])
    q, qd, qdd = traj.evaluate([0.5])
    middle = states[50]
    assert [j.name for j in middle.joints] == ["joint1", "joint2", "joint3", "joint4"]
    assert [j.position for j in middle.joints] == pytest.approx(q[0].tolist(), abs=1e-12)
    assert [j.effort for j in middle.joints] == pytest.approx(arm.torques(q, qd, qdd)[0].tolist(), abs=1e-9)


def test_scene_has_target_floor_and_path_and_the_arm_is_the_urdfs(logs):
    scenes = read_log(logs["run"]).messages[PLAN.scene]
    by_id = {e.id: e for e in scenes[-1].entities}  # the playback's
    assert {"target", "floor", "effector_path"} <= set(by_id) and "link1" not in by_id  # the URDF draws the arm
    assert by_id["floor"].cubes[0].pose.position.z < -0.99  # at the foot of the base, not through the shoulder
    assert len(by_id["effector_path"].lines[0].points) == 101
    # before the search: the arm at its start and the target; then each new best with its path (the samples)
    assert "effector_path" not in {e.id for e in scenes[0].entities} and "target" in {e.id for e in scenes[0].entities}
    searching = {e.id: e for e in scenes[1].entities}
    assert len(searching["effector_path"].lines[0].points) == SMALL["samples"]


def test_the_miss_is_a_line_to_the_target_labelled_with_its_length(logs):
    run = read_run(logs["run"])
    miss = run.result["distance_mm"]
    assert miss > 0.5  # a small penalty run misses the target
    by_id = {e.id: e for e in read_log(logs["run"]).messages[PLAN.scene][-1].entities}
    line, text = by_id["miss"].lines[0], by_id["miss"].texts[0]
    end, target = (np.array([p.x, p.y, p.z]) for p in line.points)
    assert np.linalg.norm(end - target) * 1000 == pytest.approx(miss, rel=1e-6)
    assert np.allclose(target, run.result["target"]) and text.text == f"miss {miss:.3g} mm"
    exact = {e.id for e in read_log(logs["optimize"]).messages[PLAN.scene][-1].entities}
    assert "miss" not in exact and "effector_path" in exact  # an optimum on the target shows none


def test_log_events_mark_start_progress_and_end(logs):
    events = [m.message for m in read_log(logs["run"]).messages["/log"]]
    assert events[0].startswith("cga run started")
    assert any(e.startswith("generation 10:") for e in events)
    assert events[-1].startswith("run completed")


@pytest.mark.parametrize("which", ["run", "optimize"])
def test_the_run_metadata_at_close_says_what_ran_and_how_it_ended(logs, which):
    run = read_run(logs[which])
    meta = {k.removeprefix("ikbench.run."): v for k, v in run.metadata.items() if k.startswith("ikbench.run.")}
    assert meta["algorithm"] == run.result["algorithm"] and meta["seed"] == str(run.result["seed"])
    assert meta["status"] == "completed"
    assert float(meta["distance_mm"]) == pytest.approx(run.result["distance_mm"], rel=1e-5)
    assert float(meta["torque_rms_Nm"]) == pytest.approx(run.result["torque_rms"], rel=1e-5)
    assert meta["target_m"] == ", ".join(f"{v:g}" for v in run.result["target"]) and meta["ikbench"]


def test_chunks_are_small_while_the_run_goes_and_the_playback_is_one(logs):
    with logs["run"].open("rb") as f:
        summary = make_reader(f).get_summary()
    chunks = summary.chunk_indexes
    assert len(chunks) > 3 and all(c.compression == "zstd" for c in chunks)
    motion = min(c.message_start_time for c in chunks) + round(MOTION_START_S * 1e9)
    search = [c for c in chunks if c.message_start_time < motion]
    played = [c for c in chunks if c.message_end_time >= motion]
    assert max(c.uncompressed_size for c in search) < 4 * CHUNK_SIZE  # a crash loses about a generation
    assert len(played) == 1 and played[0] is chunks[-1] and played[0].message_start_time == motion
    assert played[0].uncompressed_size > 4 * CHUNK_SIZE  # written at once: not cut at the run's chunk size
    assert summary.statistics.message_count == sum(summary.statistics.channel_message_counts.values())


def test_a_cut_file_is_recovered_record_by_record(logs, tmp_path):
    data = logs["run"].read_bytes()
    for fraction in (0.4, 0.7, 0.95):
        cut = tmp_path / f"cut-{fraction}.mcap"
        cut.write_bytes(data[: int(len(data) * fraction)])
        run = read_run(cut)
        assert run.contents.truncated and run.recovery.startswith("truncated: recovered ")
        assert run.generations and [g["index"] for g in run.generations] == list(range(len(run.generations)))
    full = read_run(logs["run"])
    assert not full.contents.truncated and full.recovery == ""


def test_the_shipped_foxglove_layout_refers_to_channels_and_fields_a_run_has(logs):
    from ikbench.runlog import foxglove_layout

    layout = json.loads(foxglove_layout().read_text())
    panels = set(layout["configById"])

    def leaves(node):
        if isinstance(node, str):
            yield node
        else:
            yield from leaves(node["first"])
            yield from leaves(node["second"])

    assert set(leaves(layout["layout"])) == panels
    # panel types both players know (Foxglove's and Lichtblick's names: foxglove.Log is drawn by RosOut)
    assert {p.split("!")[0] for p in panels} <= {"3D", "Plot", "RosOut", "RawMessages", "Table", "StateTransitions"}
    assert {p.split("!")[0] for p in panels} >= {"3D", "Plot", "RosOut"}
    for panel, config in layout["configById"].items():  # the title keys each player reads, never "title"
        assert config["foxglovePanelTitle"] == config["lichtblickPanelTitle"] and "title" not in config, panel
    three = layout["configById"]["3D!ikbench"]
    assert three["followTf"] == "world" and three["followMode"] == "follow-none"  # a steady, world-fixed view
    assert three["scene"]["transforms"]["showLabel"] is False  # where both players read it
    assert layout["configById"]["RosOut!events"]["topicToRender"] == "/log"
    assert set(three["topics"]) == {PLAN.scene, SIM.scene, "/robot_description"}
    run, val, opt = (read_log(logs[k]) for k in ("run", "validation", "optimize"))
    for panel, config in layout["configById"].items():
        for path in config.get("paths", []):
            topic, _, field = path["value"].partition(".")
            log = next(x for x in (run, val, opt) if topic in x.messages)  # a run, its validation or optimize's
            name = field.split("[")[0]
            if topic.startswith(("/ikbench/", "/validation/")):
                assert name in SCHEMAS[log.schemas[topic]]["properties"], (panel, field)
            else:  # /plan/joint_states.joints[i].effort
                joint = log.messages[topic][-1].joints[int(field.split("[")[1].split("]")[0])]
                assert hasattr(joint, field.rsplit(".", 1)[1]), (panel, field)


@pytest.mark.slow
def test_evolve_prints_the_layout_path(tmp_path):
    out = cli("evolve", "--population", "10", "--generations", "1", "--samples", "6", "--out", str(tmp_path / "r"))
    assert out.returncode == 0, out.stderr
    line = next(x for x in out.stdout.splitlines() if x.startswith("foxglove_layout"))
    assert Path(line.split()[-1]).is_file()


@pytest.mark.parametrize("fraction", [0.35, 0.6, 0.95])
def test_recover_makes_an_indexed_file_of_every_complete_record_of_a_cut_one(logs, tmp_path, fraction):
    """What a player needs of a crashed run (they refuse a file without its summary): ikbench recover."""
    from ikbench.runlog import recover

    data = logs["run"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    scanned = read_log(cut)
    assert scanned.truncated
    summary = recover(cut, tmp_path / "fixed.mcap")
    with (tmp_path / "fixed.mcap").open("rb") as f:
        reader = make_reader(f)
        index = reader.get_summary()  # indexed: the summary, chunk indexes and statistics are there
        assert index is not None and index.chunk_indexes
        assert index.statistics.message_count == summary["messages"] == scanned.count
    fixed = read_log(tmp_path / "fixed.mcap")
    assert not fixed.truncated and fixed.messages.keys() == scanned.messages.keys()
    assert fixed.attachments == scanned.attachments and fixed.metadata == scanned.metadata
    assert fixed.log_times == scanned.log_times
    with pytest.raises(Exception, match="already exists"):
        recover(cut, tmp_path / "fixed.mcap")  # never overwritten


@pytest.mark.slow
def test_recover_on_the_command_line(logs, tmp_path):
    data = logs["run"].read_bytes()
    cut = tmp_path / "run.mcap"
    cut.write_bytes(data[: len(data) // 2])
    out = cli("recover", str(cut), "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["recovered"] == str(tmp_path / "run.recovered.mcap")
    assert cli("validate", str(tmp_path / "run.recovered.mcap"), "--out", str(tmp_path / "v")).returncode == 0


def test_the_logged_frames_place_the_effector_where_mujoco_does_and_the_path_is_the_effectors(arm):
    """Composed from the world frame down, /tf's transforms (and the fixed effector one) put the effector
    where MuJoCo's kinematics does, for random configurations; the scene's path line holds the effector
    positions it was given."""
    import mujoco

    from ikbench.scene import ArmScene

    def rotate(wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
        w, u = wxyz[0], wxyz[1:]
        return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)

    scene = ArmScene(arm.model)
    data = mujoco.MjData(arm.model)
    rng = np.random.default_rng(3)
    q = rng.uniform(arm.lower, arm.upper, (12, 4))
    (fixed,) = scene.static_transforms(0).transforms
    for k, message in enumerate(scene.motion(q, list(range(12)))):
        position, turn = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
        for t in [*message.transforms, fixed]:
            local = np.array([t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z])
            position = position + rotate(turn, np.array([t.translation.x, t.translation.y, t.translation.z]))
            w1, u1, w2, u2 = turn[0], turn[1:], local[0], local[1:]
            turn = np.array([w1 * w2 - u1 @ u2, *(w1 * u2 + w2 * u1 + np.cross(u1, u2))])
        data.qpos[:] = q[k]
        mujoco.mj_kinematics(arm.model, data)
        np.testing.assert_allclose(position, data.site_xpos[-1], atol=1e-12)
    path = arm.effector(q)
    (line,) = next(e for e in scene.scene(np.ones(3), 0, path=path).entities if e.id == "effector_path").lines
    assert [[p.x, p.y, p.z] for p in line.points] == path.tolist()


def test_a_failed_write_names_the_log_and_leaves_what_is_on_disk(tmp_path, monkeypatch):
    """A write the system refuses (a full disk: an OSError with no file name) says which log it was, for a
    JSON or a protobuf message, and what was flushed before it stays as it was."""
    import errno

    from ikbench.runlog import McapLog

    class Disk:
        """The log's file, which fills up when told."""

        def __init__(self, file):
            self.file, self.full = file, False

        def write(self, data):
            if self.full:
                raise OSError(errno.ENOSPC, "No space left on device")
            return self.file.write(data)

        def __getattr__(self, name):
            return getattr(self.file, name)

    path, opened = tmp_path / "run.mcap", []
    real_open = Path.open

    def open_(self, *args, **kwargs):
        file = real_open(self, *args, **kwargs)
        if self != path:
            return file
        opened.append(Disk(file))
        return opened[-1]

    monkeypatch.setattr(Path, "open", open_)
    log = McapLog(path, "<mujoco/>", chunk_size=1)
    log.event("info", "on disk")
    size = path.stat().st_size
    opened[0].full = True
    for write in (lambda: log.event("info", "lost"), lambda: log.write("/x", "ikbench.Generation", b"{}")):
        with pytest.raises(OSError) as raised:
            write()
        assert raised.value.filename == str(path) and raised.value.errno == errno.ENOSPC
    assert path.stat().st_size == size


@pytest.mark.slow
def test_a_log_cut_at_every_tenth_is_validated_plotted_and_recovered_or_refused_in_one_line(logs, tmp_path):
    """A kill during the search leaves a log cut anywhere: validate and plot use its last complete best (or
    refuse, naming the file, when it holds no trajectory yet), and so do they on ``recover``'s copy of it."""
    from ikbench.errors import InputError
    from ikbench.inputs import checked_run
    from ikbench.plot import plot_run
    from ikbench.runlog import recover

    data = logs["run"].read_bytes()
    validated = 0
    for tenth in range(1, 10):
        cut = tmp_path / f"cut-{tenth}" / "run.mcap"
        cut.parent.mkdir()
        cut.write_bytes(data[: len(data) * tenth // 10])
        fixed = recover(cut, cut.with_name("recovered.mcap"))["recovered"]
        for path in (cut, Path(fixed)):
            try:
                summary = validate(path, path.parent / f"v-{path.stem}", figures=False)
            except InputError as exc:
                said = str(exc)
                # cut before a first best, or before the config and the model
                refusals = ("no trajectory yet", "holds no run", "not an ikbench run log")
                assert str(path) in said and any(words in said for words in refusals), said
                continue
            validated += 1
            assert summary["passed"], summary
            run, _, _ = checked_run(path)
            assert plot_run(run, path.parent / f"p-{path.stem}", split=True)
    assert validated >= 12  # past the first generation a cut log holds a best
