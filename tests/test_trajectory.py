"""Time grid, spline derivative operators and trajectory representations."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import CubicSpline

from ikbench.trajectory import (
    PolynomialTrajectory,
    SplineTrajectory,
    polynomial_basis,
    spline_basis,
    spline_operators,
    time_grid,
    trajectory_from_dict,
)


def test_time_grid():
    np.testing.assert_allclose(time_grid(5, 2.0), [0, 0.5, 1.0, 1.5, 2.0])
    with pytest.raises(ValueError, match="samples"):
        time_grid(1, 1.0)
    with pytest.raises(ValueError, match="duration"):
        time_grid(5, 0.0)


@pytest.mark.parametrize("samples", [4, 7, 20])
@pytest.mark.parametrize("duration", [1.0, 2.5])
def test_free_operators_are_exact_on_cubics(samples, duration):
    t = time_grid(samples, duration)
    coef = np.array([[0.3, -1.0, 2.0, 0.5], [1.0, 0.2, -0.7, 0.0], [-0.4, 0.9, 0.1, -2.0], [0.25, -0.5, 0.3, 1.0]])
    q = np.stack([np.polyval(coef[:, j], t) for j in range(4)], axis=-1)
    qd = np.stack([np.polyval(np.polyder(coef[:, j]), t) for j in range(4)], axis=-1)
    qdd = np.stack([np.polyval(np.polyder(coef[:, j], 2), t) for j in range(4)], axis=-1)
    d1, d2 = spline_operators(samples, duration)
    np.testing.assert_allclose(d1 @ q, qd, atol=1e-9)
    np.testing.assert_allclose(d2 @ q, qdd, atol=1e-8)


def test_rest_operators_are_exact_on_cubics_at_rest_at_both_ends():
    t = time_grid(10, 2.0)
    s = t / 2.0
    q = np.repeat((3 * s**2 - 2 * s**3)[:, None], 4, axis=1)  # qd(0) = qd(T) = 0
    d1, d2 = spline_operators(10, 2.0, "rest")
    np.testing.assert_allclose(d1 @ q, np.repeat(((6 * s - 6 * s**2) / 2.0)[:, None], 4, axis=1), atol=1e-12)
    np.testing.assert_allclose(d2 @ q, np.repeat(((6 - 12 * s) / 4.0)[:, None], 4, axis=1), atol=1e-12)


def test_operators_match_scipy_on_any_samples_for_a_population():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(30, 12, 4))
    t = time_grid(12, 1.0)
    d1, d2 = spline_operators(12, 1.0)
    cs = CubicSpline(t, q, axis=1)
    np.testing.assert_allclose(d1 @ q, cs(t, 1), atol=1e-10)
    np.testing.assert_allclose(d2 @ q, cs(t, 2), atol=1e-9)
    with pytest.raises(ValueError, match="boundary"):
        spline_operators(12, 1.0, "loose")


def test_spline_trajectory_rebuilds_its_samples_and_round_trips():
    rng = np.random.default_rng(1)
    samples = rng.normal(size=(8, 4))
    traj = SplineTrajectory(samples, 1.0)
    t = time_grid(8, 1.0)
    q, qd, qdd = traj.evaluate(t)
    np.testing.assert_allclose(q, samples, atol=1e-12)
    d1, d2 = spline_operators(8, 1.0)
    np.testing.assert_allclose(qd, d1 @ samples, atol=1e-10)
    np.testing.assert_allclose(qdd, d2 @ samples, atol=1e-9)
    again = trajectory_from_dict(traj.to_dict())
    np.testing.assert_array_equal(again.samples, samples)


def test_polynomial_is_differentiated_exactly():
    coef = np.zeros((4, 4))
    coef[0, :] = [1, 2, 3, 4]  # q_h(0)
    coef[3, 0] = 2.0  # q_0(t) = 2 t^3 + 1
    coef[1, 1] = -1.0  # q_1(t) = -t + 2
    traj = PolynomialTrajectory(coef, 1.5)
    t = np.array([0.0, 0.5, 1.5])
    q, qd, qdd = traj.evaluate(t)
    np.testing.assert_allclose(q[:, 0], 2 * t**3 + 1)
    np.testing.assert_allclose(qd[:, 0], 6 * t**2)
    np.testing.assert_allclose(qdd[:, 0], 12 * t)
    np.testing.assert_allclose(q[:, 1], 2 - t)
    np.testing.assert_allclose(qd[:, 1], -1)
    np.testing.assert_allclose(q[:, 2], 3)
    v0, _, v2 = polynomial_basis(t, 3)
    assert v0.shape == (3, 4)
    np.testing.assert_allclose(v2[:, :2], 0)
    back = trajectory_from_dict(traj.to_dict())
    np.testing.assert_array_equal(back.coefficients, coef)
    with pytest.raises(ValueError, match="kind"):
        trajectory_from_dict({"kind": "bezier"})


@given(
    knots=st.integers(2, 25),
    boundary=st.sampled_from(["free", "rest"]),
    seed=st.integers(0, 2**32 - 1),
)
@settings(max_examples=60, deadline=None)
def test_spline_basis_is_scipys_cubic_spline_on_any_knots_and_times(knots, boundary, seed):
    """The numpy basis solves SciPy's equations: the same q, qd, qdd (round-off apart) on uneven knots,
    at times between and on them, for 2 and 3 knots (line, parabola) too."""
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.uniform(0.05, 1.0, knots))
    y = rng.normal(0.0, 1.0, (knots, 4))
    t = np.concatenate([x, rng.uniform(x[0], x[-1], 30)])
    scipy = CubicSpline(x, y, axis=0, bc_type="clamped" if boundary == "rest" else "not-a-knot")
    for nu, b in enumerate(spline_basis(x, t, boundary)):
        scale = np.abs(scipy(t, nu)).max() + 1.0
        np.testing.assert_allclose(b @ y, scipy(t, nu), rtol=0, atol=1e-9 * scale)
