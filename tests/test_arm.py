"""The analytic arm against MuJoCo and against hand computations."""

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ikbench import Arm
from ikbench.model import default_model_path, inverse_dynamics

DEG = np.pi / 180
finite = st.floats(-1.0, 1.0, allow_nan=False)


def in_limits(arm: Arm, u: np.ndarray) -> np.ndarray:
    """Map u in [-1, 1] to a configuration strictly inside the joint limits."""
    mid, half = (arm.upper + arm.lower) / 2, (arm.upper - arm.lower) / 2
    return mid + 0.999 * half * u


def test_parameters_are_read_from_the_model(arm):
    np.testing.assert_allclose(arm.lengths, [1, 1, 1, 1])
    np.testing.assert_allclose(arm.masses, [1, 1, 1, 1])
    np.testing.assert_allclose(arm.lower, np.radians([-180, -90, -90, -90]))
    np.testing.assert_allclose(arm.upper, np.radians([180, 90, 90, 90]))
    # uniform rod, radius 0.01: m r^2/2 axial, m L^2/12 + m r^2/4 transverse
    np.testing.assert_allclose(arm.params.inertia_axial, 0.5 * 0.01**2)
    np.testing.assert_allclose(arm.params.inertia_joint[1:], 1 / 12 + 0.01**2 / 4)
    assert arm.reach == pytest.approx(3.0)


def test_a_heavier_link_in_the_model_changes_the_torques(arm, tmp_path):
    xml = (
        default_model_path()
        .read_text()
        .replace(
            '<geom name="link2" fromto="0 0 0 1.0 0 0"/>',
            '<geom name="link2" fromto="0 0 0 1.0 0 0" mass="2.0"/>',
        )
    )
    assert xml != default_model_path().read_text()
    path = tmp_path / "heavy.xml"
    path.write_text(xml)
    heavy = Arm.load(path)
    assert heavy.masses[1] == pytest.approx(2.0)
    q = np.zeros(4)
    # link 2 horizontal: its own weight adds m2 g lc2 at joint 2
    extra = heavy.torques(q, q, q)[1] - arm.torques(q, q, q)[1]
    assert extra == pytest.approx(9.81 * 0.5)


@settings(max_examples=200, deadline=None)
@given(arrays(float, 4, elements=finite))
def test_effector_and_joint_positions_match_mujoco_sites(u):
    arm = _ARM
    q = in_limits(arm, u)
    data = mujoco.MjData(arm.model)
    data.qpos[:] = q
    mujoco.mj_kinematics(arm.model, data)
    np.testing.assert_allclose(arm.effector(q), data.site_xpos[-1], atol=1e-12)
    np.testing.assert_allclose(arm.joint_positions(q), data.site_xpos, atol=1e-12)


def test_forward_kinematics_equation_4(arm):
    q = np.radians([90, -30, 30, -20])
    c1, s1 = np.cos(q[0]), np.sin(q[0])
    a2, a3, a4 = q[1], q[1] + q[2], q[1] + q[2] + q[3]
    r = np.cos(a2) + np.cos(a3) + np.cos(a4)
    np.testing.assert_allclose(arm.effector(q), [c1 * r, s1 * r, np.sin(a2) + np.sin(a3) + np.sin(a4)], atol=1e-15)


_ARM = Arm.load()


@settings(max_examples=300, deadline=None)
@given(
    arrays(float, 4, elements=finite),
    arrays(float, 4, elements=st.floats(-20, 20)),
    arrays(float, 4, elements=st.floats(-200, 200)),
)
def test_torques_match_mj_inverse(u, qd, qdd):
    arm = _ARM
    q = in_limits(arm, u)
    expected = inverse_dynamics(arm.model, q[None], qd[None], qdd[None])[0]
    got = arm.torques(q, qd, qdd)
    scale = max(np.abs(expected).max(), 1.0)
    assert np.abs(got - expected).max() <= 1e-9 * scale


@settings(max_examples=100, deadline=None)
@given(arrays(float, 4, elements=finite))
def test_mass_matrix_matches_mujoco(u):
    arm = _ARM
    q = in_limits(arm, u)
    data = mujoco.MjData(arm.model)
    data.qpos[:] = q
    mujoco.mj_forward(arm.model, data)
    full = np.zeros((4, 4))
    mujoco.mj_fullM(arm.model, data, full)
    np.testing.assert_allclose(arm.mass_matrix(q), full, atol=1e-12)


