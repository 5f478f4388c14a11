"""Beyond the report's GA: exact reach, memetic polish, NSGA-II, CMA-ES, Silverman kernel widths."""

import itertools
import random

import numpy as np
import pytest
from algorithms import algorithm_of
from hypothesis import given, settings
from hypothesis import strategies as st

from ikbench import Arm
from ikbench.config import make_config
from ikbench.errors import InputError
from ikbench.evaluation import Evaluations
from ikbench.fitness import silverman
from ikbench.inverse import ReachMap
from ikbench.run import evaluated_problem, evolve
from ikbench.runlog import read_run
from ikbench.solvers.driver import drive
from ikbench.solvers.nsga2 import hypervolume_2d
from ikbench.solvers.polish import MemeticPolish
from ikbench.trajectory import blend

SMALL = {"population": 24, "generations": 6, "samples": 8}
ARM = Arm.load()


@settings(max_examples=40, deadline=None)
@given(st.floats(0.3, 2.9), st.floats(-np.pi, np.pi), st.floats(-1.4, 1.4), st.integers(0, 2**31 - 1))
def test_exact_reach_maps_every_gene_onto_the_target_within_the_limits(radius, azimuth, elevation, seed):
    target = radius * np.array(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
    )
    if target[2] < -ARM.lengths[0]:
        return
    try:
        reach = ReachMap(ARM, target, np.pi / 2)
    except ValueError:
        return  # no configuration within the limits reaches it
    u = np.random.default_rng(seed).uniform(0, 1, 200)
    q = reach.final(u)
    assert np.linalg.norm(ARM.effector(q) - target, axis=1).max() <= 1e-9
    assert (q >= ARM.lower - 1e-12).all() and (q <= ARM.upper + 1e-12).all()
    # u -> q -> u -> q is the identity, except where arcs of the set meet at joint-limit corners
    # (then another configuration at the target, equally exact, may come back)
    again = reach.final(np.array([reach.gene(x) for x in q[:40]]))
    assert np.linalg.norm(ARM.effector(again) - target, axis=1).max() <= 1e-9
    assert np.mean(np.abs(again - q[:40]).max(axis=1) <= 1e-9) >= 0.5


def test_gene_of_an_arc_end_maps_back_to_that_end_not_to_the_next_arc():
    reach = ReachMap(ARM, np.array([1.0, 1.0, 2.0]), np.pi / 2)
    ends = reach.offsets[1:-1] / reach.total  # where one arc ends and the next begins
    for i, u in enumerate(ends):
        q = reach.ik.final(*reach.arcs[i][:2], np.array([reach.arcs[i][3]]), ARM)[0][0]  # arc i's last point
        assert np.abs(reach.final(np.array([reach.gene(q)]))[0] - q).max() <= 1e-9, (i, u)
    assert np.array_equal(reach.arc_of(reach.arc_points()), np.repeat(np.arange(len(reach.arcs)), 3))


def test_every_individual_of_every_generation_reaches_with_exact_reach(tmp_path):
    cfg = make_config({**SMALL, "reach": "exact", "boundary": "rest"}, ARM)
    ga = algorithm_of(cfg, ARM)
    worst = []
    rng = np.random.default_rng(0)
    genome = ga.variation.initialize(rng)
    for _ in range(5):
        d = np.linalg.norm(ARM.effector(ga.encoding.final(genome)) - cfg.problem.target, axis=1)
        worst.append(d.max())
        genome = ga.variation.vary(genome[rng.integers(0, len(genome), len(genome))], rng)
    assert max(worst) <= 1e-9
    # the run: every generation's best reaches, and the fitness is the energy alone
    run = read_run(evolve(cfg, tmp_path / "exact", ARM, figures=False)["log"])
    assert all(g["best_error"] <= 1e-18 for g in run.generations)
    assert all(g["best_fitness"] == pytest.approx(g["best_energy"]) for g in run.generations)


