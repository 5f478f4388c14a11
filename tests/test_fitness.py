"""Fitness (21)-(24): each form ranks a better individual better."""

import numpy as np
import pytest

from ikbench.fitness import Objective


@pytest.mark.parametrize("form", ["mse", "inverse", "correntropy"])
@pytest.mark.parametrize("energy", ["simple", "torque-rms"])
def test_each_fitness_ranks_the_better_individual_better(form, energy):
    obj = Objective(form, energy, 0.01, np.array([1.0, 1.0, 2.0]), 5.0, 100.0)
    error = np.array([0.5, 0.01, 0.01, 0.5])
    energies = np.array([40.0, 40.0, 10.0, 10.0])
    f = obj.combine(error, energies)
    sign = 1 if obj.maximise else -1
    assert sign * f[1] > sign * f[0]  # smaller error, same energy
    assert sign * f[2] > sign * f[1]  # same error, smaller energy
    assert obj.best_index(f) == 2


def test_fitness_values_by_the_equations():
    e, E, lam = np.array([0.04]), np.array([30.0]), 0.1
    t = np.zeros(3)
    assert Objective("mse", "simple", lam, t).combine(e, E) == pytest.approx(0.9 * 0.04 + 0.1 * 30)
    assert Objective("inverse", "simple", lam, t).combine(e, E) == pytest.approx(0.9 / 1.04 + 0.1 / 31)
    c = Objective("correntropy", "simple", lam, t, 5.0, 100.0).combine(e, E)
    assert c == pytest.approx(0.9 * np.exp(-0.04 / 50) + 0.1 * np.exp(-900 / 20000))
    assert Objective("mse", "simple", lam, t).sign == -1.0
    assert Objective("inverse", "simple", lam, t).sign == 1.0


def test_evaluate_scores_a_population_in_one_call(arm):
    rng = np.random.default_rng(0)
    q = rng.uniform(arm.lower, arm.upper, (7, 20, 4))
    qd, qdd = rng.normal(size=(2, 7, 20, 4))
    target = np.array([1.0, 1.0, 2.0])
    scores = Objective("mse", "torque-rms", 0.001, target).evaluate(arm, q[:, -1], q, qd, qdd)
    np.testing.assert_allclose(scores.error, ((arm.effector(q[:, -1]) - target) ** 2).sum(-1))
    np.testing.assert_allclose(scores.energy, arm.torque_rms(q, qd, qdd))
    np.testing.assert_allclose(scores.fitness, 0.999 * scores.error + 0.001 * scores.energy)


@pytest.mark.parametrize("energy", ["simple", "torque-rms"])
def test_energies_take_the_known_optimised_energy_and_compute_the_other(arm, energy):
    """A new best's optimised energy is its batch's; energies() reuses it and computes only the other one."""
    rng = np.random.default_rng(1)
    q = rng.uniform(arm.lower, arm.upper, (5, 20, 4))
    qd, qdd = rng.normal(size=(2, 5, 20, 4))
    obj = Objective("mse", energy, 0.01, np.array([1.0, 1.0, 2.0]))
    simple, rms = obj.energies(arm, q, qd, qdd)
    np.testing.assert_array_equal(simple, arm.simple_energy(q, qd))
    np.testing.assert_array_equal(rms, arm.torque_rms(q, qd, qdd))
    # A marker in place of the optimised energy shows which one is taken, and that the other is computed.
    marker = np.full(5, -1.0)
    simple_known, rms_known = obj.energies(arm, q, qd, qdd, marker)
    if energy == "simple":
        np.testing.assert_array_equal(simple_known, marker)
        np.testing.assert_array_equal(rms_known, rms)
    else:
        np.testing.assert_array_equal(rms_known, marker)
        np.testing.assert_array_equal(simple_known, simple)
    # The batch's own optimised energy gives the same numbers as computing both.
    for got, want in zip(obj.energies(arm, q, qd, qdd, obj.energy_of(arm, q, qd, qdd)), (simple, rms), strict=True):
        np.testing.assert_array_equal(got, want)
