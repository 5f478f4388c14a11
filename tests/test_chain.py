"""A chain of hinge joints from any MJCF (issue 34, first step): its kinematics, effector Jacobian and
batched Newton-Euler torques (both formulations: link by link, and all links at once with the gradient)
against MuJoCo's own (mj_kinematics, mj_jacSite, mj_inverse) on random
in-range states of the 4-DOF arm, the Franka Panda, the UR5e and planar chains of 2 to 40 joints."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from ikbench.arm import Arm
from ikbench.chain import Chain
from ikbench.errors import InputError
from ikbench.mjcf import planar_chain_xml, rigid_model
from ikbench.model import inverse_dynamics

MODELS = Path(__file__).resolve().parents[1] / "models"  # the Panda and the UR5e (MuJoCo Menagerie, Apache 2.0)
REAL = ("panda", "ur5e")


# A tree, not a chain: a torso on a hinge with two arms, rotated bodies, a hinge off its body's origin, an
# unlimited one, and a leaf without a joint (welded to its parent): the sums along the tree of
# Chain.torques_vjp are products by its ancestry matrix, which a serial chain alone does not test.
TREE = """<mujoco model="tree"><option gravity="0 0 -9.81"/><worldbody>
<body name="torso" pos="0 0 0.5" quat="0.9 0.1 0.2 0.1"><joint name="waist" axis="0 0 1" pos="0 0 -0.05"/>
 <geom type="box" size="0.1 0.2 0.1" mass="3"/>
 <body name="left" pos="0 0.25 0.1"><joint name="l1" axis="0 1 0" range="-90 90"/>
  <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
  <body name="lfore" pos="0.3 0 0" quat="0.7 0 0.7 0"><joint name="l2" axis="1 0.3 0" pos="0.01 0 0" range="-120 120"/>
   <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.02" mass="0.6"/>
   <body name="lhand" pos="0.25 0 0"><geom type="sphere" size="0.04" mass="0.2"/><site name="effector" pos="0.05 0 0"/>
   </body></body></body>
 <body name="right" pos="0 -0.25 0.1"><joint name="r1" axis="0 1 0" range="-90 90"/>
  <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1.2"/>
  <body name="rfore" pos="0.3 0 0"><joint name="r2" axis="0 0 1"/>
   <geom type="capsule" fromto="0 0 0 0.2 0.05 0" size="0.02" mass="0.5"/></body></body>