class CountedPolish(MemeticPolish):
    """The run's polish, recording each individual it refines: (its niche with exact reach, the cost)."""

    def __init__(self, *args) -> None:
        super().__init__(*args)
        self.calls: list[tuple[int, int]] = []

    def _polish(self, k, genomes, scores, allowance=None) -> int:
        niche = int(self.encoding.niches(genomes[k : k + 1])[0]) if self.encoding.exact else -1
        cost = super()._polish(k, genomes, scores, allowance)
        self.calls.append((niche, cost))
        return cost


def _polished_run(cfg):
    """The search of ``cfg`` with a counted polish, and the polish."""
    ga = algorithm_of(cfg, ARM)
    problem = evaluated_problem(cfg, ARM, ga, Evaluations())  # no budget: every generation runs
    polish = CountedPolish(ga.encoding, problem, cfg.params.polish)
    return drive(ga, problem, cfg.generations, cfg.seed, polish=polish), polish, ga


def test_polish_never_makes_the_elite_worse_and_counts_its_evaluations():
    cfg = make_config({**SMALL, "reach": "exact", "boundary": "rest", "energy": "torque-rms", "polish": 2}, ARM)
    ga = algorithm_of(cfg, ARM)
    plain = drive(ga, evaluated_problem(cfg, ARM, ga, Evaluations()), cfg.generations, cfg.seed)
    memetic, polish, _ = _polished_run(cfg)
    # generation 0: the best of each arc of the IK set; then generations 2, 4, 6 (the last)
    arcs = len(polish.encoding.reach_map.arcs)
    assert len(polish.calls) == arcs + 3
    assert memetic.polish_evaluations == sum(c for _, c in polish.calls) > len(polish.calls)
    assert memetic.evaluations == plain.evaluations + memetic.polish_evaluations
    assert memetic.best.energy <= plain.best.energy + 1e-9  # here much lower: the polish converges the elite
    best = list(memetic.logbook.select("best"))
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(best))


def test_memetic_variant_seeds_blends_to_every_arc_and_polishes_each_arc_at_generation_zero():
    cfg = make_config({**SMALL, "reach": "exact", "boundary": "rest", "energy": "torque-rms", "polish": 3}, ARM)
    ga = algorithm_of(cfg, ARM)
    encoding = ga.encoding
    arcs = len(encoding.reach_map.arcs)
    genome = ga.variation.initialize(np.random.default_rng(0))
    seeds = genome[: 3 * arcs]
    # the seeds end at both ends and the middle of each arc, at the target, at rest at both ends
    assert list(encoding.niches(genome)[: 3 * arcs]) == [i for i in range(arcs) for _ in range(3)]
    assert np.linalg.norm(ARM.effector(encoding.final(seeds)) - cfg.problem.target, axis=1).max() <= 1e-9
    _, qd, _ = encoding.samples(seeds)
    assert np.abs(qd[:, [0, -1]]).max() <= 1e-12
    t = np.linspace(0.0, cfg.problem.duration, cfg.problem.samples)
    start = np.asarray(cfg.problem.start)
    assert np.allclose(seeds[:, : cfg.problem.samples], blend(start, encoding.final(seeds), t, "rest"), atol=1e-12)
    out, polish, _ = _polished_run(cfg)
    niches = [n for n, _ in polish.calls]
    assert sorted(niches[:arcs]) == list(range(arcs))  # generation 0: the best of every arc
    assert len(niches) == arcs + 2  # then generations 3 and 6 (the last), the elite only
    energies = cfg.objective().energy_of(ARM, *encoding.trajectories(genome))
    assert out.best.energy <= float(energies.min())


@pytest.mark.slow
def test_nsga2_front_is_non_dominated_and_its_hypervolume_never_falls(tmp_path):
    cfg = make_config({**SMALL, "algorithm": "nsga2", "energy": "torque-rms", "generations": 8}, ARM)
    summary = evolve(cfg, tmp_path / "n", ARM, figures=True)
    run = read_run(summary["log"])
    fronts = run.contents.messages["/ikbench/front"]
    assert len(fronts) == 9
    hv = [f["hypervolume"] for f in fronts]
    assert all(b >= a - 1e-9 * max(1.0, a) for a, b in itertools.pairwise(hv))
    assert len({(f["reference_point"]["error"], f["reference_point"]["energy"]) for f in fronts}) == 1
    points = np.array([[m["error"], m["energy"]] for m in fronts[-1]["members"]])
    for p in points:
        dominated = (points <= p).all(axis=1) & (points < p).any(axis=1)
        assert not dominated.any()
    assert any(p.endswith("front.png") for p in summary["figures"])


