"""JSON Schemas of ikbench's own log channels (``ikbench.*``, JSON-encoded in the MCAP files).

Every field is typed and described with its unit; required fields are listed; shapes are
ones Foxglove's JSON-schema parser accepts: every object has ``properties`` and no array
holds arrays (per-sample objects and per-joint arrays instead). The tests validate every
message of a run against its schema.
"""

from __future__ import annotations

from typing import Any

from ikbench.evaluation import STOP_REASONS
from ikbench.model import MAX_JOINTS
from ikbench.solvers import NAMES as ALGORITHMS

Schema = dict[str, Any]


def num(description: str) -> Schema:
    return {"type": "number", "description": description}


def integer(description: str) -> Schema:
    return {"type": "integer", "description": description}


def text(description: str, enum: tuple[str, ...] | None = None) -> Schema:
    out: Schema = {"type": "string", "description": description}
    if enum:
        out["enum"] = list(enum)
    return out


def flag(description: str) -> Schema:
    return {"type": "boolean", "description": description}


def vector(n: int, description: str) -> Schema:
    return {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n, "description": description}


def joint_vector(description: str) -> Schema:
    """One number per joint of the run's arm (4 on the report's; 1 to :data:`MAX_JOINTS`)."""
    return {
        "type": "array",
        "items": {"type": "number"},
        "minItems": 1,
        "maxItems": MAX_JOINTS,
        "description": description,
    }


def obj(description: str, properties: dict[str, Schema], optional: tuple[str, ...] = ()) -> Schema:
    return {
        "type": "object",
        "description": description,
        "properties": properties,
        "required": [k for k in properties if k not in optional],
    }


def document(title: str, schema: Schema) -> Schema:
    """A channel's top-level schema: ``schema`` named ``title``, with its JSON Schema dialect."""
    return {"title": title, "$schema": "https://json-schema.org/draft/2020-12/schema", **schema}


def array_of(items: Schema, description: str) -> Schema:
    return {"type": "array", "items": items, "description": description}


JOINTS4 = "one per joint of the arm (1..4 on the report's)"

SAMPLE = obj(
    "One sample of the trajectory",
    {
        "t": num("time since the start of the motion, s"),
        "q": joint_vector(f"joint angles, rad, {JOINTS4}"),
        "qd": joint_vector(f"joint velocities, rad/s, {JOINTS4}"),
        "qdd": joint_vector(f"joint accelerations, rad/s^2, {JOINTS4}"),
        "torque": joint_vector(f"analytic joint torques (Lagrangian model), N m, {JOINTS4}"),
    },
)

REPRESENTATION = obj(
    "What rebuilds q(t) exactly: a cubic spline through knots (kind spline) or a polynomial (kind polynomial)",
    {
        "kind": text("representation", ("spline", "polynomial")),
        "boundary": text("end conditions: free (the report's) or rest (qd(0) = qd(T) = 0)", ("free", "rest")),
        "duration": num("T, s"),
        "knots": array_of(
            obj("A knot of the spline", {"t": num("time, s"), "q": joint_vector(f"joint angles, rad, {JOINTS4}")}),
            "spline knots in time order (kind spline)",
        ),
        "coefficients": array_of(
            obj(
                "The coefficients of t^power",
                {"power": integer("m in a_m t^m"), "a": joint_vector(f"a_m, rad/s^m, {JOINTS4}")},
            ),
            "polynomial coefficients, power 0 first (kind polynomial)",
        ),
    },
    optional=("knots", "coefficients"),
)

TRAJECTORY_FIELDS: dict[str, Schema] = {
    "representation": REPRESENTATION,
    "samples": array_of(SAMPLE, "q, qd, qdd and the analytic torques at the sample times"),
    "fitness_value": num("fitness (21) of this trajectory (the energy alone for the reference optimiser)"),
    "error": num("e = |target - effector(T)|^2, m^2"),
    "simple_energy": num("simple energy (20) on the run's evaluation grid, 2 x J"),
    "torque_rms": num("torque RMS (18) on the run's evaluation grid, N m"),
}

BASELINE = obj(
    "The trivial baseline: the best IK configuration reached by joint-space interpolation",
    {
        "energy": num("its energy (the problem's kind)"),
        "simple_energy": num("its simple energy, 2 x J"),
        "torque_rms": num("its torque RMS, N m"),
        "error": num("its e, m^2"),
        "distance_mm": num("its distance to the target, mm"),
    },
)