</body></worldbody></mujoco>"""
TREE_PARAM = pytest.param(TREE, "effector", id="tree")


def _models() -> list:
    out = [pytest.param(Arm.load().xml, "effector", id="arm4dof")]
    out += [pytest.param(planar_chain_xml(n), "effector", id=f"planar-{n}") for n in (2, 3, 5, 10, 20, 40)]
    out += [pytest.param((MODELS / f"{name}.xml").read_text(), "attachment_site", id=name) for name in REAL]
    return out


@pytest.mark.parametrize(("xml", "site"), [*_models(), TREE_PARAM])
def test_kinematics_jacobian_and_torques_match_mujoco(xml, site):
    model = mujoco.MjModel.from_xml_string(xml)
    chain = Chain(model, site)
    rigid = rigid_model(model)
    data = mujoco.MjData(rigid)
    rng = np.random.default_rng(7)
    n = chain.joints
    q = rng.uniform(np.maximum(chain.lower, -np.pi), np.minimum(chain.upper, np.pi), (20, n))
    qd, qdd = rng.normal(0.0, 2.0, (20, n)), rng.normal(0.0, 5.0, (20, n))
    tau, x, jac = chain.torques(q, qd, qdd), chain.effector(q), chain.jacobian(q)
    reference = inverse_dynamics(rigid, q, qd, qdd)
    scale = 1e-12 * np.maximum(1.0, np.abs(reference).max(axis=1))
    assert (np.abs(tau - reference).max(axis=1) <= scale).all()
    # the world-frame formulation the gradient comes with, a second algorithm for the same torques
    assert (np.abs(chain.torques_vjp(q, qd, qdd, pullback=False)[0] - reference).max(axis=1) <= scale).all()
    sid = mujoco.mj_name2id(rigid, mujoco.mjtObj.mjOBJ_SITE, site)
    for b in range(len(q)):
        data.qpos[:] = q[b]
        mujoco.mj_kinematics(rigid, data)
        mujoco.mj_comPos(rigid, data)  # what mj_jacSite needs
        assert np.abs(x[b] - data.site_xpos[sid]).max() <= 1e-12
        expected = np.zeros((3, rigid.nv))
        mujoco.mj_jacSite(rigid, data, expected, None, sid)
        assert np.abs(jac[b] - expected).max() <= 1e-12


def test_the_chain_agrees_with_the_closed_form_arm():
    arm = Arm.load()
    chain = Chain.from_xml(arm.xml)
    rng = np.random.default_rng(3)
    q, qd, qdd = (rng.normal(0.0, 1.0, (5, 30, 4)) for _ in range(3))  # any batch shape
    assert np.allclose(chain.torques(q, qd, qdd), arm.torques(q, qd, qdd), rtol=0, atol=1e-12)
    assert np.allclose(chain.effector(q), arm.effector(q), rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ('<body><freejoint/><geom size="0.1"/></body>', "is a free joint; a chain has hinge joints only"),
        ('<body><joint name="b" type="ball"/><geom size="0.1"/></body>', "joint b is a ball joint"),
        ('<body><joint name="s" type="slide"/><geom size="0.1"/></body>', "joint s is a slide joint"),
        (
            '<body name="two"><joint axis="0 1 0"/><joint axis="1 0 0"/><geom size="0.1"/></body>',
            "body two has 2 joints",
        ),
    ],
)
def test_a_model_that_is_no_chain_is_refused_in_one_line(body, message):
    xml = f'<mujoco><worldbody>{body}<site name="effector"/></worldbody></mujoco>'
    with pytest.raises(InputError, match=message):
        Chain.from_xml(xml)


def test_a_missing_effector_site_and_a_bad_planar_size_are_refused():
    with pytest.raises(InputError, match="no site 'tool'"):
        Chain.from_xml(planar_chain_xml(3), effector="tool")
    with pytest.raises(InputError, match="a planar chain has 1 to 64 joints, got 0"):
        planar_chain_xml(0)


@pytest.mark.parametrize(("xml", "site"), [*_models()[:4], *_models()[-2:], TREE_PARAM])
def test_the_reverse_pass_is_the_gradient_by_complex_steps(xml, site):
    chain = Chain.from_xml(xml, site)
    rng = np.random.default_rng(11)
    n, h = chain.joints, 1e-30
    q, qd, qdd, g = (rng.normal(0.0, 1.0, (2, 5, n)) for _ in range(4))  # a batch of any shape
    tau, pull = chain.torques_vjp(q, qd, qdd)
    assert np.allclose(tau, chain.torques(q, qd, qdd), rtol=0, atol=1e-12)
    gradients = pull(g)
    for which, grad in enumerate(gradients):
        direction = rng.normal(0.0, 1.0, q.shape)
        args = [q.astype(complex), qd.astype(complex), qdd.astype(complex)]
        args[which] = args[which] + 1j * h * direction
        step = float(np.sum(g * chain.torques(*args)).imag / h)
        assert np.sum(grad * direction) == pytest.approx(step, rel=1e-10, abs=1e-10)


@pytest.mark.parametrize(("xml", "site"), [*_models()[:4], *_models()[-2:], TREE_PARAM])
def test_the_link_speeds_pullback_is_their_gradient_by_complex_steps(xml, site):
    """speeds_squared_vjp (the simple energy's gradient on a chain) against complex steps through its value."""
    chain = Chain.from_xml(xml, site)
    rng = np.random.default_rng(13)
    n, h = chain.joints, 1e-30
    q, qd, g = (rng.normal(0.0, 1.0, (2, 5, n)) for _ in range(3))
    gradients = chain.speeds_squared_vjp(q, qd)[1](g)
    for which, grad in enumerate(gradients):
        direction = rng.normal(0.0, 1.0, q.shape)
        args = [q.astype(complex), qd.astype(complex)]
        args[which] = args[which] + 1j * h * direction
        step = float(np.sum(g * chain.speeds_squared(*args)).imag / h)
        assert np.sum(grad * direction) == pytest.approx(step, rel=1e-10, abs=1e-10)


@pytest.mark.parametrize(("xml", "site"), [*_models()[-2:], _models()[4], _models()[6]])  # Panda, UR5e, planar 10, 40
def test_numerical_ik_reaches_targets_the_arm_reaches_within_its_limits(xml, site):
    chain = Chain.from_xml(xml, site)
    home = chain.home()
    assert ((home >= chain.lower) & (home <= chain.upper)).all()
    rng = np.random.default_rng(5)
    for _ in range(4):
        target = chain.effector(rng.uniform(np.maximum(chain.lower, -2.5), np.minimum(chain.upper, 2.5)))
        starts = np.vstack(
            [home, rng.uniform(np.maximum(chain.lower, -3), np.minimum(chain.upper, 3), (7, chain.joints))]
        )
        q, reached = chain.inverse(target, starts)
        assert reached.any()
        good = q[reached]
        assert np.abs(chain.effector(good) - target).max() <= 1e-10
        assert ((good >= chain.lower) & (good <= chain.upper)).all()
    far = chain.inverse(np.array([50.0, 0.0, 0.0]), starts)[1]
    assert not far.any()  # out of reach: refused, not pretended


def test_the_panda_starts_from_its_home_keyframe_not_its_out_of_range_qpos0():
    chain = Chain.from_xml((MODELS / "panda.xml").read_text(), "attachment_site")
    assert np.allclose(chain.home(), [0, 0, 0, -1.57079, 0, 1.57079, -0.7853])
    assert ((chain.model.qpos0 < chain.lower) | (chain.model.qpos0 > chain.upper)).any()


def test_shipped_arms_by_name():
    assert [Chain.shipped(n).joints for n in ("arm4dof", "panda", "ur5e", "planar-1", "planar-40")] == [4, 7, 6, 1, 40]
    for bad in ("kuka", "planar-0", "planar-65", "planar-²"):
        with pytest.raises(InputError, match=r"shipped|planar chain has 1 to 64"):
            Chain.shipped(bad)
