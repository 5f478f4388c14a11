"""Run settings: the problem, the fitness, the algorithm's name and its parameters; checks; TOML files.

Settings are flat names (the long option names with ``_`` for ``-``), as people write them in a
TOML file or a sweep grid. :func:`make_config` builds a checked, immutable :class:`RunConfig`
from them before any work starts, raising :class:`~ikbench.errors.InputError` naming the bad
key or value and what is allowed. Which parameters an algorithm takes, their defaults and their
checks are the algorithm's own (:func:`ikbench.solvers.registry`); the problem's are here.

Angles in settings (``start``) are degrees; everything else is SI.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, get_type_hints

import numpy as np

from ikbench.arm import Arm
from ikbench.encoding import check_reach
from ikbench.errors import InputError
from ikbench.evaluation import check_budget
from ikbench.fitness import FITNESSES
from ikbench.optimize import DEFAULT_STARTS
from ikbench.problem import ENERGIES, Problem, check_joint_count, check_problem
from ikbench.robot import DEFAULT_MODEL, MODEL_CHOICES, load_arm
from ikbench.schemas import Schema, integer, joint_vector, num, run_config_schema, text, vector
from ikbench.solvers import DEFAULT_ALGORITHM, NAMES, registry
from ikbench.solvers.base import MAX_GENERATIONS, Params
from ikbench.trajectory import BOUNDARIES, evaluation_nodes

if TYPE_CHECKING:
    from ikbench.fitness import Objective
    from ikbench.robot import AnyArm

OPTIMIZE = "optimize"  # the reference optimiser's runs (ikbench optimize)
EXTERNAL = "external"  # an optimiser outside ikbench, on a suite instance (ikbench.suite)
ALGORITHMS = (*NAMES, OPTIMIZE, EXTERNAL)
SIGMA_RULES = ("fixed", "silverman")
MAX_QUADRATURE = 16  # Gauss-Legendre nodes per segment; more adds cost, not accuracy, for cubics
MAX_SEED = 2**64 - 1
MAX_SIGMA = 1e100
MIN_SIGMA = 1e-100  # its square stays a normal number
MAX_SAMPLES = 1000  # N_s: the spline matrices are N_s x N_s, the optimiser's Hessian (4 N_s)^2
DURATION_RANGE = (0.01, 60.0)  # s: the 1 ms dense check, the playback at 100 Hz and MuJoCo's replay
MAX_STARTS = 10_000  # the reference search's first-phase starts (each a SLSQP refinement)


@dataclass(frozen=True)
class FitnessSettings:
    """The fitness (21)-(24) of a run: its form, lambda and the kernel widths of (24)."""

    form: str = "mse"
    lambda_: float = 0.001  # weight of the energy term, (21)
    sigma_error: float = 5.0  # sigma_1 of (24)
    sigma_energy: float = 100.0  # sigma_2 of (24)
    sigma_error_rule: str = "fixed"  # "silverman": sigma_1 from the population's errors each generation
    sigma_energy_rule: str = "fixed"  # "silverman": sigma_2 from the population's energies each generation


@dataclass(frozen=True)
class RunConfig:
    """One run: what is solved, how it is scored, which algorithm with which parameters, the seed."""

    problem: Problem
    start_deg: tuple[float, ...]  # the start as given (degrees, one per joint), as the log records it
    fitness: FitnessSettings
    algorithm: str = DEFAULT_ALGORITHM
    params: Params | None = None  # the algorithm's (None: the reference optimiser)
    seed: int = 0
    starts: int = DEFAULT_STARTS  # the reference optimiser's first-phase starts (optimize, and grading)
    unused: tuple[tuple[str, Any], ...] = ()  # settings given that this algorithm does not take (logged)
    budget: int | None = None  # evaluations the search may spend, as set (None: the algorithm's own accounting)
    model: str = DEFAULT_MODEL  # the arm: a shipped name or an MJCF file (:func:`ikbench.robot.load_arm`)

    @property
    def evaluation_budget(self) -> int | None:
        """The evaluations the search may spend: the ``budget`` setting, else the algorithm's own accounting
        (population x (generations + 1)); None: no cap (the reference optimiser's default)."""
        if self.budget is not None:
            return self.budget
        return self.params.budget() if self.params is not None else None

    @property
    def generations(self) -> int:
        """Generations to run (0 for the optimiser)."""
        return self.params.generations if self.params is not None else 0

    @property
    def exact_reach(self) -> bool:
        """Whether the run must put the effector on the target exactly (the optimiser, the exact encoding)."""
        return self.reach == "exact" or self.algorithm == OPTIMIZE

    @property
    def reach(self) -> str:
        """The encoding's reach ("exact": the final sample on the IK set), "penalty" when not a parameter."""
        return str(getattr(self.params, "reach", "penalty"))

    def objective(self) -> Objective:
        """The fitness this run optimises."""
        from ikbench.fitness import Objective

        p, f = self.problem, self.fitness
        weights = evaluation_nodes(p.samples, p.duration, p.quadrature)[1] if p.quadrature else None
        return Objective(
            f.form,
            p.energy,
            f.lambda_,
            np.asarray(p.target, dtype=float),
            f.sigma_error,
            f.sigma_energy,
            weights,
            silverman_error=f.sigma_error_rule == "silverman",
            silverman_energy=f.sigma_energy_rule == "silverman",
            energy_only=self.reach == "exact",
        )

    def to_dict(self) -> dict:
        """Every setting by its file/option name (``lambda``, not ``lambda_``), in :data:`SETTING_NAMES` order:
        this run's values, and the defaults of the settings its algorithm does not take."""
        p, f = self.problem, self.fitness
        own: dict[str, Any] = {
            "algorithm": self.algorithm,
            "fitness": f.form,
            "energy": p.energy,
            "target": list(p.target),
            "start": list(self.start_deg),
            "lambda": f.lambda_,
            "samples": p.samples,
            "duration": p.duration,
            "sigma_error": f.sigma_error,
            "sigma_energy": f.sigma_energy,
            "seed": self.seed,
            "boundary": p.boundary,
            "quadrature": p.quadrature,
            "starts": self.starts,
            "sigma_error_rule": f.sigma_error_rule,
            "sigma_energy_rule": f.sigma_energy_rule,
            "generations": self.generations,
            "budget": self.budget or 0,
            "model": self.model,
            **(dataclasses.asdict(self.params) if self.params is not None else {}),
            **dict(self.unused),
        }
        return {name: own.get(name, PARAM_DEFAULTS.get(name)) for name in SETTING_NAMES}


# Every parameter any algorithm takes: its schema and its first owner's default (a parameter's
# meaning is one, whichever algorithm takes it).
def _param_fields() -> tuple[dict[str, Schema], dict[str, Any], dict[str, type[Params]]]:
    schemas: dict[str, Schema] = {}
    defaults: dict[str, Any] = {}
    owners: dict[str, type[Params]] = {}
    for entry in registry().values():
        hints = get_type_hints(entry.params)
        for f in dataclasses.fields(entry.params):
            if f.name in schemas:
                continue
            doc, choices = f.metadata["doc"], f.metadata["choices"]
            kind = hints[f.name]
            schemas[f.name] = text(doc, choices) if kind is str else integer(doc) if kind is int else num(doc)
            defaults[f.name], owners[f.name] = f.default, entry.params
    return schemas, defaults, owners


PARAM_SCHEMAS, PARAM_DEFAULTS, _PARAM_OWNERS = _param_fields()
SETTING_SCHEMAS: dict[str, Schema] = {
    "algorithm": text("solver", ALGORITHMS),
    "fitness": text("fitness form (21)-(24)", FITNESSES),
    "energy": text("the optimised energy", tuple(ENERGIES)),
    "target": vector(3, "target position, m, world frame (origin at the shoulder)"),
    "start": joint_vector("start configuration, degrees, one per joint (default: the report's, or the model's home)"),
    "lambda": num("energy weight of (21), in (0, 1)"),
    "samples": integer("N_s, samples of the trajectory"),
    "duration": num("T, s"),
    "sigma_error": num("sigma_1 of (24), m^2"),
    "sigma_energy": num("sigma_2 of (24), energy units"),
    "seed": integer("random seed"),
    "boundary": text("end conditions: free (the report's) or rest (qd(0) = qd(T) = 0)", BOUNDARIES),
    "quadrature": integer("Gauss-Legendre nodes per segment of the evaluation grid (0: the samples)"),
    "starts": integer("starts of the reference optimiser's coarsest phase (a third as many on the next)"),
    "sigma_error_rule": text("sigma_1 of (24): fixed, or Silverman's rule on each generation's errors", SIGMA_RULES),
    "sigma_energy_rule": text("sigma_2 of (24): fixed, or Silverman's rule on each generation's energies", SIGMA_RULES),
    "budget": integer(
        "evaluations the search may spend (0: the algorithm's own, population x (generations + 1); "
        "optimize: no cap); given without generations, the budget alone ends a GA's run"
    ),
    "model": text(f"the arm: {MODEL_CHOICES}"),
    **PARAM_SCHEMAS,
}
SETTING_NAMES: tuple[str, ...] = tuple(SETTING_SCHEMAS)
# what the reference optimiser (ikbench optimize) takes: the problem, the seed, its starts and the budget
OPTIMIZE_SETTINGS: tuple[str, ...] = (
    *("energy", "boundary", "target", "start", "samples", "duration", "quadrature"),
    *("seed", "starts", "budget", "model"),
)
# settings that take a number or the name of a rule (sigma_error = "silverman": Silverman's rule)
RULE_OR_NUMBER = {"sigma_error": SIGMA_RULES[1], "sigma_energy": SIGMA_RULES[1]}
CONFIG_FILE_ONLY = ("sigma_error_rule", "sigma_energy_rule")  # set by RULE_OR_NUMBER's values on the command line
# ikbench.RunConfig, the /ikbench/config channel's (a log written before the budget setting lacks it)
CONFIG_SCHEMA = run_config_schema(SETTING_SCHEMAS, optional=("budget", "model"))


def _number(name: str, value: object, *, integer: bool = False) -> float | int:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise InputError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(float(value)):
        raise InputError(f"{name} must be finite, got {value!r}")
    if integer:
        if isinstance(value, int | np.integer):
            return int(value)  # exact, however many digits
        if float(value) != int(value):
            raise InputError(f"{name} must be a whole number, got {value!r}")
        return int(value)
    return float(value)


def _vector(name: str, value: object, n: int, most: int) -> tuple[float, ...]:
    if isinstance(value, str) or not isinstance(value, Sequence | np.ndarray) or not n <= len(value) <= most:
        count = f"{n}" if n == most else f"{n} to {most}"
        raise InputError(f"{name} must be {count} numbers, got {str(value)[:200]}")
    return tuple(float(_number(f"{name}[{i}]", v)) for i, v in enumerate(value))


def _choice(name: str, value: object, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise InputError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")
    return str(value)


def _value(name: str, value: object) -> Any:
    """A setting's value checked against its schema's type (a number, a whole number, a choice, a vector)."""
    schema = SETTING_SCHEMAS[name]
    if schema["type"] == "string":
        if "enum" not in schema:
            if not isinstance(value, str) or not value or len(value) > 4096:
                raise InputError(f"{name} must be a name or a file path, got {repr(value)[:200]}")
            return value
        return _choice(name, value, tuple(schema["enum"]))
    if schema["type"] == "array":
        return _vector(name, value, schema["minItems"], schema["maxItems"])
    return _number(name, value, integer=schema["type"] == "integer")


def make_config(settings: Mapping[str, object], arm: AnyArm | None = None) -> RunConfig:
    """A checked :class:`RunConfig` from setting names to values (missing: defaults).

    Raises InputError naming the bad key or value and what is allowed: unknown keys, values of
    the wrong type, non-finite numbers, values out of range (lambda outside (0, 1), the bounds of
    this module, the algorithm's own checks), a setting the algorithm refuses, a run past the memory
    available. With ``arm``, also a start outside its joint limits, a target out of its reach, and
    (exact reach, the optimiser) a target no configuration within the limits reaches.
    """
    unknown = sorted(set(settings) - set(SETTING_NAMES))
    if unknown:
        raise InputError(f"unknown setting(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(SETTING_NAMES)}")
    s = dict(settings)
    for name in ("sigma_error", "sigma_energy"):
        if s.get(name) == "silverman":  # sigma_error = "silverman": the rule, not a value
            s.pop(name)
            s[f"{name}_rule"] = "silverman"
    if s.get("generations") is None:
        s.pop("generations", None)  # the algorithm's default
    v = {name: _value(name, value) for name, value in s.items()}
    algorithm = v.get("algorithm", DEFAULT_ALGORITHM)
    budget = v.pop("budget", 0) or None  # 0: the algorithm's own accounting
    if budget is not None:
        check_budget(budget)
        own = registry().get(algorithm)
        if "generations" not in v and own is not None and own.params().generations:
            v["generations"] = MAX_GENERATIONS  # a GA given a budget alone runs until the budget is spent
    model = v.get("model", DEFAULT_MODEL)
    if arm is None and model != DEFAULT_MODEL:
        arm = load_arm(model)  # its home and its default target; the problem is checked against it
    default_start: tuple[float, ...] = Arm.START_DEG
    default_target: tuple[float, ...] = Arm.TARGET
    if arm is not None and not arm.closed_form:
        default_start = tuple(float(a) for a in np.degrees(arm.home()))
        default_target = tuple(float(x) for x in arm.home_target())
    start = v.get("start", default_start)
    problem = Problem(
        start=tuple(float(a) for a in np.radians(np.asarray(start, dtype=float))),
        target=v.get("target", default_target),
        samples=v.get("samples", 20),
        duration=v.get("duration", 1.0),
        boundary=v.get("boundary", "free"),
        energy=v.get("energy", "simple"),
        quadrature=v.get("quadrature", 0),
    )
    fitness = FitnessSettings(
        **{k: v[n] for k, n in _FITNESS_SETTINGS.items() if n in v},
    )
    params, unused = _params(algorithm, {k: x for k, x in v.items() if k in PARAM_SCHEMAS}, problem)
    if budget is not None and params is not None and budget < params.population:
        raise InputError(
            f"budget {budget} is less than one generation of {algorithm} (population {params.population}); "
            f"give a budget of at least {params.population} or a smaller population"
        )
    cfg = RunConfig(
        problem,
        start,
        fitness,
        algorithm,
        params,
        v.get("seed", 0),
        v.get("starts", DEFAULT_STARTS),
        unused,
        budget,
        model,
    )
    _check(cfg)
    if arm is None:  # the 4-DOF arm, checked whole when a run loads it
        check_joint_count(start, Arm.joints, DEFAULT_MODEL)
    if arm is not None:
        check_reach(cfg.reach, arm)
        check_problem(problem, arm, exact_reach=cfg.exact_reach)
    return cfg


_FITNESS_SETTINGS = {
    "form": "fitness",
    "lambda_": "lambda",
    "sigma_error": "sigma_error",
    "sigma_energy": "sigma_energy",
    "sigma_error_rule": "sigma_error_rule",
    "sigma_energy_rule": "sigma_energy_rule",
}


def _params(algorithm: str, given: dict[str, Any], problem: Problem) -> tuple[Params | None, tuple]:
    """The algorithm's checked parameters, and the settings given that it does not take (each checked
    by the algorithm that does, unless this one refuses it with a reason)."""
    entry = registry().get(algorithm)
    own = {f.name for f in dataclasses.fields(entry.params)} if entry is not None else set()
    unused = []
    for name, value in given.items():
        if name in own:
            continue
        if entry is not None and name in entry.refuses and value != PARAM_DEFAULTS[name]:
            raise InputError(entry.refuses[name])
        if name not in ("population", "generations"):  # every algorithm checks its own (the optimiser has none)
            _PARAM_OWNERS[name](**{name: value}).check(problem)
        unused.append((name, value))
    if entry is None:
        return None, tuple(unused)
    params = entry.params(**{k: x for k, x in given.items() if k in own})
    params.check(problem)
    return params, tuple(unused)


def _check(cfg: RunConfig) -> None:
    p, f = cfg.problem, cfg.fitness
    if not 0.0 < f.lambda_ < 1.0:
        raise InputError(f"lambda must be in (0, 1), got {f.lambda_}")
    if cfg.starts < 1:
        raise InputError(f"starts must be >= 1, got {cfg.starts}")
    if not 4 <= p.samples <= MAX_SAMPLES:
        raise InputError(f"samples must be in [4, {MAX_SAMPLES}], got {p.samples}")
    low, high = DURATION_RANGE
    if not low <= p.duration <= high:
        raise InputError(f"duration must be in [{low:g}, {high:g}] s, got {p.duration:g}")
    if cfg.starts > MAX_STARTS:
        raise InputError(f"starts must be at most {MAX_STARTS}, got {cfg.starts}")
    if not 0 <= p.quadrature <= MAX_QUADRATURE:
        raise InputError(
            f"quadrature must be 0 (the samples) or 1..{MAX_QUADRATURE} nodes per segment, got {p.quadrature}"
        )
    for name, value in (("duration", p.duration), ("sigma_error", f.sigma_error), ("sigma_energy", f.sigma_energy)):
        if value <= 0:
            raise InputError(f"{name} must be > 0, got {value}")
    if not 0 <= cfg.seed <= MAX_SEED:
        raise InputError(f"seed must be a whole number in [0, {MAX_SEED}] (2^64 - 1), got {cfg.seed}")
    for name, value in (("sigma_error", f.sigma_error), ("sigma_energy", f.sigma_energy)):
        if not MIN_SIGMA <= value <= MAX_SIGMA:
            raise InputError(
                f"{name} must be in [{MIN_SIGMA:g}, {MAX_SIGMA:g}] (its square must be a finite, nonzero number), "
                f"got {value:g}"
            )
    need, have = memory_estimate(cfg), available_memory()
    if need > 0.8 * have:
        population = cfg.params.population if cfg.params is not None else None
        raise InputError(
            f"this run needs about {need / 2**30:.3g} GiB of memory ("
            + (f"population {population}, " if population is not None else "")
            + f"{p.samples} samples, quadrature {p.quadrature}, duration {p.duration:g} s); "
            f"this machine has {have / 2**30:.3g} GiB available"
        )


_WORKING_COPIES = 40  # float arrays of a population's trajectories alive at once in a generation (measured order)
_DENSE_COPIES = 30  # arrays of the 1 ms dense evaluation, the playback and MuJoCo's replay


def memory_estimate(cfg: RunConfig) -> int:
    """Bytes a run needs at its peak: the population's trajectories on the evaluation grid, or the
    dense (1 ms) evaluation, playback and MuJoCo replay of the result, whichever is larger."""
    p = cfg.problem
    points = p.samples if p.quadrature == 0 else p.quadrature * (p.samples - 1)
    population = cfg.params.population if cfg.params is not None else 8 * p.samples  # optimize: one gradient
    genes = int(getattr(cfg.params, "coefficients", 0))
    joints = len(p.start)
    ga = population * max(points, p.samples, genes) * joints * 8 * _WORKING_COPIES
    dense = (p.duration / 1e-3 + 1) * joints * 8 * _DENSE_COPIES
    return int(max(ga, dense))


def available_memory() -> int:
    """Bytes of memory available to this process: the system's MemAvailable (else the physical memory),
    or the process's own address-space limit (``ulimit -v``) when that is lower."""
    import resource

    limit = resource.getrlimit(resource.RLIMIT_AS)[0]
    own = limit if limit != resource.RLIM_INFINITY and limit > 0 else 2**62
    return min(own, _system_memory())


def _system_memory() -> int:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 2**40  # unknown: do not refuse


def read_toml(path: str | Path) -> dict:
    """The flat table of settings in a TOML file (InputError if missing, too large, not text or malformed)."""
    from ikbench.files import parse_toml, read_text

    data = parse_toml(read_text(path, "config file"), f"config file {path}")
    nested = [k for k, v in data.items() if isinstance(v, dict)]
    if nested:
        raise InputError(f"config file {path}: settings must be a flat table; found table(s) {', '.join(nested)}")
    return data
