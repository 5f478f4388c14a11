"""ikbench optimize: exact gradients, IK, optimality (KKT-level checks), two start sets agreeing, grading, cache."""

import itertools
import json

import numpy as np
import pytest
from commands import cli

from ikbench import Arm
from ikbench.config import make_config
from ikbench.grading import cache_key, grade, reference_optimum
from ikbench.inverse import ik_set
from ikbench.optimize import DEFAULT_STARTS, Transcription, baseline, optimize, search_size
from ikbench.optimize.starts import limit_kicks
from ikbench.problem import Problem
from ikbench.run import evolve, optimize_run
from ikbench.runlog import read_run
from ikbench.validate import validate

START = tuple(np.radians([90.0, -30.0, 30.0, -20.0]))
SMALL = {"samples": 8, "duration": 1.0}


def _problem(**kw) -> Problem:
    return Problem(START, (1.0, 1.0, 2.0), **{**SMALL, "boundary": "rest", "energy": "torque-rms", **kw})


@pytest.mark.parametrize("target", [(1.0, 1.0, 2.0), (1.2, -0.8, 0.9), (0.0, 0.0, 2.5), (-1.5, 0.3, -0.6)])
def test_ik_set_reaches_the_target_within_the_limits(arm, target):
    s = ik_set(arm, np.array(target), START[0])
    assert len(s.q) > 10
    np.testing.assert_allclose(arm.effector(s.q), np.broadcast_to(target, (len(s.q), 3)), atol=1e-12)
    assert (s.q >= arm.lower - 1e-12).all() and (s.q <= arm.upper + 1e-12).all()
    assert set(np.unique(s.elbow)) <= {1.0, -1.0}


@pytest.mark.parametrize("energy", ["torque-rms", "simple"])
@pytest.mark.parametrize("quadrature", [0, 3])
def test_gradients_are_exact(arm, energy, quadrature):
    tr = Transcription(arm, _problem(energy=energy, quadrature=quadrature))
    x = tr.x_of(START + np.random.default_rng(1).normal(0, 0.3, (8, 4)))

    def f(y):
        return tr.objective(y, None if energy == "torque-rms" else 0.05)

    value, grad = f(x)
    h = 1e-6
    for i in range(0, len(x), 5):
        e = np.zeros_like(x)
        e[i] = h
        fd = (f(x + e)[0] - f(x - e)[0]) / (2 * h)
        assert grad[i] == pytest.approx(fd, rel=1e-6, abs=1e-6 * max(1.0, abs(value)))
    # the reach Jacobian too
    jac = tr.reach_jacobian(x)
    for i in range(len(x) - 4, len(x)):
        e = np.zeros_like(x)
        e[i] = h
        np.testing.assert_allclose(jac[:, i], (tr.reach(x + e) - tr.reach(x - e)) / (2 * h), atol=1e-8)
    # and the objective is the energy: tau_RMS^2, or the simple energy as eps -> 0
    samples = tr.samples_of(x)
    if energy == "torque-rms":
        assert value == pytest.approx(float(tr.energy(samples)) ** 2, rel=1e-12)
        # the residual Jacobian (the preconditioner's) against that gradient: d (r . r) / d x = 2 J^T r
        q, qd, qdd = tr.on_grid(samples)
        r = (np.sqrt(tr.grid.weights)[:, None] * arm.torques(q, qd, qdd)).ravel()
        np.testing.assert_allclose(2.0 * tr.torque_jacobian(samples)[:, 4:].T @ r, grad, rtol=1e-10, atol=1e-10)
    else:
        assert tr.objective(x, 1e-9)[0] == pytest.approx(float(tr.energy(samples)), rel=1e-6)


@pytest.fixture(scope="module")
def rest_optimum():
    return optimize(Arm.load(), _problem(quadrature=4), starts=10, seed=0)