def test_gravity_torques_by_hand(arm):
    zero = np.zeros(4)
    g = 9.81
    # all links horizontal: each joint holds the weight of the links beyond it
    horizontal = arm.torques(zero, zero, zero)
    np.testing.assert_allclose(horizontal, [0.0, g * (0.5 + 1.5 + 2.5), g * (0.5 + 1.5), g * 0.5], atol=1e-12)
    # arm straight up: no moment arms
    up = np.array([0.3, np.pi / 2, 0.0, 0.0])
    np.testing.assert_allclose(arm.torques(up, zero, zero), 0.0, atol=1e-12)
    # link 2 up, links 3-4 folded back horizontal (theta3 = -90 deg): joint 3 holds links 3+4
    folded = np.array([0.0, np.pi / 2, -np.pi / 2, 0.0])
    tau = arm.torques(folded, zero, zero)
    np.testing.assert_allclose(tau[2], g * (0.5 + 1.5), atol=1e-12)
    np.testing.assert_allclose(tau[1], tau[2], atol=1e-12)


def test_simple_energy_is_zero_for_constant_rotation_about_joint_1(arm):
    n = 20
    q = np.tile(np.radians([0, -30, 30, -20]), (n, 1))
    q[:, 0] = np.linspace(-1.0, 1.0, n)
    qd = np.zeros((n, 4))
    qd[:, 0] = 2.0
    assert arm.simple_energy(q, qd) == pytest.approx(0.0, abs=1e-12)


def test_simple_energy_by_hand(arm):
    q = np.zeros((2, 4))  # straight horizontal arm
    qd = np.zeros((2, 4))
    w = 1.5
    qd[1, 1] = w  # joint 2 starts turning: elbow, wrist, effector at 1, 2, 3 m from it
    assert arm.simple_energy(q, qd) == pytest.approx(1.0 * w**2 * (1 + 4 + 9))
    qd2 = np.zeros((3, 4))
    qd2[1, 3] = w  # joint 4 only: the effector at 1 m, up and back down
    assert arm.simple_energy(np.zeros((3, 4)), qd2) == pytest.approx(2 * w**2)
    # joint 1 at a bent pose: speed of each distal end is its horizontal radius times w
    qb = np.tile([0.0, 0.0, np.pi / 2, 0.0], (2, 1))  # link 2 horizontal, links 3-4 vertical
    qdb = np.zeros((2, 4))
    qdb[1, 0] = w
    assert arm.simple_energy(qb, qdb) == pytest.approx(w**2 * (1 + 1 + 1))


def test_torque_rms_is_equation_18(arm):
    rng = np.random.default_rng(3)
    q, qd, qdd = rng.uniform(-1, 1, (3, 7, 20, 4))
    tau = arm.torques(q, qd, qdd)
    expected = np.sqrt(sum((tau[..., i] ** 2).mean(axis=-1) for i in range(4)))
    np.testing.assert_allclose(arm.torque_rms(q, qd, qdd), expected, rtol=1e-14)


def test_batched_and_one_at_a_time_agree(arm):
    rng = np.random.default_rng(1)
    q = rng.uniform(arm.lower, arm.upper, (5, 6, 4))
    qd, qdd = rng.normal(size=(2, 5, 6, 4))
    tau = arm.torques(q, qd, qdd)
    energy = arm.simple_energy(q, qd)
    rms = arm.torque_rms(q, qd, qdd)
    eff = arm.effector(q)
    for i in range(5):
        np.testing.assert_allclose(energy[i], arm.simple_energy(q[i], qd[i]), rtol=1e-13)
        np.testing.assert_allclose(rms[i], arm.torque_rms(q[i], qd[i], qdd[i]), rtol=1e-13)
        for k in range(6):
            np.testing.assert_allclose(tau[i, k], arm.torques(q[i, k], qd[i, k], qdd[i, k]), rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(eff[i, k], arm.effector(q[i, k]), atol=1e-15)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda a: a.effector(np.zeros(3)), r"q: expected an array shaped \(\.\.\., 4\)"),
        (lambda a: a.effector([0, 0, np.nan, 0]), "finite"),
        (lambda a: a.torques(np.zeros(4), np.zeros(4), np.zeros((2, 4))), "one shape"),
        (lambda a: a.torques(np.zeros(4), np.full(4, np.inf), np.zeros(4)), "qd: values must be finite"),
        (lambda a: a.simple_energy(np.zeros(4), np.zeros(4)), r"q: expected an array shaped \(\.\.\., N, 4\)"),
        (lambda a: a.simple_energy(np.zeros((1, 4)), np.zeros((1, 4))), r"\(\.\.\., N, 4\)"),
        (lambda a: a.torque_rms(np.zeros((5, 4)), np.zeros((5, 4)), np.zeros((5, 3))), "qdd"),
    ],
)
def test_bad_shapes_and_values_raise_clear_errors(arm, call, message):
    with pytest.raises(ValueError, match=message):
        call(arm)


def test_a_model_with_a_different_structure_is_refused(tmp_path):
    xml = default_model_path().read_text().replace('name="joint3" axis="0 -1 0"', 'name="joint3" axis="0 0 1"')
    path = tmp_path / "twisted.xml"
    path.write_text(xml)
    with pytest.raises(ValueError, match="joint3 must be a hinge"):
        Arm.load(path)


