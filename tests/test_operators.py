"""Genetic operators and the two solvers' variation: fixed entries, limits, smoothness."""

import numpy as np
import pytest
from algorithms import algorithm_of
from hypothesis import given, settings
from hypothesis import strategies as st

from ikbench.config import make_config
from ikbench.operators import (
    cga_crossover,
    cga_initialize,
    cga_mutate,
    gaussian_mutation,
    regularize,
    repair,
    sbx_crossover,
)
from ikbench.trajectory import polynomial_basis, time_grid


@pytest.fixture
def cga(arm):
    return algorithm_of(make_config({"population": 40, "samples": 12}, arm), arm).variation


@pytest.fixture
def poly(arm):
    return algorithm_of(make_config({"algorithm": "poly", "population": 40}, arm), arm).variation


def test_cga_fixed_entries_and_limits_survive_every_operator(cga, arm):
    rng = np.random.default_rng(0)
    genome = cga.initialize(rng)
    for _ in range(20):
        for g in (genome, genome := cga.vary(genome[rng.permutation(len(genome))], rng)):
            np.testing.assert_array_equal(g[:, 0, :], np.broadcast_to(cga.encoding.start, (len(g), 4)))
            np.testing.assert_array_equal(g[:, -1, 0], np.arctan2(1.0, 1.0))  # target (1, 1, 2)
            assert (g >= arm.lower).all() and (g <= arm.upper).all()
    # the free final angles do move
    assert np.ptp(genome[:, -1, 1:], axis=0).min() > 0


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 9), st.integers(2, 12), st.integers(0, 2**32 - 1), st.booleans())
def test_repair_is_saturation_then_the_fixed_entries_to_the_bit(pop, samples, seed, strided):
    """(26) then the fixed entries, as the plain formula gives them, signed zeros, NaN and strided genomes included."""
    rng = np.random.default_rng(seed)
    genome = rng.normal(0.0, 2.0, (2 * pop if strided else pop, samples, 4))
    genome[rng.random(genome.shape) < 0.1] = -0.0
    genome[rng.random(genome.shape) < 0.1] = 0.0
    genome[rng.random(genome.shape) < 0.02] = np.nan
    genome = genome[::2] if strided else genome
    lower, upper = rng.uniform(-1.5, 0.0, 4), rng.uniform(0.0, 1.5, 4)
    lower[0] = 0.0  # bounds at zero: -0.0 saturates to +0.0 below, +0.0 to -0.0 above, as np.clip gives them
    lower[1], upper[1] = -1.0, -0.0
    fixed = rng.random((samples, 4)) < 0.3
    values = rng.normal(size=(samples, 4))
    before = genome.copy()
    out = repair(genome, lower, upper, fixed, values)
    want = np.where(fixed, values, np.clip(genome, lower, upper))
    np.testing.assert_array_equal(out.view(np.int64), want.view(np.int64))
    np.testing.assert_array_equal(genome, before)  # the input is left alone


def test_cga_on_a_target_on_the_vertical_axis_keeps_theta1(arm):
    cfg = make_config({"population": 10, "target": [0.0, 0.0, 2.5]}, arm)
    genome = algorithm_of(cfg, arm).variation.initialize(np.random.default_rng(1))
    np.testing.assert_array_equal(genome[:, -1, 0], cfg.problem.start[0])


def test_crossing_identical_parents_returns_them():
    rng = np.random.default_rng(2)
    row = rng.normal(size=(1, 10, 4))
    parents = np.repeat(row, 6, axis=0)
    np.testing.assert_allclose(cga_crossover(rng, parents, 1.0, 1.0), parents, atol=1e-15)
    genes = np.repeat(rng.normal(size=(1, 40)), 6, axis=0)
    np.testing.assert_allclose(sbx_crossover(rng, genes, 1.0, 1.0, 2.0), genes, atol=1e-14)


def test_crossover_mixes_smoothly_from_one_parent_to_the_other():
    rng = np.random.default_rng(3)
    a = np.zeros((1, 20, 4))
    b = np.ones((1, 20, 4))
    children = cga_crossover(rng, np.concatenate([a, b]), 1.0, 1.0)
    # W is a tanh step in [0, 1]: children lie between the parents and sum to them
    assert (children >= 0).all() and (children <= 1).all()
    np.testing.assert_allclose(children[0] + children[1], 1.0)
    assert (np.diff(children[1], axis=0) >= -1e-15).all()  # monotone step from parent a to b


def test_probability_zero_operators_change_nothing():
    rng = np.random.default_rng(4)
    g = rng.normal(size=(8, 10, 4))
    np.testing.assert_array_equal(cga_crossover(rng, g, 0.0, 1.0), g)
    np.testing.assert_array_equal(cga_mutate(rng, g, 1.0, 0.0), g)
    x = rng.normal(size=(8, 12))
    np.testing.assert_array_equal(sbx_crossover(rng, x, 1.0, 0.0, 2.0), x)
    np.testing.assert_array_equal(gaussian_mutation(rng, x, 0.0, 1.0, 0.1), x)