def test_optimum_reaches_the_target_and_is_a_constrained_minimum(arm, rest_optimum):
    opt = rest_optimum
    assert opt.status == "converged" and opt.error <= 1e-12 and opt.constraint_violation <= 1e-6
    assert (opt.samples >= arm.lower - 1e-12).all() and (opt.samples <= arm.upper + 1e-12).all()
    np.testing.assert_allclose(opt.samples[0], START)
    assert opt.energy < opt.baseline.energy
    tr = Transcription(arm, opt.problem)
    x = tr.x_of(opt.samples)
    _, grad = tr.objective(x, None)
    # first order: the gradient projected on the constraint's tangent space vanishes (no active bounds here)
    free = (x > tr.lower + 1e-6) & (x < tr.upper - 1e-6)
    jac = tr.reach_jacobian(x)[:, free]
    g = grad[free]
    projected = g - jac.T @ np.linalg.lstsq(jac.T, g, rcond=None)[0]
    assert np.linalg.norm(projected) <= 1e-4 * np.linalg.norm(g)
    # no feasible descent: small random moves along the constraint manifold (the last sample
    # pulled back onto the target by Newton steps) never lower the energy
    rng = np.random.default_rng(0)
    for _ in range(20):
        y = x.copy()
        y[free] += 1e-3 * rng.normal(size=free.sum())
        for _ in range(5):
            j = tr.reach_jacobian(y)[:, -4:]
            y[-4:] -= np.linalg.lstsq(j, tr.reach(y), rcond=None)[0]
        assert np.linalg.norm(tr.reach(y)) < 1e-12
        assert tr.energy(tr.samples_of(y)) >= opt.energy * (1 - 1e-9)


def test_preconditioning_whitens_the_curvature_and_both_variables_find_the_same_optimum(arm, rest_optimum):
    from ikbench.optimize.transcription import _preconditioner, refine

    tr = Transcription(arm, rest_optimum.problem)
    x = tr.x_of(rest_optimum.samples)
    scale = tr.objective(x, None)[0]
    p = _preconditioner(tr, x, scale)
    jac = tr.torque_jacobian(rest_optimum.samples)[:, 4:]
    h = 2.0 * jac.T @ jac / scale
    h += 1e-6 * np.trace(h) / len(h) * np.eye(len(h))  # the floor for directions of no curvature
    assert np.abs(p.T @ h @ p - np.eye(len(x))).max() <= 1e-8
    # from a start near the optimum, SLSQP in preconditioned and in plain variables agree
    start = rest_optimum.samples + np.random.default_rng(1).normal(0.0, 1e-2, rest_optimum.samples.shape)
    start[0] = rest_optimum.samples[0]
    plain, whitened_run = refine(tr, start, precondition=False), refine(tr, start)
    assert plain.energy == pytest.approx(rest_optimum.energy, rel=1e-7)
    assert whitened_run.energy == pytest.approx(rest_optimum.energy, rel=1e-7)
    assert whitened_run.violation <= 1e-9 and whitened_run.iterations < plain.iterations


def test_two_start_sets_agree_on_the_optimum(arm, rest_optimum):
    """Another seed draws other random detours: the same best optimum (the physical, quadrature problem)."""
    other = optimize(arm, rest_optimum.problem, starts=10, seed=7)
    assert other.energy == pytest.approx(rest_optimum.energy, rel=1e-4)
    assert rest_optimum.local_optima >= 2  # the problem is multimodal: the search saw other basins


def test_worker_processes_give_the_same_optimum_and_log_every_refinement(arm):
    problem = _problem(quadrature=4)
    seen: list[tuple[int, float]] = []
    one = optimize(arm, problem, starts=4, seed=3)
    two = optimize(arm, problem, starts=4, seed=3, workers=2, on_start=lambda i, r: seen.append((i, r.energy)))
    # the same refinements (BLAS threads differ between the processes: equal to round-off)
    assert two.energy == pytest.approx(one.energy, rel=1e-9) and np.allclose(two.samples, one.samples, atol=1e-6)
    assert (two.refinements, two.local_optima) == (one.refinements, one.local_optima)
    assert sorted(i for i, _ in seen) == list(range(two.refinements))


@pytest.mark.slow  # a few seconds: the fast subset keeps its margin under 60 s on a loaded machine
def test_free_optimum_is_far_below_rest(arm, rest_optimum):
    """The report's free boundary lets the arm start moving: its optimum is not physical (SPEC)."""
    free = optimize(arm, _problem(boundary="free"), starts=4)
    assert free.constraint_violation <= 1e-6
    assert free.energy < 0.5 * rest_optimum.energy


