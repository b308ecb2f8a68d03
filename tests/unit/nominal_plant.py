"""Shared by the observer tests: the x500-like nominal model and its exact fully actuated plant
M(q) q'' + C(q, q') q' + G = u + d, integrated by explicit Euler substeps."""
from __future__ import annotations

import numpy as np

from offboard.control.model import UnifiedModel

MODEL = UnifiedModel(2.064, [0.0217, 0.0217, 0.040])
D_TRUE = np.array([1.2, -0.8, 2.0, 0.02, -0.03, 0.05])        # the lumped disturbance, generalized channels


def euler_substep(q: np.ndarray, q_dot: np.ndarray, u: np.ndarray, d: np.ndarray,
                  h_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(q, q') after h_s of the nominal plant with input u and disturbance d held (semi-implicit Euler)."""
    m = MODEL.mass_matrix(q)
    c = MODEL.coriolis_matrix(q, q_dot)
    q_ddot = np.linalg.solve(m, u + d - c @ q_dot - MODEL.gravity_vector)
    q_dot = q_dot + q_ddot * h_s
    return q + q_dot * h_s, q_dot
