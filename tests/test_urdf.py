"""The URDF generated from the MuJoCo model: the same arm, read by a URDF's own rules."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ikbench.parameters import LINK_BODIES
from ikbench.urdf import urdf


def _frame(element: ET.Element) -> np.ndarray:
    """The 4 x 4 transform of an <origin xyz rpy> (URDF: fixed-axis roll, pitch, yaw)."""
    origin = element.find("origin")
    out = np.eye(4)
    out[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in origin.get("rpy").split()]).as_matrix()
    out[:3, 3] = [float(v) for v in origin.get("xyz").split()]
    return out


def _forward(robot: ET.Element, q: np.ndarray) -> dict[str, np.ndarray]:
    """Every link's pose in the root link's frame, by the URDF's joints at angles ``q`` (rad, in order)."""
    poses = {"world": np.eye(4)}
    angles = iter(q)
    for joint in robot.findall("joint"):
        pose = poses[joint.find("parent").get("link")] @ _frame(joint)
        if joint.get("type") == "revolute":
            turn = np.eye(4)
            axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
            turn[:3, :3] = Rotation.from_rotvec(axis * next(angles)).as_matrix()
            pose = pose @ turn
        poses[joint.find("child").get("link")] = pose
    return poses


@pytest.fixture(scope="module")
def robot(arm):
    return ET.fromstring(urdf(arm.model))


def test_links_and_joints_are_the_models_with_its_limits(robot, arm):
    assert [link.get("name") for link in robot.findall("link")] == ["world", *LINK_BODIES, "effector"]
    revolute = [j for j in robot.findall("joint") if j.get("type") == "revolute"]
    assert [j.get("name") for j in revolute] == ["joint1", "joint2", "joint3", "joint4"]
    for j, joint in enumerate(revolute):
        limit = joint.find("limit")
        assert float(limit.get("lower")) == pytest.approx(arm.lower[j]) and float(limit.get("upper")) == pytest.approx(
            arm.upper[j]
        )
    masses = [float(link.find("inertial/mass").get("value")) for link in robot.findall("link")[1:5]]
    assert masses == pytest.approx([1.0, 1.0, 1.0, 1.0])


@given(st.lists(st.floats(-1.5, 1.5), min_size=4, max_size=4))
@settings(max_examples=40, deadline=None)
def test_its_kinematics_put_the_effector_where_the_arm_does(robot, arm, q):
    poses = _forward(robot, np.array(q))
    np.testing.assert_allclose(poses["effector"][:3, 3], arm.effector(np.array(q)), atol=1e-9)
    joints = arm.joint_positions(np.array(q))  # base, shoulder, elbow, wrist, effector
    np.testing.assert_allclose(poses["link3"][:3, 3], joints[2], atol=1e-9)


def test_each_link_is_drawn_as_its_visual_capsule(robot, arm):
    """A cylinder from joint to joint (1 m, the capsule's radius) and a sphere at each end."""
    link2 = next(link for link in robot.findall("link") if link.get("name") == "link2")
    shapes = [v.find("geometry")[0] for v in link2.findall("visual")]
    assert [s.tag for s in shapes] == ["cylinder", "sphere", "sphere"]
    assert float(shapes[0].get("length")) == pytest.approx(1.0) and float(shapes[0].get("radius")) == pytest.approx(
        0.07
    )
    ends = sorted(_frame(v)[0, 3] for v in link2.findall("visual")[1:])
    assert ends == pytest.approx([0.0, 1.0])