def test_hypervolume_of_known_points():
    assert hypervolume_2d(np.array([[1.0, 3.0], [2.0, 1.0]]), (4.0, 4.0)) == pytest.approx(3 * 1 + 2 * 2)
    assert hypervolume_2d(np.array([[5.0, 5.0]]), (4.0, 4.0)) == 0.0


def test_cmaes_spends_the_ga_budget_and_reaches_exactly(tmp_path):
    cfg = make_config({**SMALL, "algorithm": "cmaes", "reach": "exact", "energy": "torque-rms"}, ARM)
    summary = evolve(cfg, tmp_path / "c", ARM, figures=False)
    assert summary["evaluations"] == cfg.params.population * (cfg.generations + 1)
    assert summary["distance_mm"] <= 1e-6
    again = evolve(cfg, tmp_path / "c2", ARM, figures=False)
    assert again["torque_rms"] == summary["torque_rms"]  # seeded


@pytest.mark.slow
def test_cmaes_defaults_are_the_authors_and_spend_the_report_budget(tmp_path):
    cfg = make_config(
        {
            **{k: v for k, v in SMALL.items() if k not in ("population", "generations")},
            "algorithm": "cmaes",
            "energy": "torque-rms",
        },
        ARM,
    )
    assert cfg.params.population == 0 and cfg.params.reach == "exact"  # cma's own population, exact reach
    summary = evolve(cfg, tmp_path / "c", ARM, figures=False)
    dimension = 4 * (SMALL["samples"] - 2) + 1
    population = 4 + int(3 * np.log(dimension))
    assert 15_300 - 2 * population < summary["evaluations"] <= 15_300
    assert summary["distance_mm"] <= 1e-6


def test_a_polish_stays_within_the_report_budget(tmp_path):
    cfg = make_config({**SMALL, "reach": "exact", "polish": 1, "energy": "torque-rms"}, ARM)
    summary = evolve(cfg, tmp_path / "p", ARM, figures=False)
    assert summary["polish_evaluations"] > 0 and summary["evaluations"] <= cfg.params.budget()
    assert summary["generations"] < cfg.generations  # the budget ended it before its last generation


def test_silverman_width_equals_the_formula_on_a_known_sample(tmp_path):
    x = np.array([1.0, 2.0, 3.0, 4.0, 100.0])
    std = x.std(ddof=1)
    iqr = np.percentile(x, 75) - np.percentile(x, 25)
    assert silverman(x) == pytest.approx(0.9 * min(std, iqr / 1.34) * 5 ** (-0.2))
    assert silverman(np.full(10, 3.0)) > 0  # a converged population keeps a positive width
    cfg = make_config({**SMALL, "fitness": "correntropy", "sigma_error": "silverman", "sigma_energy": 7.0}, ARM)
    assert cfg.fitness.sigma_error_rule == "silverman" and cfg.fitness.sigma_energy_rule == "fixed"
    run = read_run(evolve(cfg, tmp_path / "s", ARM, figures=False)["log"])
    assert all(g["sigma_energy"] == 7.0 for g in run.generations)
    assert len({g["sigma_error"] for g in run.generations}) > 1  # set from each generation's errors


