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
