"""The 4-DOF arm: kinematics (4), Lagrangian dynamics (17)/(33)-(42), energies (18)-(20).

Every physical parameter is read from the compiled MuJoCo model (``models/arm4dof.xml``);
nothing here repeats a number of the arm.

Array convention (the one for the whole package): a configuration is the last axis of
length 4 (radians); a trajectory is shaped ``(..., samples, 4)``. All functions are
batched over any leading shape.

Dynamics. Joint 1 turns the arm about the vertical; joints 2-4 are parallel hinges, so
with the absolute planar angles phi_a = theta_2 + ... + theta_a (a = 2, 3, 4) the
Lagrangian of the arm splits into a vertical-plane chain and the turn about z. The
mass matrix is block diagonal: M_11(phi) for joint 1 and S^T (D o cos(phi_a - phi_b)) S
for the planar joints, S the lower-triangular matrix of ones with phi = S theta_2..4.
Lagrange's equations then give tau = M(q) qdd + h(q, qd) + g(q) in closed form, with the
constant matrices D, E and vector G built once from the model's masses, centres of mass
and inertias. This is the same model as the report's (33)-(42), evaluated without
4x4 homogeneous matrices, so a population of trajectories costs a few array operations.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ikbench.errors import InputError
from ikbench.model import compile_model, default_model_path, load_mujoco_model
from ikbench.parameters import read_parameters

if TYPE_CHECKING:
    import mujoco

# q @ _PLANAR gives the absolute planar angles phi_2..phi_4 (contiguous, unlike q[..., 1:]);
# x @ _CUMULATE is a running sum over the last axis of length 3.
_PLANAR = np.vstack([np.zeros((1, 3)), np.triu(np.ones((3, 3)))])
_CUMULATE = np.triu(np.ones((3, 3)))


def _rows(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``x @ m`` for a constant matrix or vector ``m``, as one product over all of ``x``'s rows.

    numpy multiplies a stack (``x`` of three or more axes) one small product at a time: for a
    population's ``(P, N, 4)`` trajectories that is 2-5x slower than one product, for the same
    numbers.
    """
    if x.ndim <= 2:
        return x @ m
    return (x.reshape(-1, x.shape[-1]) @ m).reshape(*x.shape[:-1], *m.shape[1:])


def _running_sum(x: np.ndarray, first: int = 0) -> np.ndarray:
    """The running sum of ``x[..., first : first + 3]`` over its last axis: ``x @ _PLANAR`` (``first`` 1, q
    of ``(..., 4)`` to phi_2..phi_4) or ``x @ _CUMULATE`` (``first`` 0, ``(..., 3)``), the numbers BLAS gives.

    BLAS sums each column in order, from 0.0 (so a zero comes out +0.0): three additions do the same
    without a matrix product's packing and zeroing (twice as fast on a population's arrays). A single
    row is left to BLAS, whose vector product sums in pairs.
    """
    if x.size <= x.shape[-1]:
        return _rows(x, _PLANAR if first else _CUMULATE)
    out = np.empty((*x.shape[:-1], 3), dtype=np.result_type(x, 0.0))
    np.add(x[..., first], 0.0, out=out[..., 0])
    np.add(out[..., 0], x[..., first + 1], out=out[..., 1])
    np.add(out[..., 1], x[..., first + 2], out=out[..., 2])
    return out


def _sum3(x: np.ndarray) -> np.ndarray:
    """``x.sum(-1, keepdims=True)`` over a last axis of length 3, in the order numpy adds them (the same
    numbers), without a reduction's per-element overhead (4-5x faster on these arrays)."""
    return x[..., 0:1] + x[..., 1:2] + x[..., 2:3]