@pytest.mark.parametrize(
    ("settings_", "message"),
    [
        ({"algorithm": "poly", "reach": "exact"}, "reach exact is for the CGA"),
        ({"algorithm": "poly", "polish": 5}, "polish refines the CGA"),
        ({"algorithm": "nsga2", "population": 30}, "multiple of 4"),
        ({"algorithm": "nsga2", "reach": "exact"}, "every error 0"),
        ({"reach": "sometimes"}, "reach must be one of penalty, exact"),
        ({"sigma_error": "wide"}, "sigma_error must be a number"),
    ],
)
def test_bad_combinations_are_refused(settings_, message):
    with pytest.raises(InputError, match=message):
        make_config(settings_, ARM)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(4, 80),
    st.integers(1, 80),
    st.integers(0, 2**31 - 1),
    st.sampled_from([3, 10, 1000]),
)
def test_fast_nsga2_selection_is_deaps_exactly(n, k, seed, levels):
    """The survivors, their order, their crowding distances, the first front (of all and of the survivors)
    and every front are DEAP's own, on random populations whose objectives tie often (few distinct
    levels) or rarely."""
    from deap import base, creator, tools

    from ikbench.solvers.nsga2 import select_nsga2, sort_nondominated

    if not hasattr(creator, "IkIndividualTest"):
        creator.create("IkFitnessTest", base.Fitness, weights=(-1.0, -1.0))
        creator.create("IkIndividualTest", list, fitness=creator.IkFitnessTest)
    rng = np.random.default_rng(seed)
    values = rng.integers(0, levels, (n, 2)).astype(float) / levels
    if seed % 3 == 0:
        values[: n // 2] = values[0]  # many individuals of one fitness
    k = min(k, n)

    def population():
        out = []
        for i, v in enumerate(values.tolist()):
            ind = creator.IkIndividualTest([i])
            ind.fitness.values = tuple(v)
            out.append(ind)
        return out

    theirs = tools.selNSGA2(population(), k)
    chosen, crowding, first = select_nsga2(values, k)
    assert chosen.tolist() == [ind[0] for ind in theirs]
    assert crowding.tolist() == [ind.fitness.crowding_dist for ind in theirs]
    position = {id(ind): j for j, ind in enumerate(theirs)}
    their_first = tools.sortNondominated(theirs, len(theirs), first_front_only=True)[0]
    assert first.tolist() == [position[id(ind)] for ind in their_first]
    deap_first = tools.sortNondominated(population(), n, first_front_only=True)[0]
    assert sort_nondominated(values, n, first_front_only=True)[0].tolist() == [ind[0] for ind in deap_first]
    deap_all = tools.sortNondominated(population(), k)
    assert [f.tolist() for f in sort_nondominated(values, k)] == [[ind[0] for ind in f] for f in deap_all]


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 30),
    st.integers(0, 2**31 - 1),
    st.sampled_from([2, 5, 1000]),
)
def test_fast_dcd_tournament_is_deaps_exactly(quads, seed, levels):
    """The parents NSGA-II draws are those of DEAP's ``selTournamentDCD`` on the same stream of ``random``, in
    order, and the stream is left where DEAP leaves it: on random populations whose objectives and
    crowding distances tie often (few levels, infinite ends: the ties draw) or rarely."""
    from deap import base, creator, tools

    from ikbench.solvers.base import DeapRandom

    if not hasattr(creator, "IkIndividualTest"):
        creator.create("IkFitnessTest", base.Fitness, weights=(-1.0, -1.0))
        creator.create("IkIndividualTest", list, fitness=creator.IkFitnessTest)
    n = 4 * quads
    rng = np.random.default_rng(seed)
    values = rng.integers(0, levels, (n, 2)).astype(float) / levels
    crowding = rng.integers(0, levels, n).astype(float)
    crowding[rng.random(n) < 0.2] = np.inf
    population = []
    for i, (v, d) in enumerate(zip(values.tolist(), crowding.tolist(), strict=True)):
        ind = creator.IkIndividualTest([i])
        ind.fitness.values = tuple(v)
        ind.fitness.crowding_dist = d
        population.append(ind)
    deap_way, numpy_way = DeapRandom(seed), DeapRandom(seed)
    theirs = [ind[0] for ind in deap_way.run(tools.selTournamentDCD, population, n)]
    ours = numpy_way.tournament_dcd_indices(-values, crowding, n)
    assert ours.tolist() == theirs
    assert numpy_way.run(random.random) == deap_way.run(random.random)
