"""The rest boundary mode (both GAs hold qd(0) = qd(T) = 0 by representation) and the quadrature grid."""

import numpy as np
import pytest
from algorithms import ga_of
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import CubicSpline

from ikbench.config import make_config
from ikbench.fitness import dense_torque_rms
from ikbench.trajectory import (
    PolynomialTrajectory,
    SplineTrajectory,
    evaluation_grid,
    evaluation_nodes,
    polynomial_basis,
    rest_projection,
    time_grid,
)

END_SPEED = 1e-12  # rad/s, the SPEC's bound on |qd(0)|, |qd(T)| in rest mode


def _end_speeds(solver, genome: np.ndarray) -> float:
    _, qd, _ = solver.samples(genome)
    return float(max(np.abs(qd[:, 0]).max(), np.abs(qd[:, -1]).max()))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(3, 12), st.floats(0.2, 3.0), st.floats(0.01, 10.0))
def test_rest_projection_holds_both_end_conditions_and_is_idempotent(seed, n, duration, scale):
    a = np.random.default_rng(seed).normal(0.0, scale, (5, n, 4))
    p = rest_projection(a, duration)
    coefficients = np.concatenate([np.zeros((5, 1, 4)), p], axis=1)
    for c in coefficients:
        qd = PolynomialTrajectory(c, duration, "rest").evaluate(np.array([0.0, duration]))[1]
        assert np.abs(qd).max() <= 1e-12 * max(1.0, np.abs(c).max() * n * max(1.0, duration) ** n)
    np.testing.assert_allclose(rest_projection(p, duration), p, atol=1e-13 * scale)
    # scaling a joint's coefficients (regularisation) keeps it on the plane
    np.testing.assert_allclose(rest_projection(0.3 * p, duration), 0.3 * p, atol=1e-13 * scale)


@pytest.mark.parametrize("algorithm", ["cga", "poly"])
@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_every_operator_keeps_rest_genomes_at_rest(arm, algorithm, seed):
    cfg = make_config({"algorithm": algorithm, "boundary": "rest", "population": 40, "samples": 12, "seed": 1}, arm)
    solver = ga_of(cfg, arm)
    rng = np.random.default_rng(seed)
    genome = solver.initialize(rng)
    assert _end_speeds(solver, genome) <= END_SPEED
    for _ in range(3):  # crossover then mutation, each with its repair, three generations
        genome = solver.vary(genome[rng.permutation(len(genome))], rng)
        assert _end_speeds(solver, genome) <= END_SPEED
    # and the representation the log keeps is at rest too
    traj = solver.representation(genome[0])
    qd = traj.evaluate(np.array([0.0, cfg.problem.duration]))[1]
    assert np.abs(qd).max() <= END_SPEED


def test_rest_runs_are_within_the_limits_and_differ_from_free(arm):
    free = make_config({"algorithm": "poly", "population": 20, "samples": 10}, arm)
    rest = make_config({"algorithm": "poly", "boundary": "rest", "population": 20, "samples": 10}, arm)
    rng = np.random.default_rng(0)
    g_rest = ga_of(rest, arm).initialize(rng)
    q = ga_of(rest, arm).samples(g_rest)[0]
    assert (q >= arm.lower - 1e-12).all() and (q <= arm.upper + 1e-12).all()
    g_free = ga_of(free, arm).initialize(np.random.default_rng(0))
    assert _end_speeds(ga_of(free, arm), g_free) > 1e-3


@pytest.mark.parametrize("k", [1, 2, 4])
def test_quadrature_weights_integrate_polynomials_of_degree_2k_minus_1_exactly(k):
    t, w = evaluation_nodes(7, 2.0, k)
    assert w.sum() == pytest.approx(1.0, abs=1e-14)
    assert (np.diff(t) > 0).all() and t[0] > 0 and t[-1] < 2.0
    for degree in range(2 * k):
        exact = 2.0**degree / (degree + 1)  # (1/T) int_0^T t^d dt
        assert (w * t**degree).sum() == pytest.approx(exact, rel=1e-12)


