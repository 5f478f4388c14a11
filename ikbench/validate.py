"""Replay a run's best trajectory in MuJoCo: the physics check behind "MuJoCo-validated".

From the run log alone (config, attached model, result):

1. Inverse dynamics: ``mujoco.mj_inverse`` at every logged sample (q, qd, qdd) on the
   attached model -> MuJoCo's torques and torque RMS (18), compared with the torque RMS
   the GA recorded. Pass when the relative difference is <= ``tolerance``.
2. Dense check: q(t) rebuilt from the logged representation at the model's timestep;
   the integral form of (18) vs the sampled figure (information: were N_s samples enough?).
3. Forward simulation with the model's integrator from (q(0), qd(0)), driven by the
   inverse-dynamics torques along q(t) plus a PD correction; and once open loop.

MuJoCo treats joint limits as constraints. The plan is a rigid-body motion, so the
constraint solver is disabled in both checks: MuJoCo's torques are then pure rigid-body
torques, as the SPEC asks of the model, even where q(t) touches a limit between samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from ikbench.arm import integral_rms, torque_rms_of
from ikbench.errors import InputError
from ikbench.figures import TorquesFigure, TrackingFigure
from ikbench.files import prepare_out_dir
from ikbench.inputs import checked_run
from ikbench.mjcf import rigid_model
from ikbench.model import effector_site, inverse_dynamics
from ikbench.runlog import (
    MOTION_START_S,
    PLAYBACK_RATE_HZ,
    SEARCH_SPAN_S,
    SIM,
    WHOLE_FILE_CHUNK_SIZE,
    McapLog,
    RunLog,
    sampled,
)
from ikbench.scene import ArmScene
from ikbench.standby import Standby, plotting_beside
from ikbench.trajectory import Trajectory, evaluation_nodes, trajectory_from_dict

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

VALIDATION_LOG_NAME = "validation.mcap"
SIMULATED_PREFIX = "sim/"  # frame prefix of the simulated arm in validation.mcap
GHOST_RGBA = (1.0, 0.55, 0.1, 0.4)  # the simulated arm, drawn over the planned one
DEFAULT_KP = 400.0  # N m / rad
DEFAULT_KD = 40.0  # N m s / rad
MAX_SPEED = 1e4  # rad/s: a joint faster than this has left any motion the plan asks for (the PD diverged)


# Feedback gains past this are no controller: MuJoCo's 1 ms step diverged at 1e9 (N m/rad, N m s/rad) on the
# default run, and gains such as 1e300 make the replay's numbers infinite, which no summary can hold.
MAX_GAIN = 1e9


def _algorithm_name(run: RunLog) -> object:
    """The run's algorithm; an outside optimiser's own name (its result's ``optimizer``), not ``external``."""
    algorithm = run.config.get("algorithm")
    optimizer = (run.result or {}).get("optimizer")
    return f"{optimizer} (external)" if algorithm == "external" and isinstance(optimizer, str) else algorithm


def rigid_body_model(xml: str, closed_form: bool = True) -> mujoco.MjModel:
    """The attached model compiled with its constraint solver (joint limits) disabled; for a chain, also its
    armature, damping, springs, friction and actuators (:func:`ikbench.mjcf.rigid_model`: the dynamics the
    chain computes; the replay applies its torques as generalised forces)."""
    model = mujoco.MjModel.from_xml_string(xml)
    if not closed_form:
        return rigid_model(model)
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    return model


@dataclass
class Simulation:
    """A forward simulation of the plan: times, states and the torques applied."""

    t: np.ndarray  # (K,) s
    q: np.ndarray  # (K, 4) rad
    qd: np.ndarray
    feedforward: np.ndarray  # (K-1, 4) N m applied on each step
    feedback: np.ndarray  # (K-1, 4) N m
    effector: np.ndarray  # (3,) m at the end
    unstable_at: float | None = None  # s: where MuJoCo found the motion diverging (then held there)


def simulate(
    model: mujoco.MjModel,
    t: np.ndarray,
    q_ref: np.ndarray,
    qd_ref: np.ndarray,
    feedforward: np.ndarray,
    kp: float | np.ndarray,
    kd: float | np.ndarray,
) -> Simulation:
    """MuJoCo forward dynamics at the model's timestep from (q_ref[0], qd_ref[0]).

    On the step from t_k the motors apply feedforward[k] + kp (q_ref - q) + kd (qd_ref - qd) (gains
    numbers, or matrices ``(n, n)``),
    held over the step by the model's integrator. ``t`` ``(K,)`` must be the timestep grid;
    ``feedforward`` is ``(K-1, n)``, one torque per step. The 4-DOF arm's torques drive its motors
    (``ctrl``); a model whose actuation is off (a chain's rigid model) takes them as generalised forces.
    """
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = q_ref[0], qd_ref[0]
    mujoco.mj_forward(model, data)
    n, joints = len(t), model.nv
    motors = not model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
    applied = data.ctrl if motors else data.qfrc_applied
    q, qd = np.empty((n, joints)), np.empty((n, joints))
    q[0], qd[0] = data.qpos, data.qvel
    fb = np.zeros((n - 1, joints))
    unstable_at = None
    diverged = int(mujoco.mjtWarning.mjWARN_BADQACC)
    for k in range(n - 1):
        fb[k] = _times(kp, q_ref[k] - data.qpos) + _times(kd, qd_ref[k] - data.qvel)
        applied[:] = np.nan_to_num(feedforward[k] + fb[k], posinf=1e300, neginf=-1e300)
        mujoco.mj_step(model, data)
        state_finite = np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()
        if data.warning[diverged].number or not state_finite or np.abs(data.qvel).max() > MAX_SPEED:
            # MuJoCo resets a diverged simulation: hold the last sound state, and say where it went
            unstable_at = float(t[k + 1])
            q[k + 1 :], qd[k + 1 :], fb[k:] = q[k], qd[k], 0.0
            data.qpos[:], data.qvel[:] = q[k], qd[k]
            break
        q[k + 1], qd[k + 1] = data.qpos, data.qvel
    mujoco.mj_kinematics(model, data)
    site = effector_site(model)
    return Simulation(t, q, qd, feedforward.copy(), fb, data.site_xpos[site].copy(), unstable_at)


def joint_inertia(model: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    """The joint-space inertia matrix M ``(n, n)`` (kg m^2) at ``q``: what a chain's replay multiplies its
    feedback by, M (kp e + kd e'), so kp and kd set one stiffness (kp = omega^2, kd = 2 zeta omega) for light
    and heavy joints alike (the Panda's wrist against its shoulder: 1e-3 against 1 kg m^2)."""
    n = model.nv
    states = np.repeat(np.asarray(q, dtype=float)[None], n + 1, axis=0)
    accelerations = np.vstack([np.zeros(n), np.eye(n)])  # M e_j = tau(q, 0, e_j) - tau(q, 0, 0)
    tau = inverse_dynamics(model, states, np.zeros_like(states), accelerations)
    return (tau[1:] - tau[0]).T.copy()


def _times(gain: float | np.ndarray, error: np.ndarray) -> np.ndarray:
    return gain @ error if isinstance(gain, np.ndarray) else gain * error


def validate(
    log: str | Path,
    out_dir: str | Path | None = None,
    tolerance: float = 1e-9,
    kp: float = DEFAULT_KP,
    kd: float = DEFAULT_KD,
    render: str | Path | None = None,
    figures: bool | Standby = True,
) -> dict:
    """Validate ``log`` (a run.mcap) in MuJoCo; write validation.mcap and figures; return the summary.

    The figures are drawn by a standby process (``figures``, or one started here) that imports the
    plotting while the log is checked and replayed, one figure per process."""
    if not (np.isfinite(tolerance) and tolerance > 0):
        raise InputError(f"tolerance must be a positive number, got {tolerance}")
    for name, gain in (("kp", kp), ("kd", kd)):
        if not (np.isfinite(gain) and 0 <= gain <= MAX_GAIN):
            raise InputError(f"{name} must be a number in [0, {MAX_GAIN:g}], got {gain}")
    if render is not None:
        from ikbench.render import check_render_path

        check_render_path(render)
    with plotting_beside(figures) as painter:
        return _replay(log, out_dir, tolerance, kp, kd, render, painter)


def _replay(
    log: str | Path,
    out_dir: str | Path | None,
    tolerance: float,
    kp: float,
    kd: float,
    render: str | Path | None,
    painter: Standby | None,
) -> dict:
    """:func:`validate` of settings it checked, its figures drawn by ``painter`` (None: no figures)."""
    run, cfg, arm = checked_run(log)
    out = prepare_out_dir(out_dir if out_dir is not None else run.path.parent)
    plan, run_status = run.latest_trajectory(), run.status
    try:
        traj: Trajectory = trajectory_from_dict(plan["representation"])
        ts, qs, qds, qdds = sampled(plan, cfg.problem.samples)
        logged_rms = float(plan["torque_rms"])
        target = np.asarray(cfg.problem.target, dtype=float)
        quadrature = cfg.problem.quadrature
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{run.path}: the logged trajectory is malformed ({exc})") from None
    model = rigid_body_model(run.model_xml, arm.closed_form)

    # 1. inverse dynamics at the points the run evaluated: the samples (as logged), or the
    # quadrature nodes (the representation evaluated there), with the run's weights.
    tau_mj = inverse_dynamics(model, qs, qds, qdds)
    # A crafted log's samples, or an attached model's masses, can take the dynamics past any float: refused
    # below, before anything is written.
    with np.errstate(over="ignore", invalid="ignore"):
        tau_an = arm.torques(qs, qds, qdds)
        if quadrature:
            tg, weights = evaluation_nodes(len(ts), traj.duration, quadrature)
            mujoco_rms = float(torque_rms_of(inverse_dynamics(model, *traj.evaluate(tg)), weights))
        else:
            mujoco_rms = float(torque_rms_of(tau_mj))
        finite = np.isfinite(tau_mj).all() and math.isfinite(float(torque_rms_of(tau_an))) and math.isfinite(mujoco_rms)
    if not finite:
        raise InputError(
            f"{run.path}: the logged samples (their velocities, accelerations) and the attached model (its "
            "masses, inertias) give torques beyond any number: no arm's motion has them"
        )
    relative = abs(mujoco_rms - logged_rms) / max(abs(mujoco_rms), 1e-300)
    q_rebuilt = traj.evaluate(ts)[0]

    # 2. dense check at the model's timestep
    dt = float(model.opt.timestep)
    steps = round(traj.duration / dt)
    td = np.linspace(0.0, traj.duration, steps + 1)
    q_dense, qd_dense, qdd_dense = traj.evaluate(td)
    tau_dense = inverse_dynamics(model, q_dense, qd_dense, qdd_dense)
    dense_rms = integral_rms(td, tau_dense)

    # 3. forward simulation, closed and open loop. The torque is held over each step, so
    # the feedforward is the plan's torque at the step's midpoint (second-order accurate).
    feedforward = inverse_dynamics(model, *traj.evaluate(td[:-1] + 0.5 * dt))
    # a chain's gains are per unit of inertia (its joints' inertias span three orders of magnitude)
    gain: float | np.ndarray = 1.0 if arm.closed_form else joint_inertia(model, q_dense[0])
    closed = simulate(model, td, q_dense, qd_dense, feedforward, kp * gain, kd * gain)
    opened = simulate(model, td, q_dense, qd_dense, feedforward, 0.0, 0.0)
    planned_end = arm.effector(q_dense[-1])
    applied = closed.feedforward + closed.feedback
    feedback_share = float(np.linalg.norm(closed.feedback) / max(float(np.linalg.norm(applied)), 1e-300))

    passed = bool(relative <= tolerance) and closed.unstable_at is None
    summary = {
        "passed": passed,
        "tolerance": tolerance,
        "run_status": run_status,
        "validated": "best-so-far trajectory of an unfinished run" if run_status != "completed" else "final result",
        "algorithm": _algorithm_name(run),
        "energy": run.config.get("energy"),
        "boundary": run.config.get("boundary", "free"),
        "evaluated_at": f"{quadrature} Gauss-Legendre nodes per segment" if quadrature else "the samples",
        "torque_rms_logged": logged_rms,
        "torque_rms_mujoco": mujoco_rms,
        "relative_difference": relative,
        "max_abs_torque_difference": float(np.abs(tau_mj - tau_an).max()),
        "max_abs_torque_difference_per_joint": np.abs(tau_mj - tau_an).max(axis=0).tolist(),
        "samples_rebuilt_max_difference": float(np.abs(q_rebuilt - qs).max()),
        "torque_rms_dense": dense_rms,
        "discretization_gap_percent": (mujoco_rms - dense_rms) / dense_rms * 100.0,
        "timestep_s": dt,
        "kp": kp,
        "kd": kd,
        "tracking_rms_deg": float(np.degrees(np.sqrt(np.mean((closed.q - q_dense) ** 2)))),
        "final_effector": closed.effector.tolist(),
        "final_distance_to_plan_mm": float(np.linalg.norm(closed.effector - planned_end) * 1000),
        "final_distance_to_target_mm": float(np.linalg.norm(closed.effector - target) * 1000),
        "feedback_share": feedback_share,
        "open_loop_final_distance_mm": float(np.linalg.norm(opened.effector - planned_end) * 1000),
        "run_log": str(run.path),
        "log": str(out / VALIDATION_LOG_NAME),
    }
    if closed.unstable_at is not None:
        summary["failure"] = (
            f"the forward simulation with kp = {kp:g}, kd = {kd:g} diverged at t = {closed.unstable_at:.4g} s "
            f"(MuJoCo's timestep {dt:g} s is too long for these gains); lower --kp/--kd"
        )
    elif not passed:
        summary["failure"] = "MuJoCo's torque RMS differs beyond the tolerance"
    if run.recovery:
        summary["recovered"] = run.recovery
    _write_log(out / VALIDATION_LOG_NAME, run, arm, summary, ts, tau_an, tau_mj, closed, target)
    if painter is not None:
        drawn = {
            "torques.png": TorquesFigure(ts, tau_an, tau_mj, td, tau_dense),
            "tracking.png": TrackingFigure(
                td, np.degrees(q_dense), np.degrees(closed.q), np.degrees(arm.lower), np.degrees(arm.upper)
            ),
        }
        summary["figures"] = [str(p) for p in painter.run(drawn, out, True)]
    if render is not None:
        from ikbench.render import render_motion

        summary["render"] = str(render_motion(arm, closed.t, closed.q, target, render))
    return summary


def _write_log(
    path: Path,
    run: RunLog,
    arm: AnyArm,
    summary: dict,
    ts: np.ndarray,
    tau_an: np.ndarray,
    tau_mj: np.ndarray,
    sim: Simulation,
    target: np.ndarray,
) -> None:
    """validation.mcap, on its run's timeline: the summary where the search ends, the torques and MuJoCo's
    arm (a ghost on the same base, frames prefixed ``sim/``) moving with the planned one."""
    if path.exists():
        path.unlink()  # a validation log is derived from the run: replacing it loses nothing
    log = McapLog(path, run.model_xml, chunk_size=WHOLE_FILE_CHUNK_SIZE, origin_ns=run.origin_ns)
    try:
        end = log.at(SEARCH_SPAN_S)
        log.write("/validation/summary", "ikbench.ValidationSummary", summary, end)
        verdict = "passed" if summary["passed"] else "FAILED"
        log.event(
            "info" if summary["passed"] else "error",
            f"validation {verdict}: relative torque-RMS difference {summary['relative_difference']:.3g}",
            end,
        )
        start = log.at(MOTION_START_S)
        for tk, a, m in zip(ts, tau_an, tau_mj, strict=True):
            sample = {"t": tk, "analytic": a, "mujoco": m, "difference": m - a}
            log.write("/validation/torques", "ikbench.TorqueSample", sample, start + round(float(tk) * 1e9))
        # the simulated motion: joint states (angle, velocity, applied torque) and frames at 100 Hz
        scene = ArmScene(arm.model, prefix=SIMULATED_PREFIX)
        log.robot(scene, SIM)
        stride = max(1, round(1.0 / (PLAYBACK_RATE_HZ * (sim.t[1] - sim.t[0]))))
        applied = sim.feedforward + sim.feedback
        effort = np.vstack([applied, applied[-1:]])[::stride]
        q = sim.q[::stride]
        log.playback(
            scene, SIM, sim.t[::stride], q, sim.qd[::stride], effort, target, start, arm.effector(q), GHOST_RGBA
        )
    finally:
        log.close()
