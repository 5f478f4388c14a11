"""Run settings: the defaults of the report's experiments, checking, TOML files.

Angles in settings people read and write (``start``) are degrees; everything else is
SI. :class:`RunConfig` is immutable; :func:`make_config` builds one from a mapping of
setting names (the long option names with ``_`` for ``-``) and checks every value
before any work starts, raising :class:`~ikbench.errors.InputError`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ikbench.arm import Arm
from ikbench.errors import InputError
from ikbench.schemas import Schema, integer, num, text, vector

ALGORITHMS = ("cga", "poly", "nsga2", "cmaes", "optimize")  # "optimize": the reference optimiser
GA_ALGORITHMS = ("cga", "poly", "nsga2", "cmaes")  # what ikbench evolve runs
DEFAULT_STARTS = 48  # starts of the reference optimiser's first (coarsest) phase
FITNESSES = ("mse", "inverse", "correntropy")
ENERGIES = ("simple", "torque-rms")
INITS = ("gauss", "tanh")
BOUNDARIES = ("free", "rest")
SIGMA_RULES = ("fixed", "silverman")
REACHES = ("penalty", "exact")
POLISH_ITERATIONS = 100  # SLSQP iterations of one polish of the elite
MAX_QUADRATURE = 16  # Gauss-Legendre nodes per segment; more adds cost, not accuracy, for cubics
DEFAULT_GENERATIONS = {"cga": 50, "poly": 70, "nsga2": 50, "cmaes": 50, "optimize": 0}


@dataclass(frozen=True)
class RunConfig:
    """Every setting of one evolve run (report defaults)."""

    algorithm: str = "cga"
    fitness: str = "mse"
    energy: str = "simple"
    target: tuple[float, float, float] = (1.0, 1.0, 2.0)  # m, world frame (origin at the shoulder)
    start: tuple[float, float, float, float] = (90.0, -30.0, 30.0, -20.0)  # degrees
    lambda_: float = 0.001  # weight of the energy term, (21)
    population: int = 300
    generations: int | None = None  # None: 50 for the CGA, 70 for the polynomial GA
    samples: int = 20
    duration: float = 1.0  # s
    pci: float = 0.9  # probability that a pair crosses
    pcc: float = 0.9  # probability that a row (CGA) or gene (poly) of a crossing pair crosses
    pmi: float = 0.5  # probability that an individual mutates
    pmc: float = 0.1  # probability that a row (CGA) or gene (poly) of a mutating individual mutates
    coefficients: int = 10  # N_T, polynomial degree (27)
    sigma_mut: float = 0.1  # Gaussian mutation sigma of the polynomial GA
    eta: float = 2.0  # SBX distribution index
    sigma_error: float = 5.0  # sigma_1 of (24)
    sigma_energy: float = 100.0  # sigma_2 of (24)
    init: str = "gauss"  # CGA initial curves: (6) modified Gaussian or (7) tanh
    seed: int = 0
    boundary: str = "free"  # end conditions of q(t): "free" (the report's) or "rest" (qd(0) = qd(T) = 0)
    quadrature: int = 0  # energies at the samples (0) or at K Gauss-Legendre nodes per segment
    starts: int = DEFAULT_STARTS  # the reference optimiser's starts (its first phase; optimize, --reference)
    sigma_error_rule: str = "fixed"  # "silverman": sigma_1 from the population's errors each generation
    sigma_energy_rule: str = "fixed"  # "silverman": sigma_2 from the population's energies each generation
    reach: str = "penalty"  # "penalty" (the report's (21)) or "exact" (the final sample on the target's IK set)
    polish: int = 0  # memetic: refine the elite by the optimiser every K generations and at the end (0: never)

    @property
    def n_generations(self) -> int:
        """Generations to run (the algorithm's default when not set)."""
        return self.generations if self.generations is not None else DEFAULT_GENERATIONS[self.algorithm]

    @property
    def start_rad(self) -> np.ndarray:
        """The start configuration in radians, ``(4,)``."""
        return np.radians(np.asarray(self.start, dtype=float))

    def to_dict(self) -> dict:
        """Every setting by its file/option name (``lambda``, not ``lambda_``); generations resolved."""
        d = dataclasses.asdict(self)
        d["lambda"] = d.pop("lambda_")
        d["generations"] = self.n_generations
        d["target"] = list(self.target)
        d["start"] = list(self.start)
        return d


SETTING_SCHEMAS: dict[str, Schema] = {
    "algorithm": text("solver", ALGORITHMS),
    "fitness": text("fitness form (21)-(24)", FITNESSES),
    "energy": text("the optimised energy", ENERGIES),
    "target": vector(3, "target position, m, world frame (origin at the shoulder)"),
    "start": vector(4, "start configuration, degrees, per joint 1..4"),
    "lambda": num("energy weight of (21), in (0, 1)"),
    "population": integer("individuals per generation"),
    "generations": integer("generations of variation (0 for the optimiser)"),
    "samples": integer("N_s, samples of the trajectory"),
    "duration": num("T, s"),
    "pci": num("probability that a pair crosses"),
    "pcc": num("probability that a row (CGA) or gene (poly) of a crossing pair crosses"),
    "pmi": num("probability that an individual mutates"),
    "pmc": num("probability that a row or gene of a mutating individual mutates"),
    "coefficients": integer("N_T, polynomial degree (27)"),
    "sigma_mut": num("Gaussian mutation sigma of the polynomial GA, rad/s^m"),
    "eta": num("SBX distribution index"),
    "sigma_error": num("sigma_1 of (24), m^2"),
    "sigma_energy": num("sigma_2 of (24), energy units"),
    "init": text("CGA initial curves: (6) modified Gaussian or (7) tanh", INITS),
    "seed": integer("random seed"),
    "boundary": text("end conditions: free (the report's) or rest (qd(0) = qd(T) = 0)", BOUNDARIES),
    "quadrature": integer("Gauss-Legendre nodes per segment of the evaluation grid (0: the samples)"),
    "starts": integer("starts of the reference optimiser's coarsest phase (a third as many on the next)"),
    "sigma_error_rule": text("sigma_1 of (24): fixed, or Silverman's rule on each generation's errors", SIGMA_RULES),
    "sigma_energy_rule": text("sigma_2 of (24): fixed, or Silverman's rule on each generation's energies", SIGMA_RULES),
    "reach": text("penalty: the report's (21); exact: the final sample on the target's IK set", REACHES),
    "polish": integer("refine the elite by the reference optimiser every K generations and at the end (0: never)"),
}

SETTING_NAMES: tuple[str, ...] = tuple(
    "lambda" if f.name == "lambda_" else f.name for f in dataclasses.fields(RunConfig)
)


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


def _vector(name: str, value: object, n: int) -> tuple[float, ...]:
    if isinstance(value, str) or not isinstance(value, Sequence | np.ndarray) or len(value) != n:
        raise InputError(f"{name} must be {n} numbers, got {value!r}")
    return tuple(float(_number(f"{name}[{i}]", v)) for i, v in enumerate(value))


def _choice(name: str, value: object, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise InputError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")
    return str(value)


def make_config(settings: Mapping[str, object], arm: Arm | None = None) -> RunConfig:
    """A checked :class:`RunConfig` from setting names to values (missing: defaults).

    Raises InputError naming the bad key or value and what is allowed: unknown keys,
    non-finite numbers, probabilities outside [0, 1], lambda outside (0, 1), population
    < 2, generations < 1, samples < 4, a start outside the joint limits, a target out
    of reach (farther than L2 + L3 + L4 from the shoulder) or below the foot of the base.
    """
    unknown = sorted(set(settings) - set(SETTING_NAMES))
    if unknown:
        raise InputError(f"unknown setting(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(SETTING_NAMES)}")
    arm = arm or Arm.load()
    s = dict(settings)
    kw: dict[str, Any] = {}
    if "algorithm" in s:
        kw["algorithm"] = _choice("algorithm", s["algorithm"], ALGORITHMS)
    if "fitness" in s:
        kw["fitness"] = _choice("fitness", s["fitness"], FITNESSES)
    if "energy" in s:
        kw["energy"] = _choice("energy", s["energy"], ENERGIES)
    if "init" in s:
        kw["init"] = _choice("init", s["init"], INITS)
    for name in ("sigma_error", "sigma_energy"):
        if s.get(name) == "silverman":  # sigma_error = "silverman": the rule, not a value
            s.pop(name)
            s[f"{name}_rule"] = "silverman"
    for name in ("sigma_error_rule", "sigma_energy_rule"):
        if name in s:
            kw[name] = _choice(name, s[name], SIGMA_RULES)
    if "reach" in s:
        kw["reach"] = _choice("reach", s["reach"], REACHES)
    if "boundary" in s:
        kw["boundary"] = _choice("boundary", s["boundary"], BOUNDARIES)
    if "target" in s:
        kw["target"] = _vector("target", s["target"], 3)
    if "start" in s:
        kw["start"] = _vector("start", s["start"], 4)
    for name in ("lambda", "duration", "pci", "pcc", "pmi", "pmc", "sigma_mut", "eta", "sigma_error", "sigma_energy"):
        if name in s:
            kw["lambda_" if name == "lambda" else name] = _number(name, s[name])
    for name in ("population", "samples", "coefficients", "seed", "quadrature", "starts", "polish"):
        if name in s:
            kw[name] = _number(name, s[name], integer=True)
    if s.get("generations") is not None:
        kw["generations"] = _number("generations", s["generations"], integer=True)
    cfg = RunConfig(**kw)
    _check_ranges(cfg, arm)
    return cfg


def _check_ranges(cfg: RunConfig, arm: Arm) -> None:
    if not 0.0 < cfg.lambda_ < 1.0:
        raise InputError(f"lambda must be in (0, 1), got {cfg.lambda_}")
    for name in ("pci", "pcc", "pmi", "pmc"):
        value = getattr(cfg, name)
        if not 0.0 <= value <= 1.0:
            raise InputError(f"{name} is a probability and must be in [0, 1], got {value}")
    if cfg.population < 2:
        raise InputError(f"population must be >= 2, got {cfg.population}")
    if cfg.starts < 1:
        raise InputError(f"starts must be >= 1, got {cfg.starts}")
    if cfg.polish < 0:
        raise InputError(f"polish must be >= 0 generations (0: never), got {cfg.polish}")
    if cfg.algorithm == "nsga2" and cfg.population % 4:
        raise InputError(
            f"nsga2 needs a population that is a multiple of 4 (DEAP's selTournamentDCD), got {cfg.population}"
        )
    if cfg.algorithm == "nsga2" and cfg.reach == "exact":
        raise InputError("nsga2 trades the error against the energy: reach exact would make every error 0; use penalty")
    if cfg.reach == "exact" and cfg.algorithm == "poly":
        raise InputError(
            "reach exact is for the CGA (and cmaes): the polynomial GA's regularisation (31)-(32) scales the "
            "coefficients, which moves the final configuration off the target"
        )
    if cfg.polish and cfg.algorithm != "cga":
        raise InputError(f"polish refines the CGA's spline samples; algorithm {cfg.algorithm!r} has none to refine")
    if cfg.algorithm in GA_ALGORITHMS and cfg.n_generations < 1:
        raise InputError(f"generations must be >= 1, got {cfg.n_generations}")
    if cfg.samples < 4:
        raise InputError(f"samples must be >= 4, got {cfg.samples}")
    if cfg.coefficients < 1:
        raise InputError(f"coefficients must be >= 1, got {cfg.coefficients}")
    if cfg.boundary == "rest" and cfg.algorithm == "poly" and cfg.coefficients < 3:
        raise InputError(
            f"coefficients must be >= 3 with boundary rest (qd(0) = qd(T) = 0 leaves N_T - 2 free), "
            f"got {cfg.coefficients}"
        )
    if not 0 <= cfg.quadrature <= MAX_QUADRATURE:
        raise InputError(
            f"quadrature must be 0 (the samples) or 1..{MAX_QUADRATURE} nodes per segment, got {cfg.quadrature}"
        )
    for name in ("duration", "sigma_mut", "eta", "sigma_error", "sigma_energy"):
        if getattr(cfg, name) <= 0:
            raise InputError(f"{name} must be > 0, got {getattr(cfg, name)}")
    if not 0 <= cfg.seed <= MAX_SEED:
        raise InputError(f"seed must be a whole number in [0, {MAX_SEED}] (2^64 - 1), got {cfg.seed}")
    for name in ("sigma_error", "sigma_energy"):
        if getattr(cfg, name) > MAX_SIGMA:
            raise InputError(
                f"{name} must be at most {MAX_SIGMA:g} (its square must be a finite number), got {getattr(cfg, name):g}"
            )
    need, have = memory_estimate(cfg), available_memory()
    if need > 0.8 * have:
        raise InputError(
            f"this run needs about {need / 2**30:.3g} GiB of memory (population {cfg.population}, "
            f"{cfg.samples} samples, quadrature {cfg.quadrature}, duration {cfg.duration:g} s); "
            f"this machine has {have / 2**30:.3g} GiB available"
        )
    lo, hi = np.degrees(arm.lower), np.degrees(arm.upper)
    for i, (v, a, b) in enumerate(zip(cfg.start, lo, hi, strict=True)):
        if not a - 1e-9 <= v <= b + 1e-9:
            raise InputError(f"start angle {i + 1} = {v} deg is outside the joint limits [{a:g}, {b:g}] deg")
    target = np.asarray(cfg.target)
    distance = float(np.linalg.norm(target))
    if distance > arm.reach + 1e-12:
        raise InputError(
            f"target {list(cfg.target)} is {distance:.4g} m from the shoulder; "
            f"the arm reaches {arm.reach:g} m (L2+L3+L4)"
        )
    if target[2] < -arm.lengths[0]:
        raise InputError(f"target z = {target[2]:g} m is below the foot of the base (z >= {-arm.lengths[0]:g} m)")


MAX_SEED = 2**64 - 1
MAX_SIGMA = 1e100
_WORKING_COPIES = 40  # float arrays of a population's trajectories alive at once in a generation (measured order)
_DENSE_COPIES = 30  # arrays of the 1 ms dense evaluation, the playback and MuJoCo's replay


def memory_estimate(cfg: RunConfig) -> int:
    """Bytes a run needs at its peak: the population's trajectories on the evaluation grid, or the
    dense (1 ms) evaluation, playback and MuJoCo replay of the result, whichever is larger."""
    points = cfg.samples if cfg.quadrature == 0 else cfg.quadrature * (cfg.samples - 1)
    population = cfg.population if cfg.algorithm in GA_ALGORITHMS else 8 * cfg.samples  # optimize: one gradient
    ga = population * max(points, cfg.samples, cfg.coefficients) * 4 * 8 * _WORKING_COPIES
    dense = (cfg.duration / 1e-3 + 1) * 4 * 8 * _DENSE_COPIES
    return int(max(ga, dense))


def available_memory() -> int:
    """Bytes of memory available to a new process (MemAvailable, else the physical memory)."""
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
    """The flat table of settings in a TOML file (InputError if missing or malformed)."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise InputError(f"config file not found: {path}") from None
    except IsADirectoryError:
        raise InputError(f"config file {path} is a folder, not a TOML file") from None
    except OSError as exc:
        raise InputError(f"config file {path} cannot be read ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"config file {path} is not valid TOML: {exc}") from None
    nested = [k for k, v in data.items() if isinstance(v, dict)]
    if nested:
        raise InputError(f"config file {path}: settings must be a flat table; found table(s) {', '.join(nested)}")
    return data