@pytest.mark.slow  # a few seconds
def test_simple_energy_optimum_reports_the_true_value(arm):
    opt = optimize(arm, _problem(energy="simple"), starts=2)
    tr = Transcription(arm, opt.problem)
    assert opt.energy == pytest.approx(float(arm.simple_energy(*tr.on_grid(opt.samples)[:2])), rel=1e-12)
    assert opt.energy <= opt.baseline.energy and opt.constraint_violation <= 1e-6


def test_baseline_is_the_best_interpolated_ik_configuration(arm):
    tr = Transcription(arm, _problem())
    ik = ik_set(arm, tr.target, START[0])
    b = baseline(tr, ik)
    assert b.error < 1e-24 and b.torque_rms == b.energy
    t = np.linspace(0, 1, 8)
    s = t * t * (3 - 2 * t)
    for q in ik.q[::25]:
        candidate = START + (q - START) * s[:, None]
        assert tr.energy(candidate) >= b.energy - 1e-12


@pytest.mark.slow  # a few seconds: the fast subset keeps its margin under 60 s on a loaded machine
def test_reference_cache_is_keyed_by_every_problem_setting_and_the_model(arm, tmp_path, monkeypatch):
    monkeypatch.setenv("IKBENCH_CACHE", str(tmp_path / "cache"))
    p = _problem()
    first = reference_optimum(arm, p, starts=2)
    again = reference_optimum(arm, p, starts=2)
    assert not first["cached"] and again["cached"] and again["energy"] == first["energy"]
    keys = {cache_key(p, arm, 2, 0)}
    for change in (
        {"target": (1.2, -0.8, 0.9)},
        {"samples": 9},
        {"duration": 1.5},
        {"boundary": "free"},
        {"energy": "simple"},
        {"quadrature": 2},
    ):
        keys.add(cache_key(Problem(**{**p.__dict__, **change}), arm, 2, 0))
    keys.add(cache_key(p, arm, 3, 0))
    heavier = Arm.from_xml(arm.xml.replace('mass="1.0"', 'mass="1.5"', 1))
    keys.add(cache_key(p, heavier, 2, 0))
    assert len(keys) == 9
    changed = reference_optimum(arm, Problem(**{**p.__dict__, "duration": 1.5}), starts=2)
    assert not changed["cached"]


def test_grade_flags_results_that_miss_the_target():
    ref = {"energy": 40.0, "samples": [], "problem": {}, "baseline": {"energy": 60.0}}
    near = grade(44.0, 0.5, ref)
    assert near["optimality_ratio"] == pytest.approx(1.1) and near["comparable"] and "note" not in near
    far = grade(30.0, 50.0, ref)
    assert not far["comparable"] and "50.0 mm" in far["note"]


def test_evolve_reference_grades_the_run(arm, tmp_path, monkeypatch):
    monkeypatch.setenv("IKBENCH_CACHE", str(tmp_path / "cache"))
    cfg = make_config(
        {"population": 30, "generations": 5, "boundary": "rest", "energy": "torque-rms", "starts": 2, **SMALL}, arm
    )
    summary = evolve(cfg, tmp_path / "run", arm, figures=False, reference=True)
    ref = summary["reference"]
    assert ref["optimality_ratio"] == pytest.approx(summary["torque_rms"] / ref["energy"])
    assert ref["comparable"] == (summary["distance_mm"] <= 1.0)
    assert ref["baseline"]["energy"] > ref["energy"]
    assert read_run(summary["log"]).result["reference"]["optimality_ratio"] == ref["optimality_ratio"]


