"""The reference optimum on any chain (issue 34, a first step): the chain's transcription matches the 4-DOF
arm's, its gradient is exact, and the multi-start search reaches the target on a planar chain and the Panda."""

import numpy as np
import pytest
from test_chain import MODELS

from ikbench.arm import Arm
from ikbench.chain import Chain, planar_chain_xml
from ikbench.config import make_config
from ikbench.optimize.chain import ChainProblem, ChainTranscription, chain_optimum
from ikbench.optimize.transcription import Transcription, refine
from ikbench.trajectory import blend, time_grid


def test_on_the_4dof_arm_the_chain_refines_to_the_closed_forms_optimum():
    arm = Arm.load()
    p = make_config({"boundary": "rest", "energy": "torque-rms", "quadrature": 4, "samples": 8}).problem
    chain_tr = ChainTranscription(Chain.from_xml(arm.xml), ChainProblem(p.start, p.target, p.samples, p.duration, 4))
    final = np.array([0.463648, 0.8, -0.6, -0.4])  # near the report's target
    samples = blend(np.asarray(p.start), final[None], time_grid(p.samples, p.duration), "rest")[0]
    ours, theirs = refine(chain_tr, samples), refine(Transcription(arm, p), samples)
    assert ours.energy == pytest.approx(theirs.energy, rel=1e-8) and ours.violation <= 1e-9
    assert np.abs(ours.samples - theirs.samples).max() <= 1e-6


def test_the_objective_gradient_and_the_reach_jacobian_are_exact():
    chain = Chain.from_xml((MODELS / "ur5e.xml").read_text(), "attachment_site")
    home = chain.home()
    tr = ChainTranscription(chain, ChainProblem(tuple(home), tuple(chain.effector(home + 0.3)), samples=8))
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


def test_a_planar_chain_optimum_reaches_and_beats_its_start():
    chain = Chain.from_xml(planar_chain_xml(3))
    problem = ChainProblem((0.2, 0.3, 0.1), (0.3, 0.0, 0.6), samples=10)
    best = chain_optimum(chain, problem, starts=3)
    start = ChainTranscription(chain, problem)
    assert best.violation <= 1e-9 and best.success
    assert ((best.samples >= chain.lower - 1e-12) & (best.samples <= chain.upper + 1e-12)).all()
    straight = blend(np.asarray(problem.start), best.samples[-1][None], time_grid(10, 1.0), "rest")[0]
    assert best.energy < float(start.energy(straight))


@pytest.mark.slow
def test_the_panda_optimum_reaches_its_target():
    chain = Chain.from_xml((MODELS / "panda.xml").read_text(), "attachment_site")
    home = chain.home()
    target = tuple(chain.effector(home + np.array([0.5, 0.3, 0, 0.2, 0, -0.3, 0])))
    best = chain_optimum(chain, ChainProblem(tuple(home), target), starts=2)
    assert best.violation <= 1e-9 and 5.0 < best.energy < 40.0
