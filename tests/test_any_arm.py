"""Every command on any arm (issue 34): the ``model`` setting, a chain's defaults and checks, the chain agreeing
with the 4-DOF closed form where both apply, and evolve / optimize / validate on chains with the run log,
its URDF and its frames drawn from that model."""

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from commands import COMMAND

from ikbench.arm import Arm
from ikbench.chain import Chain
from ikbench.config import make_config
from ikbench.errors import InputError
from ikbench.inputs import attached_arm
from ikbench.mjcf import planar_chain_xml
from ikbench.model import rotation_of
from ikbench.run import evolve, optimize_run
from ikbench.runlog import read_run
from ikbench.scene import ArmScene
from ikbench.urdf import urdf_of
from ikbench.validate import validate


def test_a_shipped_model_gives_its_home_start_and_a_default_target_it_reaches():
    for name in ("panda", "ur5e", "planar-3", "planar-40"):
        cfg = make_config({"model": name})
        arm = Chain.shipped(name)
        start = np.asarray(cfg.problem.start)
        assert cfg.model == name and start.shape == (arm.joints,)
        assert ((start >= arm.lower) & (start <= arm.upper)).all()
        assert np.allclose(start, arm.home())
        assert np.linalg.norm(np.asarray(cfg.problem.target) - arm.base) <= arm.reach  # within its reach
        assert not np.allclose(arm.effector(start), cfg.problem.target, atol=1e-3)  # there is a motion to plan
    assert make_config({}).problem.start == make_config({"model": "arm4dof"}).problem.start  # the report's


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"model": "kuka"}, "no shipped arm 'kuka'; the shipped: arm4dof, panda, ur5e, planar-N"),
        ({"model": "planar-0"}, "a planar chain has 1 to 64 joints, got 0"),
        ({"model": "panda", "start": [0, 0, 0]}, "start has 3 angle(s); the arm panda has 7 joints"),
        ({"start": [0, 0, 0, 0, 0]}, "start has 5 angle(s); the arm arm4dof has 4 joints"),
        ({"model": "panda", "target": [2, 2, 2]}, "from the first joint of panda; it reaches 0.986"),
        ({"model": "panda", "start": [0, 0, 0, 0, 0, 0, 0]}, "start angle 4 = 0 deg is outside the joint limits"),
        ({"model": "ur5e", "reach": "exact"}, "reach = exact needs the 4-DOF arm's closed-form IK set; on ur5e"),
        ({"model": "/nowhere/arm.xml"}, "model file not found: /nowhere/arm.xml"),
        ({"model": 3}, "model must be a name or a file path, got 3"),
    ],
)
def test_bad_models_and_settings_against_a_model_are_refused_naming_the_value(settings, message):
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        make_config(settings)