@pytest.mark.slow  # a few seconds: the fast subset keeps its margin under 60 s on a loaded machine
@pytest.mark.parametrize("quadrature", [0, 4])
def test_optimize_run_logs_like_evolve_and_validates(arm, tmp_path, quadrature):
    cfg = make_config(
        {
            "algorithm": "optimize",
            "boundary": "rest",
            "energy": "torque-rms",
            "quadrature": quadrature,
            "starts": 2,
            **SMALL,
        },
        arm,
    )
    summary = optimize_run(cfg, tmp_path / "opt", arm, figures=True)
    for key in ("starts", "iterations", "constraint_violation", "torque_rms_dense", "baseline", "local_optima"):
        assert key in summary
    assert summary["algorithm"] == "optimize" and summary["error"] <= 1e-12
    run = read_run(summary["log"])
    # every refinement is logged: the coarse phases' starts (2 on 6 samples, 1 on 8 = this problem's
    # own resolution) and the full problem's, from the best distinct coarse optima
    logged = run.contents.messages["/ikbench/start"]
    assert summary["starts"] == len(logged) <= search_size(cfg.problem, 2)
    assert [m["samples"] for m in logged].count(6) == 2
    assert len(logged) > 3 and all(m["samples"] in (6, cfg.problem.samples) for m in logged)
    assert [m["index"] for m in logged] == list(range(len(logged)))
    assert run.result["torque_rms"] == summary["torque_rms"]
    checked = validate(summary["log"], tmp_path / "val", figures=False)
    assert checked["passed"] and checked["relative_difference"] <= 1e-9


@pytest.mark.slow
def test_optimize_cli_prints_one_json_summary(tmp_path):
    out = cli(
        "optimize",
        "--samples",
        "8",
        "--starts",
        "2",
        "--boundary",
        "rest",
        "--energy",
        "torque-rms",
        "--out",
        str(tmp_path / "o"),
        "--json",
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["algorithm"] == "optimize" and summary["boundary"] == "rest"
    bad = cli("optimize", "--starts", "0")
    assert bad.returncode == 2 and "starts must be >= 1" in bad.stderr and "Traceback" not in bad.stderr
    bad = cli("optimize", "--workers", "0")
    assert bad.returncode == 2 and "--workers must be >= 1, got 0" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.slow
def test_reference_front_by_epsilon_constraint(arm, rest_optimum, tmp_path):
    from ikbench.optimize import reference_front

    front = reference_front(arm, rest_optimum, (1e-6, 1e-3, 1e-1))
    assert [p["epsilon"] for p in front] == [1e-6, 1e-3, 1e-1]
    assert all(p["error"] <= p["epsilon"] * (1 + 1e-6) for p in front)
    energies = [p["energy"] for p in front]
    assert energies[0] <= rest_optimum.energy + 1e-9  # looser reach, no more energy
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(energies))
    out = cli("optimize", "--samples", "8", "--starts", "1", "--front", "--out", str(tmp_path / "f"), "--json")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert len(summary["front"]) >= 5 and any(p.endswith("front.png") for p in summary["figures"])


@pytest.mark.slow
def test_the_default_search_finds_the_basins_of_an_ik_start_and_of_a_joint_kicked_to_its_limit(arm):
    # At the samples (quadrature 0) the coarse problems alias: on this problem every coarse basin led to
    # 37.286 N m, SLSQP from a closed-form IK blend reaches 35.080, and 34.919 (known from elsewhere)
    # is the IK blend's optimum with joint 4 whipped to +90 degrees in the first samples (a limit kick).
    problem = Problem(START, (2.0, 0.5, 1.0), 20, 1.0, "rest", "torque-rms", 0)
    opt = optimize(arm, problem, workers=2)
    assert opt.constraint_violation <= 1e-6
    assert opt.energy <= 34.919 * 1.0001
    assert opt.refinements == search_size(problem, DEFAULT_STARTS)  # the progress bar's total, kicks included


def test_limit_kicks_set_one_joint_early_samples_to_each_limit_and_leave_the_rest():
    samples = np.zeros((6, 4))
    lower, upper = -np.arange(1.0, 5.0), np.arange(1.0, 5.0)
    kicks = limit_kicks(samples, lower, upper, 2)
    assert kicks.shape == (8, 6, 4)
    for k in range(8):
        joint, limit = k // 2, (lower, upper)[k % 2][k // 2]
        changed = kicks[k] != samples
        assert changed[1:3, joint].all() and changed.sum() == 2 and (kicks[k][1:3, joint] == limit).all()
