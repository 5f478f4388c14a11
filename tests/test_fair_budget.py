"""A fair budget (issue 33): derivatives and constraints cost what an evaluation costs, are refused once the
budget is spent, check their input as strictly as an evaluation; x0 reaches in every formulation."""

import numpy as np
import pytest

from ikbench.evaluation import BudgetExhausted
from ikbench.suite.instance import FORMULATIONS, Instance


@pytest.fixture
def constrained():
    return Instance(3, "constrained", budget=10)


def test_a_value_and_its_derivatives_at_one_point_cost_one_evaluation(constrained):
    x = constrained.x0
    constrained(x)
    constrained.gradient(x)
    constrained.constraint(x.copy())  # the same point, another array
    constrained.constraint_jacobian(x)
    assert constrained.evaluations == 1


def test_derivatives_at_new_points_are_paid_and_end_with_the_budget(constrained):
    rng = np.random.default_rng(1)
    points = [
        np.clip(
            constrained.x0 + 0.01 * rng.standard_normal(constrained.dimension), constrained.lower, constrained.upper
        )
        for _ in range(11)
    ]
    for k, x in enumerate(points[:10]):
        constrained.gradient(x)  # a projected-gradient loop pays for each step
        constrained.constraint(x)  # paid with the gradient at x
        assert constrained.evaluations == k + 1
    for call in (constrained.gradient, constrained.constraint, constrained.constraint_jacobian):
        with pytest.raises(BudgetExhausted):
            call(points[10])
    constrained.constraint_jacobian(points[9])  # the last paid point's derivatives stay free
    assert constrained.evaluations == 10


@pytest.mark.parametrize("method", ["gradient", "constraint", "constraint_jacobian"])
@pytest.mark.parametrize(
    ("x", "message"),
    [
        (np.zeros(3), r"x must be one point \(76,\), got shape \(3,\)"),
        (np.zeros((2, 76)), r"got shape \(2, 76\)"),
        (np.full(76, np.nan), "NaN or infinite"),
    ],
)
def test_derivatives_check_their_input_and_count_nothing_for_a_bad_one(constrained, method, x, message):
    assert constrained.dimension == 76
    with pytest.raises(ValueError, match=message):
        getattr(constrained, method)(x)
    assert constrained.evaluations == 0


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("key", [0, 13, 27])
def test_x0_reaches_the_target_in_every_formulation(formulation, key):
    instance = Instance(key, formulation, budget=1)
    _, distance = instance.evaluate(instance.x0)
    assert distance[0] <= 1e-9 and instance.best_x is not None  # a reaching point: on the anytime record