@pytest.mark.parametrize("boundary", ["free", "rest"])
def test_grid_operators_are_the_splines_values_at_the_nodes(boundary):
    rng = np.random.default_rng(2)
    samples = rng.normal(size=(3, 9, 4))
    grid = evaluation_grid(9, 1.5, boundary, 3)
    bc = "not-a-knot" if boundary == "free" else "clamped"
    spline = CubicSpline(time_grid(9, 1.5), samples, axis=1, bc_type=bc)
    for b, order in ((grid.b0, 0), (grid.b1, 1), (grid.b2, 2)):
        np.testing.assert_allclose(b @ samples, spline(grid.t, order), atol=1e-10)
    at_samples = evaluation_grid(9, 1.5, boundary, 0)
    np.testing.assert_array_equal(at_samples.b0, np.eye(9))
    np.testing.assert_allclose(at_samples.weights, 1 / 9)


@pytest.mark.parametrize("quadrature", [0, 3])
@pytest.mark.parametrize("lead", [(), (1,), (5,), (2, 3)])
def test_grid_apply_is_the_operators_products_for_any_batch(quadrature, lead):
    """One product for a batch of any shape gives each trajectory's b @ samples; on the samples' own grid q
    is the samples themselves."""
    rng = np.random.default_rng(3)
    samples = rng.normal(size=(*lead, 9, 4))
    grid = evaluation_grid(9, 1.5, "rest", quadrature)
    out = grid.apply(samples)
    for part, b in zip(out, (grid.b0, grid.b1, grid.b2), strict=True):
        assert part.shape == (*lead, len(grid.t), 4)
        np.testing.assert_allclose(part, np.einsum("mn,...nj->...mj", b, samples), rtol=1e-13, atol=1e-13)
    if quadrature == 0:
        assert out[0] is samples


def test_quadrature_torque_rms_is_the_integral_the_samples_alias(arm):
    """K = 4 nodes per segment give the dense (1 ms) torque RMS; the samples do not for a wiggly q(t)."""
    rng = np.random.default_rng(5)
    samples = np.radians([90, -30, 30, -20]) + np.cumsum(rng.normal(0, 0.15, (20, 4)), axis=0)
    samples[0] = np.radians([90, -30, 30, -20])
    traj = SplineTrajectory(samples, 1.0, "rest")
    grid = evaluation_grid(20, 1.0, "rest", 4)
    quad = float(arm.torque_rms(grid.b0 @ samples, grid.b1 @ samples, grid.b2 @ samples, grid.weights))
    dense = dense_torque_rms(arm, traj, 1e-4)
    assert quad == pytest.approx(dense, rel=1e-5)
    at_samples = evaluation_grid(20, 1.0, "rest", 0)
    sampled = float(arm.torque_rms(samples, at_samples.b1 @ samples, at_samples.b2 @ samples))
    assert abs(sampled - dense) > 1e-3 * dense


def test_polynomial_ga_scores_on_the_quadrature_nodes(arm):
    cfg = make_config({"algorithm": "poly", "quadrature": 2, "population": 6, "samples": 8}, arm)
    solver = ga_of(cfg, arm)
    genome = solver.initialize(np.random.default_rng(0))
    q, qd, _ = solver.trajectories(genome)
    t, _ = evaluation_nodes(8, 1.0, 2)
    assert q.shape == (6, len(t), 4)
    v0, v1, _ = polynomial_basis(t, cfg.params.coefficients)
    coefficients = np.concatenate([np.broadcast_to(cfg.problem.start, (6, 1, 4)), genome], axis=1)
    np.testing.assert_allclose(q, v0 @ coefficients, atol=1e-12)
    np.testing.assert_allclose(qd, v1 @ coefficients, atol=1e-12)


def test_bad_boundary_and_quadrature_are_refused(arm):
    from ikbench.errors import InputError

    with pytest.raises(InputError, match="boundary must be one of free, rest"):
        make_config({"boundary": "loose"}, arm)
    with pytest.raises(InputError, match="quadrature must be 0"):
        make_config({"quadrature": -1}, arm)
    with pytest.raises(InputError, match="quadrature must be 0"):
        make_config({"quadrature": 100}, arm)
    with pytest.raises(InputError, match="coefficients must be >= 3 with boundary rest"):
        make_config({"algorithm": "poly", "boundary": "rest", "coefficients": 2}, arm)
