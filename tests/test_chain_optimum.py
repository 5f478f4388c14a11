"""The reference optimum on any arm: one transcription for the 4-DOF arm and every chain, whose gradient is
exact, whose chain version refines to the closed form's optimum, and whose multi-start search
(:func:`ikbench.optimize.optimize`) reaches the target on a planar chain and the Panda."""

import numpy as np
import pytest

from ikbench.arm import Arm
from ikbench.chain import Chain
from ikbench.config import make_config
from ikbench.errors import InputError
from ikbench.optimize import optimize
from ikbench.optimize.transcription import Transcription, refine
from ikbench.problem import Problem
from ikbench.trajectory import blend, time_grid


def test_on_the_4dof_arm_the_chain_refines_to_the_closed_forms_optimum():
    arm = Arm.load()
    p = make_config({"boundary": "rest", "energy": "torque-rms", "quadrature": 4, "samples": 8}).problem
    chain_tr = Transcription(Chain.from_xml(arm.xml), p)
    final = np.array([0.463648, 0.8, -0.6, -0.4])  # near the report's target
    samples = blend(np.asarray(p.start), final[None], time_grid(p.samples, p.duration), "rest")[0]
    ours, theirs = refine(chain_tr, samples), refine(Transcription(arm, p), samples)
    assert ours.energy == pytest.approx(theirs.energy, rel=1e-8) and ours.violation <= 1e-9
    assert np.abs(ours.samples - theirs.samples).max() <= 1e-6


def test_the_objective_gradient_and_the_reach_jacobian_are_exact_on_a_chain():
    chain = Chain.shipped("ur5e")
    home = chain.home()
    problem = Problem(tuple(home), tuple(chain.effector(home + 0.3)), 8, 1.0, "rest", "torque-rms", 4)
    tr = Transcription(chain, problem)
    rng = np.random.default_rng(2)
    x = tr.x_of(np.linspace(home, home + 0.4, 8)) + 0.01 * rng.normal(size=7 * 6)
    _, grad = tr.objective(x, None)
    d, h = rng.normal(size=x.shape), 1e-6
    numeric = (tr.objective(x + h * d, None)[0] - tr.objective(x - h * d, None)[0]) / (2 * h)
    assert grad @ d == pytest.approx(numeric, rel=1e-6)
    reach = (tr.reach(x + h * d) - tr.reach(x - h * d)) / (2 * h)
    assert np.allclose(tr.reach_jacobian(x) @ d, reach, rtol=1e-6, atol=1e-9)
    residuals = tr.torque_jacobian(tr.samples_of(x))  # r . r = tau_RMS^2: its Gauss-Newton gradient is exact
    tau = np.sqrt(tr.grid.weights)[:, None] * chain.torques(*tr.on_grid(tr.samples_of(x)))
    assert np.allclose((2 * residuals.T @ tau.ravel())[6:], grad, rtol=1e-8, atol=1e-8)  # the start is fixed


@pytest.mark.parametrize("name", ["panda", "planar-5"])
def test_the_simple_energys_smoothed_objective_has_its_exact_gradient_on_a_chain(name):
    chain = Chain.shipped(name)
    home = chain.home()
    problem = Problem(tuple(home), tuple(chain.effector(home + 0.3)), 8, 1.0, "rest", "simple", 4)
    tr = Transcription(chain, problem)
    rng = np.random.default_rng(4)
    x = tr.x_of(np.linspace(home, home + 0.4, 8)) + 0.01 * rng.normal(size=7 * chain.joints)
    scale = float(tr.energy(tr.samples_of(x)))
    for width in problem.energy_kind.widths(scale, chain)[:3]:  # the widths a refinement tightens through
        value, grad = tr.objective(x, width)
        # the narrowest width curves sharply: central differences' error goes as h^2
        d, h = rng.normal(size=x.shape), 1e-8
        numeric = (tr.objective(x + h * d, width)[0] - tr.objective(x - h * d, width)[0]) / (2 * h)
        assert grad @ d == pytest.approx(numeric, rel=1e-6)
        assert value >= scale  # sqrt(d^2 + w^2) >= |d|: the smoothed energy bounds the true one from above


def test_a_planar_chain_keeps_the_two_reach_rows_its_effector_moves_in_and_refuses_a_target_off_its_plane():
    chain = Chain.shipped("planar-3")
    problem = Problem((0.2, 0.3, 0.1), (0.3, 0.0, 0.6), 10, 1.0, "rest", "torque-rms", 4)
    assert Transcription(chain, problem).rows.tolist() == [0, 2]
    with pytest.raises(InputError, match="off the plane the effector of planar-3 moves in"):
        Transcription(chain, Problem((0.2, 0.3, 0.1), (0.3, 0.1, 0.6), 10, 1.0, "rest", "torque-rms", 4))


@pytest.mark.slow  # a few seconds
@pytest.mark.parametrize("energy", ["torque-rms", "simple"])
def test_a_planar_chain_optimum_reaches_and_beats_its_baseline(energy):
    chain = Chain.shipped("planar-3")
    problem = Problem((0.2, 0.3, 0.1), (0.3, 0.0, 0.6), 10, 1.0, "rest", energy, 4)
    best = optimize(chain, problem, starts=3)
    assert best.constraint_violation <= 1e-9 and best.status == "converged"
    assert ((best.samples >= chain.lower - 1e-12) & (best.samples <= chain.upper + 1e-12)).all()
    assert best.energy < best.baseline.energy
    tr = Transcription(chain, problem)
    assert best.energy == pytest.approx(float(tr.energy(best.samples)), rel=1e-12)  # the true energy, unsmoothed


@pytest.mark.slow
def test_the_panda_optimum_reaches_its_target():
    chain = Chain.shipped("panda")
    home = chain.home()
    target = tuple(chain.effector(home + np.array([0.5, 0.3, 0, 0.2, 0, -0.3, 0])))
    best = optimize(chain, Problem(tuple(home), target, 20, 1.0, "rest", "torque-rms", 4), starts=4)
    assert best.constraint_violation <= 1e-9 and 5.0 < best.energy < best.baseline.energy
