"""Nominal unified model of the paper's section 2.2 in NED: M(q) q'' + C(q, q') q' + G(q) = u + d.

q = [x, y, z, roll, pitch, yaw] with the position in NED (m) and Z-Y-X Euler angles (rad).
- translational block: M = m I, C = 0, G = [0, 0, -m g] (gravity is +z in NED), u_p = R(eta) [0, 0, -T];
- rotational block from the Euler kinematics omega_frd = W(eta) eta':  M = W^T J W,
  C eta' = W^T (J W' eta' + (W eta') x J W eta'), u_eta = W^T tau_frd.
"""
from __future__ import annotations

import math

import numpy as np

from ..frames import GRAVITY_M_S2


def euler_rate_matrix_and_derivative(roll: float, pitch: float, droll: float, dpitch: float
                                     ) -> tuple[np.ndarray, np.ndarray]:
    """W(eta) (omega_frd = W eta') and its time derivative W'."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    w = np.array([[1.0, 0.0, -sp], [0.0, cr, sr * cp], [0.0, -sr, cr * cp]])
    wd = np.array([
        [0.0, 0.0, -cp * dpitch],
        [0.0, -sr * droll, cr * cp * droll - sr * sp * dpitch],
        [0.0, -cr * droll, -sr * cp * droll - cr * sp * dpitch],
    ])
    return w, wd


class UnifiedModel:
    """The generalized 6-DOF model with nominal mass (kg) and principal inertia (kg m^2, FRD)."""

    def __init__(self, mass_kg: float, inertia_kg_m2) -> None:
        self.mass_kg = float(mass_kg)
        self.inertia = np.diag(np.asarray(inertia_kg_m2, dtype=float))
        self.gravity_vector = np.array([0.0, 0.0, -self.mass_kg * GRAVITY_M_S2, 0.0, 0.0, 0.0])

    def rotational_terms(self, eta: np.ndarray, eta_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                              np.ndarray]:
        """(M_eta, C_eta eta', M_eta' eta', W) of the rotational block."""
        w, wd = euler_rate_matrix_and_derivative(eta[0], eta[1], eta_dot[0], eta_dot[1])
        j = self.inertia
        jw = j @ w
        m_eta = w.T @ jw
        omega = w @ eta_dot
        h = jw @ eta_dot
        gyro = np.array([omega[1] * h[2] - omega[2] * h[1], omega[2] * h[0] - omega[0] * h[2],
                         omega[0] * h[1] - omega[1] * h[0]])
        c_qd = w.T @ (j @ (wd @ eta_dot) + gyro)
        m_dot_qd = (wd.T @ jw + w.T @ (j @ wd)) @ eta_dot
        return m_eta, c_qd, m_dot_qd, w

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
        m_eta, _, _, _ = self.rotational_terms(q[3:], q_dot[3:])
        return np.concatenate((self.mass_kg * q_dot[:3], m_eta @ q_dot[3:]))

    def generalized_input(self, thrust_n: float, rotation_frd_to_ned: np.ndarray, torque_frd_n_m: np.ndarray,
                          roll: float, pitch: float) -> np.ndarray:
        """u = [R (0, 0, -T), W(eta)^T tau]: the generalized input of a thrust and body torques."""
        w, _ = euler_rate_matrix_and_derivative(roll, pitch, 0.0, 0.0)
        return np.concatenate((-thrust_n * rotation_frd_to_ned[:, 2], w.T @ np.asarray(torque_frd_n_m)))

    def lumped_disturbance(self, q: np.ndarray, q_dot: np.ndarray, q_ddot: np.ndarray, u: np.ndarray
                           ) -> np.ndarray:
        """d = M q'' + C q' + G - u: everything the nominal model does not explain."""
        m_eta, c_qd, _, _ = self.rotational_terms(q[3:], q_dot[3:])
        lhs = np.concatenate((self.mass_kg * q_ddot[:3], m_eta @ q_ddot[3:] + c_qd))
        return lhs + self.gravity_vector - u