REFERENCE = obj(
    "The run graded against the reference optimum of its problem (ikbench optimize)",
    {
        "energy": num("E*, the reference optimum's energy (the kind the run optimised)"),
        "simple_energy": num("simple energy of the optimal trajectory, 2 x J"),
        "torque_rms": num("torque RMS of the optimal trajectory, N m"),
        "torque_rms_dense": num("torque RMS of the optimal trajectory on a 1 ms grid, N m"),
        "error": num("e of the optimal trajectory, m^2"),
        "distance_mm": num("distance of the optimal trajectory to the target, mm"),
        "status": text("the optimiser's status", ("converged", "not converged", "infeasible")),
        "constraint_violation": num("|effector - target| of the optimum, m"),
        "starts": integer("refinements the reference's search ran (coarse phases and full problem)"),
        "local_optima": integer("distinct local optima the search met, summed over its resolutions"),
        "iterations": integer("SLSQP iterations over all refinements"),
        "elapsed_s": num("time the reference took, s"),
        "baseline": BASELINE,
        "cached": flag("true when read from the reference cache"),
        "optimality_ratio": num("E / E*, E the energy the run optimised"),
        "comparable": flag("the run ends within 1 mm of the target"),
        "note": text("why the ratio is not comparable, when it is not"),
    },
    optional=("note",),
)

SUMMARY_FIELDS: dict[str, Schema] = {
    "status": text("how the run ended", ("completed", "interrupted")),
    "algorithm": text("solver", (*ALGORITHMS, "optimize", "external")),
    "optimizer": text("the external optimiser's name (a suite run: algorithm external)"),
    "instance": text("the suite instance's id (a suite run)"),
    "formulation": text("the suite instance's formulation", ("exact", "constrained", "report")),
    "optimum": num("the instance's shipped E*, N m (a suite run)"),
    "precision": num("torque RMS / E* - 1 (a suite run)"),
    "fitness": text("fitness form (21)-(24), or energy for the reference optimiser"),
    "energy": text("the optimised energy", ("simple", "torque-rms")),
    "boundary": text("end conditions", ("free", "rest")),
    "quadrature": integer("Gauss-Legendre nodes per segment of the evaluation grid (0: the samples)"),
    "seed": integer("random seed"),
    "target": vector(3, "target position, m, world frame (origin at the shoulder)"),
    "effector": vector(3, "effector position at T, m"),
    "distance_mm": num("distance of the effector to the target at T, mm"),
    "torque_rms_dense": num("torque RMS of q(t) on a 1 ms grid, N m"),
    "log": text("path of this log"),
    "foxglove_layout": text("path of the Foxglove layout shipped with ikbench (import it in Foxglove)"),
    "generations": integer("generations of variation completed (0 for the optimiser)"),
    "evaluations": integer("trajectories scored (the polish's included)"),
    "polish_evaluations": integer("trajectories the memetic polish scored"),
    "elapsed_s": num("solver wall time, s"),
    "stop": text("why the search ended", STOP_REASONS),
    "reference": REFERENCE,
    "baseline": BASELINE,
    "solver_status": text("the optimiser's status", ("converged", "not converged", "infeasible")),
    "starts": integer("refinements the search ran (coarse phases and full problem)"),
    "local_optima": integer("distinct local optima the search met, summed over its resolutions"),
    "iterations": integer("SLSQP iterations over all refinements"),
    "constraint_violation": num("|effector - target| at the optimum, m"),
    "front": array_of(
        obj(
            "A point of the reference front: least energy subject to e <= epsilon",
            {"epsilon": num("the bound on e, m^2"), "error": num("e reached, m^2"), "energy": num("its energy")},
        ),
        "the reference error-energy front (optimize --front)",
    ),
}
SUITE_ONLY = ("optimizer", "instance", "formulation", "optimum", "precision")
OPTIMIZE_ONLY = (
    "front",
    "polish_evaluations",
    "baseline",
    "solver_status",
    "starts",
    "local_optima",
    "iterations",
    "constraint_violation",
)


def run_config_schema(settings: dict[str, Schema], optional: tuple[str, ...] = ()) -> Schema:
    """``ikbench.RunConfig`` from the settings' own descriptions (:data:`ikbench.config.SETTING_SCHEMAS`);
    ``optional``: settings a log written before them lacks."""
    return document("ikbench.RunConfig", obj("Every setting of the run (angles in degrees)", settings, optional))