def test_visual_capsules_change_no_torque(arm):
    """The model's visual-only capsules (rendering) carry no mass: mj_inverse is the same without them."""
    import re

    import mujoco

    from ikbench.bench import random_states
    from ikbench.model import inverse_dynamics

    assert 'class="visual"' in arm.xml
    bare_xml = re.sub(r'\s*<geom name="link\d_visual"[^>]*/>', "", arm.xml)
    assert "_visual" not in bare_xml
    bare = mujoco.MjModel.from_xml_string(bare_xml)
    q, qd, qdd = (a.reshape(-1, 4) for a in random_states(arm, (50,), seed=3))
    np.testing.assert_allclose(
        inverse_dynamics(arm.model, q, qd, qdd), inverse_dynamics(bare, q, qd, qdd), rtol=0, atol=1e-12
    )
    np.testing.assert_array_equal(arm.model.body_mass, bare.body_mass)


@settings(max_examples=200, deadline=None)
@given(
    arrays(float, (3, 4), elements=finite),
    arrays(float, (3, 4), elements=st.floats(-20, 20)),
    arrays(float, (3, 4), elements=st.floats(-200, 200)),
    arrays(float, (3, 4), elements=st.floats(-10, 10)),
)
def test_torque_pullback_is_the_gradient_of_g_dot_tau(u, qd, qdd, g):
    """torques_vjp's pullback against complex steps through torques (exact to round-off), batched."""
    arm = _ARM
    q = in_limits(arm, u)
    tau, pull = arm.torques_vjp(q, qd, qdd)
    np.testing.assert_allclose(tau, arm.torques(q, qd, qdd), rtol=0, atol=1e-12 * max(1.0, np.abs(tau).max()))
    step = 1e-30
    for got, which in zip(pull(g), range(3), strict=True):
        expected = np.empty((3, 4))
        for j in range(4):
            args = [q.astype(complex), qd.astype(complex), qdd.astype(complex)]
            args[which][:, j] += step * 1j
            expected[:, j] = (arm.torques_unchecked(*args).imag / step * g).sum(-1)
        scale = max(np.abs(expected).max(), 1.0)
        assert np.abs(got - expected).max() <= 1e-11 * scale, ("q", "qd", "qdd")[which]


@settings(max_examples=100, deadline=None)
@given(arrays(float, (3, 4), elements=finite), arrays(float, (3, 4), elements=st.floats(-20, 20)))
def test_speed_pullback_and_effector_jacobian_against_complex_steps(u, qd):
    """speeds_squared_vjp's pullback and effector_jacobian against complex steps through the values."""
    arm = _ARM
    q = in_limits(arm, u)
    g = np.linspace(-1.0, 2.0, 9).reshape(3, 3)
    _, pull = arm.speeds_squared_vjp(q, qd)
    step = 1e-30
    for got, which in zip(pull(g), range(2), strict=True):
        expected = np.empty((3, 4))
        for j in range(4):
            args = [q.astype(complex), qd.astype(complex)]
            args[which][:, j] += step * 1j
            expected[:, j] = (arm.speeds_squared(*args).imag / step * g).sum(-1)
        assert np.abs(got - expected).max() <= 1e-11 * max(np.abs(expected).max(), 1.0), ("q", "qd")[which]
    jac = arm.effector_jacobian(q)
    for j in range(4):
        probe = q + step * 1j * np.eye(4)[j]
        # the complex step through tan(x / 2) (cos_sin) loses a few digits beside x = +-pi, a joint limit
        # of theta_1: the reference there is good to ~1e-12, so the bound is the pullbacks' own, 1e-11
        np.testing.assert_allclose(jac[..., j], arm.effector_unchecked(probe).imag / step, rtol=0, atol=1e-11)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(2, 40),
    st.integers(0, 2**32 - 1),
    st.sampled_from([0.0, 0.3]),
)
def test_running_sums_are_blas_products_to_the_bit(rows, seed, zeros):
    """The kinematics' running sums (phi_2..phi_4 from q, and cumulated link terms) give the bits of the
    matrix products they replace, signed zeros and rounding included, on any number of rows."""
    from ikbench.arm import _CUMULATE, _PLANAR, _running_sum

    rng = np.random.default_rng(seed)
    q = rng.normal(size=(rows, 4)) * 10.0 ** rng.integers(-6, 7, size=(rows, 4))
    q[rng.random(q.shape) < zeros] = 0.0
    q[rng.random(q.shape) < zeros] *= -1.0  # some zeros negative
    x = q[:, :3].copy()
    for got, want in ((_running_sum(q, 1), q @ _PLANAR), (_running_sum(x), x @ _CUMULATE)):
        assert got.shape == want.shape
        np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))
    # a batch's leading axes are kept
    np.testing.assert_array_equal(_running_sum(q.reshape(1, rows, 4), 1)[0], _running_sum(q, 1))
