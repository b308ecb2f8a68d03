"""Nominal unified model of the paper's section 2.2 in NED: M(q) q'' + C(q, q') q' + G(q) = u + d.

q = [x, y, z, roll, pitch, yaw] with the position in NED (m) and Z-Y-X Euler angles (rad).
- translational block: M = m I, C = 0, G = [0, 0, -m g] (gravity is +z in NED), u_p = R(eta) [0, 0, -T];
- rotational block from the Euler kinematics omega_frd = W(eta) eta':  M = W^T J W,
  C eta' = W^T (J W' eta' + omega x J omega), u_eta = W^T tau_frd.

The per-tick quantities are computed once, in scalar math, as a `ModelTerms`; law and observer both read it. The
scalar functions (`model_terms`, `translational_terms`, `wt_mul`, `wt_solve`, `rotational_effort`,
`lumped_disturbance`) are compiled with numba (`offboard.jit.njit`) and take the model's parameters as a float
array (`UnifiedModel.params`, slots MODEL_*); `UnifiedModel` holds the parameters and calls them. The matrix forms
(`mass_matrix`, `coriolis_matrix`) exist for tests and analysis (numpy).
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from ..frames import GRAVITY_M_S2
from ..jit import njit

Vec3 = tuple[float, float, float]


def euler_rate_matrix_and_derivative(roll: float, pitch: float, droll: float, dpitch: float
                                     ) -> tuple[np.ndarray, np.ndarray]:
    """W(eta) (omega_frd = W eta') and its time derivative W' (numpy, for analysis and tests)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    w = np.array([[1.0, 0.0, -sp], [0.0, cr, sr * cp], [0.0, -sr, cr * cp]])
    wd = np.array([
        [0.0, 0.0, -cp * dpitch],
        [0.0, -sr * droll, cr * cp * droll - sr * sp * dpitch],
        [0.0, -cr * droll, -sr * cp * droll - cr * sp * dpitch],
    ])
    return w, wd


class ModelTerms(NamedTuple):
    """Everything one tick needs of the model at (q, q'), as floats.

    cr, sr, cp, sp: cos/sin of roll and pitch; omega: body rates W eta' (rad/s, FRD); j_omega: J omega;
    gyro: omega x J omega; wd_etad: W' eta'; momentum: p = M q' (6); explained_rate: h with p' = u + d + h (6),
    h = M' q' - C q' - G."""
    cr: float
    sr: float
    cp: float
    sp: float
    omega: Vec3
    j_omega: Vec3
    gyro: Vec3
    wd_etad: Vec3
    momentum: tuple
    explained_rate: tuple


# slots of UnifiedModel.params
MODEL_MASS_KG = 0
MODEL_JX_KG_M2 = 1              # principal inertia, FRD
MODEL_JY_KG_M2 = 2
MODEL_JZ_KG_M2 = 3
MODEL_WEIGHT_N = 4              # m g
MODEL_N_PARAMS = 5


@njit
def wt_mul(cr: float, sr: float, cp: float, sp: float, x: float, y: float, z: float) -> Vec3:
    """W(eta)^T v: body torque (N m, FRD) -> generalized (Euler) torque."""
    return x, cr * y - sr * z, -sp * x + sr * cp * y + cr * cp * z


@njit
def wt_solve(cr: float, sr: float, cp: float, sp: float, x: float, y: float, z: float) -> Vec3:
    """W(eta)^-T v: generalized (Euler) torque -> body torque (N m, FRD); singular at pitch = +-90 deg."""
    tp = sp / cp
    return (x,
            sr * tp * x + cr * y + sr / cp * z,
            cr * tp * x - sr * y + cr / cp * z)


@njit
def model_terms(params: np.ndarray, q: tuple, q_dot: tuple) -> ModelTerms:
    """The `ModelTerms` at (q, q') (6-tuples of floats: m, rad and m/s, rad/s) for the parameters `params`."""
    mass_kg, weight_n = float(params[MODEL_MASS_KG]), float(params[MODEL_WEIGHT_N])
    jx, jy, jz = float(params[MODEL_JX_KG_M2]), float(params[MODEL_JY_KG_M2]), float(params[MODEL_JZ_KG_M2])
    cr, sr = math.cos(q[3]), math.sin(q[3])
    cp, sp = math.cos(q[4]), math.sin(q[4])
    dr, dp, dy = q_dot[3], q_dot[4], q_dot[5]
    o0, o1, o2 = dr - sp * dy, cr * dp + sr * cp * dy, -sr * dp + cr * cp * dy
    h0, h1, h2 = jx * o0, jy * o1, jz * o2
    g0, g1, g2 = o1 * h2 - o2 * h1, o2 * h0 - o0 * h2, o0 * h1 - o1 * h0
    # rows of W': (0, 0, a02), (0, a11, a12), (0, a21, a22)
    a02 = -cp * dp
    a11, a12 = -sr * dr, cr * cp * dr - sr * sp * dp
    a21, a22 = -cr * dr, -sr * cp * dr - cr * sp * dp
    wd_etad = (a02 * dy, a11 * dp + a12 * dy, a21 * dp + a22 * dy)
    p_eta = wt_mul(cr, sr, cp, sp, h0, h1, h2)
    wtg = wt_mul(cr, sr, cp, sp, g0, g1, g2)
    # h_eta = M' eta' - C eta' = W'^T J omega - W^T (omega x J omega)
    h_eta = (-wtg[0], a11 * h1 + a21 * h2 - wtg[1], a02 * h0 + a12 * h1 + a22 * h2 - wtg[2])
    return ModelTerms(cr, sr, cp, sp, (o0, o1, o2), (h0, h1, h2), (g0, g1, g2), wd_etad,
                      (mass_kg * q_dot[0], mass_kg * q_dot[1], mass_kg * q_dot[2], p_eta[0], p_eta[1], p_eta[2]),
                      (0.0, 0.0, weight_n, h_eta[0], h_eta[1], h_eta[2]))


@njit
def translational_terms(params: np.ndarray, q: tuple, q_dot: tuple) -> ModelTerms:
    """`model_terms` for a controller that runs the translational channels only (attitude output): the rotational
    entries are zero, only cos/sin of roll and pitch are real."""
    z3 = (0.0, 0.0, 0.0)
    mass_kg = float(params[MODEL_MASS_KG])
    return ModelTerms(math.cos(q[3]), math.sin(q[3]), math.cos(q[4]), math.sin(q[4]), z3, z3, z3, z3,
                      (mass_kg * q_dot[0], mass_kg * q_dot[1], mass_kg * q_dot[2], 0.0, 0.0, 0.0),
                      (0.0, 0.0, float(params[MODEL_WEIGHT_N]), 0.0, 0.0, 0.0))


@njit
def rotational_effort(params: np.ndarray, t: ModelTerms, acc: Vec3) -> Vec3:
    """J (W eta_acc + W' eta') + omega x J omega: the body torque (N m, FRD) that gives the Euler accelerations
    `acc` (rad/s^2) at the state of `t`."""
    cr, sr, cp, sp = t.cr, t.sr, t.cp, t.sp
    w0 = acc[0] - sp * acc[2] + t.wd_etad[0]
    w1 = cr * acc[1] + sr * cp * acc[2] + t.wd_etad[1]
    w2 = -sr * acc[1] + cr * cp * acc[2] + t.wd_etad[2]
    jx, jy, jz = float(params[MODEL_JX_KG_M2]), float(params[MODEL_JY_KG_M2]), float(params[MODEL_JZ_KG_M2])
    return jx * w0 + t.gyro[0], jy * w1 + t.gyro[1], jz * w2 + t.gyro[2]


@njit
def lumped_disturbance(params: np.ndarray, q: tuple, q_dot: tuple, q_ddot: tuple, u: tuple) -> tuple:
    """d = M q'' + C q' + G - u (6 floats; N and N m, generalized): everything the nominal model does not
    explain."""
    t = model_terms(params, q, q_dot)
    tau = rotational_effort(params, t, (q_ddot[3], q_ddot[4], q_ddot[5]))
    rot = wt_mul(t.cr, t.sr, t.cp, t.sp, tau[0], tau[1], tau[2])
    m, weight_n = float(params[MODEL_MASS_KG]), float(params[MODEL_WEIGHT_N])
    return (m * q_ddot[0] - u[0], m * q_ddot[1] - u[1], m * q_ddot[2] - weight_n - u[2],
            rot[0] - u[3], rot[1] - u[4], rot[2] - u[5])


def float6(v) -> tuple:
    """A 6-vector (sequence or array) as a tuple of Python floats, the form the compiled functions take."""
    return tuple(v.tolist()) if isinstance(v, np.ndarray) else tuple(float(x) for x in v)


class UnifiedModel:
    """The generalized 6-DOF model with nominal mass (kg) and principal inertia (kg m^2, FRD)."""

    def __init__(self, mass_kg: float, inertia_kg_m2: Sequence[float]) -> None:
        self.mass_kg = float(mass_kg)
        self.j = tuple(float(v) for v in inertia_kg_m2)
        self.inertia = np.diag(self.j)
        self.weight_n = self.mass_kg * GRAVITY_M_S2
        self.gravity_vector = np.array([0.0, 0.0, -self.weight_n, 0.0, 0.0, 0.0])
        self.params = np.empty(MODEL_N_PARAMS)
        self.params[MODEL_MASS_KG] = self.mass_kg
        self.params[[MODEL_JX_KG_M2, MODEL_JY_KG_M2, MODEL_JZ_KG_M2]] = self.j
        self.params[MODEL_WEIGHT_N] = self.weight_n

    # --- the scalar forms (compiled) -------------------------------------------------------------------------

    def terms(self, q: Sequence[float], q_dot: Sequence[float]) -> ModelTerms:
        """`model_terms` at (q, q')."""
        return model_terms(self.params, float6(q), float6(q_dot))

    def translational_terms(self, q: Sequence[float], q_dot: Sequence[float]) -> ModelTerms:
        """`translational_terms` at (q, q')."""
        return translational_terms(self.params, float6(q), float6(q_dot))

    wt_mul = staticmethod(wt_mul)
    wt_solve = staticmethod(wt_solve)

    def rotational_effort(self, t: ModelTerms, acc: Sequence[float]) -> Vec3:
        """J (W eta_acc + W' eta') + omega x J omega: the body torque that gives Euler accelerations `acc`."""
        return rotational_effort(self.params, t, (float(acc[0]), float(acc[1]), float(acc[2])))

    # --- analysis forms (numpy) ------------------------------------------------------------------------------

    def rotational_terms(self, eta: np.ndarray, eta_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                              np.ndarray]:
        """(M_eta, C_eta eta', M_eta' eta', W) of the rotational block."""
        w, wd = euler_rate_matrix_and_derivative(eta[0], eta[1], eta_dot[0], eta_dot[1])
        j = self.inertia
        jw = j @ w
        omega = w @ eta_dot
        h = jw @ eta_dot
        gyro = np.cross(omega, h)
        return (w.T @ jw, w.T @ (j @ (wd @ eta_dot) + gyro), (wd.T @ jw + w.T @ (j @ wd)) @ eta_dot, w)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        m = np.zeros((6, 6))
        m[0, 0] = m[1, 1] = m[2, 2] = self.mass_kg
        w, _ = euler_rate_matrix_and_derivative(q[3], q[4], 0.0, 0.0)
        m[3:, 3:] = w.T @ self.inertia @ w
        return m

    def coriolis_matrix(self, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
        """C(q, q') with C q' = the Coriolis/centrifugal vector (only the rotational block is non-zero)."""
        w, wd = euler_rate_matrix_and_derivative(q[3], q[4], q_dot[3], q_dot[4])
        omega = w @ q_dot[3:]
        skew = np.array([[0.0, -omega[2], omega[1]], [omega[2], 0.0, -omega[0]], [-omega[1], omega[0], 0.0]])
        c = np.zeros((6, 6))
        c[3:, 3:] = w.T @ (self.inertia @ wd + skew @ self.inertia @ w)
        return c

    def gravity(self, q: np.ndarray | None = None) -> np.ndarray:
        return self.gravity_vector.copy()

    def momentum(self, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
        """Generalized momentum p = M(q) q'."""
        return np.array(self.terms(q, q_dot).momentum)

    def generalized_input(self, thrust_n: float, rotation_frd_to_ned: np.ndarray, torque_frd_n_m: np.ndarray,
                          roll: float, pitch: float) -> np.ndarray:
        """u = [R (0, 0, -T), W(eta)^T tau]: the generalized input of a thrust and body torques."""
        w, _ = euler_rate_matrix_and_derivative(roll, pitch, 0.0, 0.0)
        return np.concatenate((-thrust_n * rotation_frd_to_ned[:, 2], w.T @ np.asarray(torque_frd_n_m)))

    def lumped_disturbance(self, q: Sequence[float], q_dot: Sequence[float], q_ddot: Sequence[float],
                           u: Sequence[float]) -> np.ndarray:
        """d = M q'' + C q' + G - u: everything the nominal model does not explain."""
        return np.array(lumped_disturbance(self.params, float6(q), float6(q_dot), float6(q_ddot), float6(u)))