def test_cga_mutation_keeps_rows_smooth():
    rng = np.random.default_rng(5)
    n = 20
    start = np.zeros(4)
    g = cga_initialize(rng, 200, start, np.zeros(4), np.ones(4, bool), -np.ones(4), np.ones(4), n)
    mutated = cga_mutate(rng, g, 1.0, 1.0)
    changed = np.abs(mutated - g).max(axis=1) > 0
    assert changed.mean() > 0.9
    spread = g.max(axis=1) - g.min(axis=1)
    # alpha M with |alpha| <= range and sigma >= 1: a Gaussian bump's second difference
    # is at most its peak curvature 1/sigma^2 <= 1, so rows stay as smooth as that bound
    second = np.abs(np.diff(mutated, 2, axis=1)).max(axis=1)
    bound = np.abs(np.diff(g, 2, axis=1)).max(axis=1) + spread * 1.0 + 1e-12
    assert (second <= bound).all()
    # and much smoother than pointwise noise of the same size would be
    noisy = g + rng.uniform(-1, 1, g.shape) * spread[:, None, :]
    assert np.median(np.abs(np.diff(mutated, 2, axis=1))) < 0.2 * np.median(np.abs(np.diff(noisy, 2, axis=1)))


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.1, 5.0))
def test_regularization_keeps_curves_in_limits(seed, scale):
    rng = np.random.default_rng(seed)
    lower, upper = np.radians([-180, -90, -90, -90]), np.radians([180, 90, 90, 90])
    start = np.radians([90, -30, 30, -20])
    basis = polynomial_basis(time_grid(20, 1.0), 10)[0][:, 1:]
    a = rng.uniform(-scale, scale, (30, 10, 4))
    reg = regularize(a, start, basis, lower, upper)
    q = start + basis @ reg
    assert (q >= lower - 1e-12).all() and (q <= upper + 1e-12).all()
    # scaling only: each joint's coefficients keep their direction, by a factor in [0, 1]
    ratio = np.linalg.norm(reg, axis=1) / np.linalg.norm(a, axis=1)
    assert (ratio <= 1 + 1e-12).all() and (ratio >= 0).all()


def test_regularization_leaves_in_limit_curves_alone():
    rng = np.random.default_rng(6)
    basis = polynomial_basis(time_grid(20, 1.0), 10)[0][:, 1:]
    a = rng.uniform(-0.01, 0.01, (10, 10, 4))
    start = np.zeros(4)
    np.testing.assert_array_equal(regularize(a, start, basis, -np.ones(4), np.ones(4)), a)


def test_poly_start_is_fixed_and_samples_stay_in_limits(poly, arm):
    rng = np.random.default_rng(7)
    genome = poly.initialize(rng)
    for _ in range(10):
        genome = poly.vary(genome, rng)
        q, _, _ = poly.encoding.trajectories(genome)
        np.testing.assert_allclose(q[:, 0], np.broadcast_to(poly.encoding.start, (len(q), 4)), atol=1e-15)
        assert (q >= arm.lower - 1e-12).all() and (q <= arm.upper + 1e-12).all()
    traj = poly.encoding.representation(genome[0])
    np.testing.assert_allclose(traj.evaluate(time_grid(20, 1.0))[0], q[0], atol=1e-12)


def test_sbx_children_spread_around_the_parents():
    rng = np.random.default_rng(8)
    parents = np.tile(np.array([[0.0], [1.0]]), (500, 1))
    children = sbx_crossover(rng, parents, 1.0, 1.0, 2.0)
    c1, c2 = children[0::2, 0], children[1::2, 0]
    np.testing.assert_allclose(c1 + c2, 1.0, atol=1e-12)  # SBX preserves the parents' mean
    assert 0.3 < np.mean((c1 > 0) & (c1 < 1)) < 1.0  # mostly between them, sometimes beyond


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 700), st.integers(0, 2**31 - 1), st.sampled_from([-1.0, 1.0]))
def test_vectorised_tournament_is_deaps_exactly(n, seed, weight):
    """The loop's tournament draws what DEAP's selTournament draws, from the same stream, and leaves it
    in the same state: seeded runs keep their numbers."""
    from ikbench.solvers.base import DeapRandom
    from ikbench.solvers.ga import deap_types

    _, individual = deap_types(weight)
    values = np.random.default_rng(seed).integers(0, 10, n).astype(float)  # ties on purpose
    population = []
    for i, v in enumerate(values):
        ind = individual([i])
        ind.fitness.values = (v,)
        population.append(ind)
    deap_way, ours = DeapRandom(seed), DeapRandom(seed)
    for _ in range(3):
        expected = [ind[0] for ind in deap_way.tournament(population, 3)]
        assert ours.tournament_indices(weight * values, 3).tolist() == expected
    assert ours._random.getstate() == deap_way._random.getstate()