def cos_sin(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos(x) and sin(x) from one tangent of the half angle, to a few ulp.

    numpy's float64 cos and sin are scalar loops, about 7x slower than its vectorised
    tan; the half-angle form needs one tan for both and stays exact at x = +-pi.
    """
    t = np.tan(0.5 * x)
    t2 = t * t
    d = 1.0 / (1.0 + t2)
    return (1.0 - t2) * d, 2.0 * t * d


def as_array(x: object, name: str, trailing: tuple[int | None, ...]) -> np.ndarray:
    """``x`` as a float array whose last axes match ``trailing`` (None: any length >= 2).

    Raises ValueError naming ``name``, the expected shape and what was given, or the
    presence of non-finite values.
    """
    a = np.asarray(x, dtype=float)
    want = "(..., " + ", ".join("N" if t is None else str(t) for t in trailing) + ")"
    if a.ndim < len(trailing):
        raise ValueError(f"{name}: expected an array shaped {want}, got shape {a.shape}")
    for got, t in zip(a.shape[a.ndim - len(trailing) :], trailing, strict=True):
        if (t is None and got < 2) or (t is not None and got != t):
            raise ValueError(f"{name}: expected an array shaped {want}, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: values must be finite (found NaN or infinity)")
    return a


def torque_rms_of(tau: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Torque RMS (18) of torques ``(..., M, 4)`` N m at M points -> ``(...)``.

    ``weights`` ``(M,)`` are the points' shares of the mean (summing to 1): None is
    the report's mean over the samples; quadrature weights / T give the integral form
    sqrt(sum_i (1/T) int tau_i^2 dt).
    """
    if weights is None:
        return np.sqrt((tau * tau).mean(axis=-2).sum(axis=-1))
    return np.sqrt(np.einsum("...ki,k->...", tau * tau, weights))


def base_angles(target: np.ndarray, start_base: float) -> tuple[float, float]:
    """theta_1 (rad) of the 4-DOF arm's front and back branches to ``target``; a target on the vertical axis
    keeps ``start_base``."""
    on_axis = target[0] == 0.0 and target[1] == 0.0
    front = float(start_base) if on_axis else float(np.arctan2(target[1], target[0]))
    back = front - np.pi if front > 0 else front + np.pi
    return front, float(back)


def integral_rms(t: np.ndarray, tau: np.ndarray) -> float:
    """Integral form of (18) on a fine grid ``t`` ``(K,)`` s: sqrt(sum_i (1/T) int tau_i^2 dt), trapezoidal rule."""
    return float(np.sqrt(np.trapezoid((tau * tau).sum(axis=1), t) / (t[-1] - t[0])))


class Arm:
    """The 4-DOF arm with batched kinematics, dynamics and energies.

    Build it with :meth:`Arm.load`; its parameters come from the MuJoCo model. Any other arm is a
    :class:`~ikbench.chain.Chain`, which offers the same methods (this is its closed-form fast path).
    """

    joints = 4
    closed_form = True
    name = "arm4dof"
    START_DEG = (90.0, -30.0, 30.0, -20.0)  # the report's start and target: the runs' defaults
    TARGET = (1.0, 1.0, 2.0)

    def __init__(self, model: mujoco.MjModel, xml: str, path: Path | None = None) -> None:
        self.model = model
        self.xml = xml
        self.path = path
        self.params = read_parameters(model)
        p = self.params
        m, lc, L = p.masses[1:], p.com[1:], p.lengths[1:]
        beyond = np.array([m[a + 1 :].sum() for a in range(3)])  # mass distal to link a
        # G_a: first moment of everything distal to joint a about it, along link a.
        self._G = m * lc + L * beyond
        E = np.empty((3, 3))
        for a in range(3):
            for b in range(3):
                lo, hi = min(a, b), max(a, b)
                E[a, b] = m[a] * lc[a] ** 2 + L[a] ** 2 * beyond[a] if a == b else L[lo] * self._G[hi]
        self._E = E
        self._D = E + np.diag(p.inertia_joint[1:])
        # Rotation about z: link inertia about the vertical is Iu s^2 + Iw c^2 per link.
        self._K = p.inertia_axial[1:] - p.inertia_other[1:]
        self._M11_const = p.inertia_other[1:].sum() + p.inertia_joint[0]
        self._L = L
        self._lengths_by_shape: dict[tuple[int, ...], np.ndarray] = {}

    def _lengths(self, shape: tuple[int, ...]) -> np.ndarray:
        """L2..L4 (m) broadcast to ``shape`` ``(..., 3)``, contiguous and read-only, made once per shape (a
        population's shape repeats every generation): numpy multiplies by a broadcast ``(3,)`` vector three
        values at a time, 8x slower than by an array of the same shape, for the same numbers."""
        out = self._lengths_by_shape.get(shape)
        if out is None:
            if len(self._lengths_by_shape) >= 16:  # a few shapes are in use at a time
                self._lengths_by_shape.clear()
            out = self._lengths_by_shape[shape] = np.broadcast_to(self._L, shape).copy()
            out.setflags(write=False)
        return out

    @classmethod
    def load(cls, path: str | Path | None = None) -> Arm:
        """The arm from an MJCF file (default: the bundled ``models/arm4dof.xml``)."""
        path = Path(path) if path is not None else default_model_path()
        model, xml = load_mujoco_model(path)
        return cls(model, xml, path)

    @classmethod
    def from_xml(cls, xml: str) -> Arm:
        """The arm from MJCF text (e.g. the model attached to a run log)."""
        return cls(compile_model(xml), xml)

    # -- parameters -------------------------------------------------------------
    @property
    def lengths(self) -> np.ndarray:
        """Link lengths L1..L4 (m)."""
        return self.params.lengths

    @property
    def masses(self) -> np.ndarray:
        """Link masses m1..m4 (kg)."""
        return self.params.masses

    @property
    def end_masses(self) -> np.ndarray:
        """The masses (kg) that weigh :meth:`speeds_squared`'s columns in the simple energy: m2..m4."""
        return self.params.masses[1:]

    @property
    def lower(self) -> np.ndarray:
        """Lower joint limits (rad)."""
        return self.params.lower

    @property
    def upper(self) -> np.ndarray:
        """Upper joint limits (rad)."""
        return self.params.upper

    @property
    def reach(self) -> float:
        """L2 + L3 + L4 (m): the farthest the effector gets from the shoulder."""
        return float(self._L.sum())

    def home(self) -> np.ndarray:
        """The default start (rad): the report's."""
        return np.radians(self.START_DEG)

    def home_target(self) -> np.ndarray:
        """The default target (m): the report's."""
        return np.array(self.TARGET)

    def final_fixed(self, target: np.ndarray, start: np.ndarray) -> dict[int, float]:
        """Joints whose final angle the target fixes: the base's, atan2(y, x) (the one nearest the start's at
        the axis), as the spline encoding keeps it."""
        return {0: float(base_angles(np.asarray(target, dtype=float), float(start[0]))[0])}

    def refuse_target(self, target: np.ndarray) -> None:
        """InputError unless ``target`` (m) is within reach: at most L2 + L3 + L4 from the shoulder, not below
        the foot of the base."""
        target = np.asarray(target, dtype=float)
        distance = math.hypot(*target)  # no overflow warning for a huge target
        if distance > self.reach + 1e-12:
            raise InputError(
                f"target {target.tolist()} is {distance:.4g} m from the shoulder; "
                f"the arm reaches {self.reach:g} m (L2+L3+L4)"
            )
        if target[2] < -self.lengths[0]:
            raise InputError(f"target z = {target[2]:g} m is below the foot of the base (z >= {-self.lengths[0]:g} m)")

    # -- kinematics ---------------------------------------------------------------
    def _planar(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return cos_sin(_running_sum(q, 1))

    def joint_positions(self, q: object) -> np.ndarray:
        """Foot, shoulder, elbow, wrist, effector positions (m), ``(..., 4)`` -> ``(..., 5, 3)``."""
        q = as_array(q, "q", (4,))
        c, s = self._planar(q)
        rho = np.concatenate([np.zeros((*q.shape[:-1], 2)), _running_sum(self._L * c)], axis=-1)
        z = np.concatenate(
            [
                np.full((*q.shape[:-1], 1), -self.lengths[0]),
                np.zeros((*q.shape[:-1], 1)),
                _running_sum(self._L * s),
            ],
            axis=-1,
        )
        c1, s1 = np.cos(q[..., :1]), np.sin(q[..., :1])
        return np.stack([c1 * rho, s1 * rho, z], axis=-1)

    def effector(self, q: object) -> np.ndarray:
        """Effector position (m) by (4): ``(..., 4)`` rad -> ``(..., 3)``."""
        return self.effector_unchecked(as_array(q, "q", (4,)))

    def effector_unchecked(self, q: np.ndarray) -> np.ndarray:
        """:meth:`effector` without its input checks: the batched inner loops' fast path."""
        c, s = self._planar(q)
        r = _rows(c, self._L)
        return np.stack([np.cos(q[..., 0]) * r, np.sin(q[..., 0]) * r, _rows(s, self._L)], axis=-1)

    def effector_jacobian(self, q: np.ndarray) -> np.ndarray:
        """d effector / d q (m/rad), ``(..., 4)`` -> ``(..., 3, 4)``. No input checks."""
        c, s = self._planar(q)
        c1, s1 = np.cos(q[..., :1]), np.sin(q[..., :1])
        r = _rows(c, self._L)
        dr = _rows(-(s * self._L), _CUMULATE.T)  # d r / d q_2..q_4: r = sum_a L_a cos(phi_a)
        jac = np.empty((*q.shape[:-1], 3, 4))
        jac[..., 0, 0], jac[..., 1, 0], jac[..., 2, 0] = -s1[..., 0] * r, c1[..., 0] * r, 0.0
        jac[..., 0, 1:], jac[..., 1, 1:] = c1 * dr, s1 * dr
        jac[..., 2, 1:] = _rows(c * self._L, _CUMULATE.T)
        return jac

    # -- dynamics -------------------------------------------------------------------
    def mass_matrix(self, q: object) -> np.ndarray:
        """Joint-space inertia matrix M(q) (kg m^2), ``(..., 4)`` -> ``(..., 4, 4)``."""
        q = as_array(q, "q", (4,))
        c, s = self._planar(q)
        M = np.zeros((*q.shape[:-1], 4, 4))
        M[..., 0, 0] = self._m11(c, s, _rows(c, self._E))
        cos_ab = c[..., :, None] * c[..., None, :] + s[..., :, None] * s[..., None, :]
        S = np.tril(np.ones((3, 3)))
        M[..., 1:, 1:] = S.T @ (self._D * cos_ab) @ S
        return M

    def _m11(self, c: np.ndarray, s: np.ndarray, Ec: np.ndarray) -> np.ndarray:
        """M11 (kg m^2), the base's inertia: c E c + K s^2 + const, from ``Ec`` = c @ E."""
        return (_sum3(c * Ec) + _sum3(self._K * s * s))[..., 0] + self._M11_const

    def torques(self, q: object, qd: object, qdd: object) -> np.ndarray:
        """Joint torques (N m), tau = M(q) qdd + h(q, qd) + g(q): each ``(..., 4)`` -> ``(..., 4)``."""
        q = as_array(q, "q", (4,))
        qd = as_array(qd, "qd", (4,))
        qdd = as_array(qdd, "qdd", (4,))
        if not (q.shape == qd.shape == qdd.shape):
            raise ValueError(f"q, qd, qdd must have one shape, got {q.shape}, {qd.shape}, {qdd.shape}")
        return self.torques_unchecked(q, qd, qdd)

    def torques_unchecked(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """:meth:`torques` without its input checks: the batched inner loops' fast path."""
        return self.torques_vjp(q, qd, qdd)[0]  # complex-safe, for complex-step checks

    def torques_vjp(
        self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
    ) -> tuple[np.ndarray, Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]]:
        """Torques (N m) ``(..., 4)`` and their pullback: ``pull(g)`` gives the gradients in q, qd, qdd
        of sum(g * tau), each ``(..., 4)`` (reverse mode, written by hand). No input checks; the
        value is complex-safe.

        The one implementation of the equations of motion (:meth:`torques` is its value). The
        pullback is what an objective of the torques needs for its gradient, at about the cost
        of the torques once more (complex steps cost 8-12 times as much).
        """
        c, s = self._planar(q)
        w = _running_sum(qd, 1)
        a = _running_sum(qdd, 1)
        w1, a1 = qd[..., :1], qdd[..., :1]
        w2 = w * w
        # The planar joints: the four vectors of their equations, each times D; Q_b the generalised
        # force of absolute angle b (tau_a = sum of Q_b for b >= a). The base: M11(phi) a1 plus the
        # Coriolis terms through dM11 / dphi.
        caD, saD, cwD, swD = (_rows(v, self._D) for v in (c * a, s * a, c * w2, s * w2))
        Ec = _rows(c, self._E)
        half_dM11 = self._K * c - Ec
        dM11 = 2.0 * s * half_dM11
        along_c = caD - swD + self.params.gravity * self._G  # Q's factors of c and of s
        along_s = saD + cwD
        Q = c * along_c + s * along_s - 0.5 * w1 * w1 * dM11
        m11 = self._m11(c, s, Ec)[..., None]
        dm_w = _sum3(dM11 * w)
        tau = np.concatenate([m11 * a1 + w1 * dm_w, _rows(Q, _CUMULATE.T)], axis=-1)

        def pull(g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            g0, gQ = g[..., :1], _running_sum(g[..., 1:])
            # tau_0 = m11 a1 + w1 (dM11 . w) and Q, into dM11, w1 and w
            g_dM11 = g0 * w1 * w - 0.5 * w1 * w1 * gQ
            g_w1 = g0 * dm_w - w1 * _sum3(gQ * dM11)
            # into the four vectors times D (D symmetric): gQ c D for c a (and, negated, for s w2),
            # gQ s D for s a and for c w2
            gcD, gsD = _rows(gQ * c, self._D), _rows(gQ * s, self._D)
            g_a = gcD * c + gsD * s
            g_w = g0 * w1 * dM11 + 2.0 * w * (gsD * c - gcD * s)
            # c and s: through Q, V, dM11 = 2 s (K c - E c) and m11 = c E c + K s^2
            sg = s * g_dM11
            gc = gQ * along_c + gcD * a + gsD * w2 + 2.0 * self._K * sg - _rows(2.0 * sg, self._E) + 2.0 * g0 * a1 * Ec
            gs = gQ * along_s + gsD * a - gcD * w2 + 2.0 * g_dM11 * half_dM11 + 2.0 * g0 * a1 * self._K * s
            g_phi = c * gs - s * gc
            gq = _rows(g_phi, _PLANAR.T)
            gqd = _rows(g_w, _PLANAR.T)
            gqd[..., :1] += g_w1
            gqdd = _rows(g_a, _PLANAR.T)
            gqdd[..., :1] += g0 * m11
            return gq, gqd, gqdd

        return tau, pull

    # -- energies -----------------------------------------------------------------------
    def simple_energy(self, q: object, qd: object) -> np.ndarray:
        """Simple energy (20): sum over samples and links 2-4 of m_i |v_i(t_k+1)^2 - v_i(t_k)^2|.

        v_i is the speed (m/s) of the distal end of link i (elbow, wrist, effector).
        ``(..., N, 4)`` -> ``(...)``, in J x 2 (i.e. 2 sum |dK_i|).
        """
        q = as_array(q, "q", (None, 4))
        qd = as_array(qd, "qd", (None, 4))
        if q.shape != qd.shape:
            raise ValueError(f"q and qd must have one shape, got {q.shape} and {qd.shape}")
        return self.simple_energy_unchecked(q, qd)

    def simple_energy_unchecked(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """:meth:`simple_energy` without its input checks: the batched inner loops' fast path."""
        v2 = self.speeds_squared(q, qd)
        return _rows(np.abs(np.diff(v2, axis=-2)), self.params.masses[1:]).sum(-1)

    def speeds_squared(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """v_i^2 (m^2/s^2) of the elbow, wrist and effector (ends of links 2-4): ``(..., 4)`` -> ``(..., 3)``.

        No input checks (an inner function of the energies).
        """
        return self.speeds_squared_vjp(q, qd)[0]

    def speeds_squared_vjp(
        self, q: np.ndarray, qd: np.ndarray
    ) -> tuple[np.ndarray, Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]]:
        """:meth:`speeds_squared` ``(..., 3)`` and its pullback: ``pull(g)`` gives the gradients in q and
        qd of sum(g * v^2), each ``(..., 4)`` (reverse mode, by hand). No input checks; the value is
        complex-safe."""
        c, s = self._planar(q)
        w = _running_sum(qd, 1)
        L = self._lengths(c.shape)
        cL, sL = c * L, s * L
        rho = _running_sum(cL)
        rho_dot = _running_sum(sL * w)  # sign dropped: only its square is used
        z_dot = _running_sum(cL * w)
        w1 = qd[..., 0:1]
        v2 = rho_dot * rho_dot + z_dot * z_dot + rho * rho * (w1 * w1)

        def pull(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            g_sLw = _rows(2.0 * rho_dot * g, _CUMULATE.T)  # into sL * w
            g_cLw = _rows(2.0 * z_dot * g, _CUMULATE.T)  # into cL * w
            g_cL = _rows(2.0 * rho * w1 * w1 * g, _CUMULATE.T) + g_cLw * w
            g_phi = (c * g_sLw * w - s * g_cL) * L
            gqd = _rows(g_sLw * sL + g_cLw * cL, _PLANAR.T)
            gqd[..., :1] += 2.0 * w1 * _sum3(rho * rho * g)
            return _rows(g_phi, _PLANAR.T), gqd

        return v2, pull

    def torque_rms(self, q: object, qd: object, qdd: object, weights: np.ndarray | None = None) -> np.ndarray:
        """Torque RMS (18) (N m): sqrt(sum_i mean_k tau_i(t_k)^2), ``(..., N, 4)`` -> ``(...)``.

        ``weights`` as in :func:`torque_rms_of` (None: the plain mean over the points).
        """
        q = as_array(q, "q", (None, 4))
        return torque_rms_of(self.torques(q, qd, qdd), weights)