_CHANNELS: dict[str, Schema] = {
    "ikbench.Generation": obj(
        "Figures of one generation (0: the initial population)",
        {
            "index": integer("generation, 0 = initial population"),
            "evaluations": integer("trajectories scored so far"),
            "best_fitness": num("best fitness (21) of the generation"),
            "mean_fitness": num("mean fitness of the generation"),
            "worst_fitness": num("worst fitness of the generation"),
            "best_error": num("e of the best individual, m^2"),
            "best_distance_mm": num("the best individual's distance to the target, mm"),
            "best_energy": num("optimised energy of the best individual"),
            "best_simple_energy": num("simple energy of the best individual, 2 x J"),
            "best_torque_rms": num("torque RMS of the best individual, N m"),
            "elapsed_s": num("time since the GA started, s"),
            "sigma_error": num("sigma_1 of (24) used this generation (Silverman's rule or the fixed value), m^2"),
            "sigma_energy": num("sigma_2 of (24) used this generation, energy units"),
        },
        optional=("best_distance_mm",),  # logs before ikbench wrote it
    ),
    "ikbench.Trajectory": obj(
        "The best trajectory of a generation",
        {**TRAJECTORY_FIELDS, "generation": integer("the generation it is the best of")},
        optional=("samples",),
    ),
    "ikbench.Result": obj(
        "The run's outcome and its best trajectory",
        {**SUMMARY_FIELDS, **TRAJECTORY_FIELDS},
        optional=("reference", "stop", *OPTIMIZE_ONLY, *SUITE_ONLY),  # stop: logs before it lack it
    ),
    "ikbench.Front": obj(
        "NSGA-II's first front of one generation",
        {
            "index": integer("generation, 0 = initial population"),
            "hypervolume": num("area dominated by the front within the reference point, m^2 x energy units"),
            "reference_point": obj(
                "the fixed reference point of the hypervolume (the initial population's worst, x 1.1)",
                {"error": num("e, m^2"), "energy": num("energy")},
            ),
            "members": array_of(
                obj("A front member", {"error": num("its e, m^2"), "energy": num("its energy")}),
                "the front, by increasing error",
            ),
        },
    ),
    "ikbench.OptimizeStart": obj(
        "One refinement of the reference optimiser (SLSQP), of a coarse phase or of the full problem",
        {
            "index": integer("refinement number, from 0"),
            "samples": integer("samples of the problem refined: fewer than the run's in a coarse phase"),
            "energy": num("energy of its local optimum"),
            "constraint_violation": num("|effector - target| of it, m"),
            "feasible": flag("reaches the target within 1 micrometre"),
            "success": flag("SLSQP reported success"),
            "iterations": integer("SLSQP iterations"),
            "best_energy": num("best feasible energy of the full problem so far (absent until one is feasible)"),
        },
        optional=("best_energy",),
    ),
    "ikbench.ValidationSummary": obj(
        "MuJoCo's check of a run's trajectory",
        {
            "passed": flag(
                "MuJoCo's torque RMS matches the logged one within the tolerance, and the simulation stayed stable"
            ),
            "failure": text("why the check failed (absent when it passed)"),
            "tolerance": num("relative tolerance"),
            "run_status": text("status of the run validated", ("completed", "interrupted", "incomplete", "truncated")),
            "validated": text("which trajectory was validated"),
            "algorithm": text("the run's solver"),
            "energy": text("the run's energy"),
            "boundary": text("the run's end conditions"),
            "evaluated_at": text("where the torque RMS was compared: the samples or the quadrature nodes"),
            "torque_rms_logged": num("torque RMS the run logged, N m"),
            "torque_rms_mujoco": num("torque RMS from MuJoCo's inverse dynamics at the same points, N m"),
            "relative_difference": num("|mujoco - logged| / mujoco"),
            "max_abs_torque_difference": num("largest |tau_mujoco - tau_analytic| at the samples, N m"),
            "max_abs_torque_difference_per_joint": joint_vector(f"the same per joint, N m, {JOINTS4}"),
            "samples_rebuilt_max_difference": num("largest |q(t_k) rebuilt - q_k logged|, rad"),
            "torque_rms_dense": num("torque RMS of q(t) at the model's timestep, N m"),
            "discretization_gap_percent": num("(sampled - dense) / dense, %"),
            "timestep_s": num("MuJoCo timestep, s"),
            "kp": num("PD gain, N m/rad"),
            "kd": num("PD gain, N m s/rad"),
            "tracking_rms_deg": num("RMS of simulated - planned joint angles, deg"),
            "final_effector": vector(3, "simulated effector at T, m"),
            "final_distance_to_plan_mm": num("simulated vs planned effector at T, mm"),
            "final_distance_to_target_mm": num("simulated effector to the target at T, mm"),
            "feedback_share": num("|PD torque| / |applied torque| over the motion"),
            "open_loop_final_distance_mm": num("open-loop simulated vs planned effector at T, mm"),
            "run_log": text("the run log validated"),
            "log": text("this validation log"),
            "recovered": text("for a truncated run log: what was recovered"),
        },
        optional=("recovered", "failure"),
    ),
    "ikbench.TorqueSample": obj(
        "Analytic and MuJoCo torques at one sample",
        {
            "t": num("time, s"),
            "analytic": joint_vector(f"Lagrangian model, N m, {JOINTS4}"),
            "mujoco": joint_vector(f"mj_inverse, N m, {JOINTS4}"),
            "difference": joint_vector(f"mujoco - analytic, N m, {JOINTS4}"),
        },
    ),
    "std_msgs/String": obj(
        "A text message: the robot description (the arm's URDF), where Foxglove and Lichtblick look for one",
        {"data": text("the URDF")},
    ),
}
SCHEMAS: dict[str, Schema] = {name: document(name, schema) for name, schema in _CHANNELS.items()}