@pytest.mark.slow  # a second or so
def test_a_model_the_chain_cannot_hold_is_refused_in_one_line_with_exit_code_2(tmp_path):
    free = tmp_path / "free.xml"
    free.write_text('<mujoco><worldbody><body><freejoint/><geom size="0.1"/></body></worldbody></mujoco>')
    out = subprocess.run(
        [*COMMAND, "evolve", "--model", str(free), "--out", str(tmp_path / "r")],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "is a free joint; a chain has hinge joints only" in out.stderr
    assert not (tmp_path / "r").exists()  # refused before anything was made


def test_on_the_4dof_model_the_chain_agrees_with_the_closed_form_on_every_figure_of_a_population():
    arm = Arm.load()
    chain = Chain.from_xml(arm.xml)
    rng = np.random.default_rng(3)
    q = rng.uniform(arm.lower, arm.upper, (30, 20, 4))
    qd, qdd = rng.normal(0, 2, q.shape), rng.normal(0, 5, q.shape)
    assert np.allclose(chain.simple_energy_unchecked(q, qd), arm.simple_energy(q, qd), rtol=1e-12, atol=1e-12)
    assert np.allclose(chain.torques(q, qd, qdd), arm.torques(q, qd, qdd), rtol=1e-12, atol=1e-10)
    assert np.allclose(chain.joint_positions(q)[..., 2:, :], arm.joint_positions(q)[..., 2:, :], atol=1e-12)
    assert np.allclose(chain.effector_jacobian(q), arm.effector_jacobian(q), atol=1e-12)
    assert chain.reach == pytest.approx(arm.reach)


@pytest.mark.parametrize("joints", [2, 3, 5, 10, 20, 40])
def test_the_planar_generator_gives_a_home_at_rest_and_a_target_it_reaches_for_every_size(joints):
    chain = Chain.from_xml(planar_chain_xml(joints))
    home = chain.home()
    assert ((home >= chain.lower) & (home <= chain.upper)).all()
    hanging = chain.torques(home, np.zeros(joints), np.zeros(joints))
    assert np.abs(hanging).max() <= 1e-12  # straight down: gravity holds no torque
    target = chain.home_target()
    assert abs(target[1]) <= 1e-12 and np.linalg.norm(target) < chain.reach  # in its plane, within reach
    assert chain.effector(home)[2] == pytest.approx(-1.0)


@pytest.mark.slow  # a few seconds
def test_evolve_on_the_panda_logs_its_model_urdf_and_frames_and_mujoco_validates_it(tmp_path):
    cfg = make_config({"model": "panda", "generations": 10, "seed": 1})
    summary = evolve(cfg, tmp_path, figures=False)
    assert summary.status == "completed" and len(summary.effector) == 3
    layout = json.loads(Path(summary.foxglove_layout).read_text())  # made for the Panda, beside its log
    angles = [p["value"] for p in layout["configById"]["Plot!angles"]["paths"]]
    assert Path(summary.foxglove_layout).parent == tmp_path
    assert angles == [f"/plan/joint_states.joints[{k}].position" for k in range(7)]
    view = layout["configById"]["3D!ikbench"]
    assert view["cameraState"]["distance"] < 8 and view["scene"]["transforms"]["axisScale"] < 1  # its size, not 3 m
    run = read_run(tmp_path / "run.mcap")
    assert run.config["model"] == "panda" and len(run.config["start"]) == 7
    arm = attached_arm(run)
    assert isinstance(arm, Chain) and arm.joints == 7 and arm.xml == Chain.shipped("panda").xml
    assert len(run.result["samples"][0]["q"]) == 7
    urdf = urdf_of(arm.xml)
    assert urdf.count('type="revolute"') == 7 and urdf.count('type="fixed"') == 2  # link0 welded, the effector
    scene = ArmScene(arm.model)
    assert scene.frames == [f"link{k}" for k in range(1, 8)] and scene.parents[0] == "link0"
    assert [t.child_frame_id for t in scene.static_transforms(0).transforms] == ["link0", "effector"]
    checked = validate(tmp_path / "run.mcap", figures=False, render=tmp_path / "motion.gif")
    assert checked["passed"], checked.get("failure")
    assert checked["relative_difference"] <= 1e-12  # the chain's torques are MuJoCo's
    assert checked["tracking_rms_deg"] < 1.0  # the replay follows the plan (gains per unit inertia)
    from PIL import Image

    with Image.open(tmp_path / "motion.gif") as gif:  # the model has no geom: its sticks are what is drawn
        frame, frames = np.asarray(gif.convert("RGB")), gif.n_frames
    assert frames > 10 and (np.abs(frame.astype(int) - frame[0, 0]).sum(axis=-1) > 60).mean() > 0.02


@pytest.mark.slow  # a second or so
def test_a_chain_from_a_user_file_runs_by_its_path_and_its_log_replays_without_the_file(tmp_path):
    model = tmp_path / "my-arm.xml"
    model.write_text(planar_chain_xml(4))
    cfg = make_config({"model": str(model), "generations": 5, "algorithm": "poly"})
    evolve(cfg, tmp_path / "run", figures=False)
    model.unlink()  # the log carries the model
    run = read_run(tmp_path / "run" / "run.mcap")
    assert attached_arm(run).name == "my-arm.xml"
    assert validate(tmp_path / "run" / "run.mcap", figures=False)["passed"]


@pytest.mark.slow  # a few seconds
def test_optimize_on_a_planar_chain_reaches_and_validates(tmp_path):
    cfg = make_config(
        {"model": "planar-3", "algorithm": "optimize", "energy": "torque-rms", "boundary": "rest", "quadrature": 4}
        | {"samples": 8, "starts": 2}
    )
    summary = optimize_run(cfg, tmp_path, figures=False)
    assert summary.distance_mm <= 1e-3 and summary.solver_status == "converged"
    assert summary.torque_rms < summary.search["baseline"]["torque_rms"]
    checked = validate(tmp_path / "run.mcap", figures=False)
    assert checked["passed"] and checked["relative_difference"] <= 1e-12


@pytest.mark.slow  # a few seconds
def test_the_command_line_runs_a_shipped_arm_on_its_defaults(tmp_path):
    out = subprocess.run(
        [*COMMAND, "evolve", "--model", "ur5e", "--generations", "3", "--out", str(tmp_path), "--json"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["status"] == "completed" and (tmp_path / "run.mcap").is_file()


def test_the_logged_frames_of_a_hinge_off_its_body_origin_are_where_mujoco_puts_the_bodies():
    import mujoco

    xml = (
        '<mujoco><worldbody><body name="a" pos="0 0 0.5" quat="0.9 0.1 0.3 0.2">'
        '<joint name="j1" axis="0 1 0" pos="0.1 0.2 0"/><geom size="0.05" mass="1"/>'
        '<body name="b" pos="0.4 0 0"><joint name="j2" axis="1 0 1" pos="0 0 0.3"/><geom size="0.05" mass="1"/>'
        '<site name="effector" pos="0.2 0 0"/></body></body></worldbody></mujoco>'
    )
    model = mujoco.MjModel.from_xml_string(xml)
    scene, q = ArmScene(model), np.array([0.7, -1.1])
    poses = {"world": (np.eye(3), np.zeros(3))}
    for t in scene.transforms(q, 0).transforms:  # parents first
        r, o = poses[t.parent_frame_id]
        quat = np.array([t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z])
        offset = np.array([t.translation.x, t.translation.y, t.translation.z])
        poses[t.child_frame_id] = (r @ rotation_of(quat), o + r @ offset)
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    for name in ("a", "b"):
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        assert np.allclose(poses[name][1], data.xpos[body], atol=1e-12)
        assert np.allclose(poses[name][0], data.xmat[body].reshape(3, 3), atol=1e-12)
