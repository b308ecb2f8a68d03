"""Plain data passed between the pure parts: vehicle state, reference, controller output. NED world, FRD body."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np


@dataclass
class VehicleState:
    """One state sample. `t_s` is the autopilot's (or simulator's) time, never the local wall clock."""
    t_s: float
    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    quaternion: np.ndarray                      # [w, x, y, z], FRD -> NED
    rates_frd_rad_s: np.ndarray
    acceleration_ned_m_s2: Optional[np.ndarray] = None  # only the paper's acceleration-form observer needs it


@dataclass
class Reference:
    """Desired position/yaw with analytic first and second derivatives (NED, rad)."""
    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    acceleration_ned_m_s2: np.ndarray
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    yaw_acceleration_rad_s2: float = 0.0


@dataclass
class ControlOutput:
    """What one controller tick decided.

    `u` is the generalized input the law asked for, `u_applied` what the allocation could deliver (the observer
    is fed that one); both in the order x, y, z (N, NED) and roll, pitch, yaw (N m, Euler-generalized)."""
    t_s: float
    output: str                                 # 'torque' | 'attitude'
    u: np.ndarray
    u_applied: np.ndarray
    d_hat: np.ndarray
    s: np.ndarray
    error: np.ndarray                           # q - q_d (6), angles wrapped
    q_d: np.ndarray                             # generalized reference actually tracked (6)
    thrust_n: float
    thrust_normalized: float                    # PX4 convention: hover_thrust at m g
    attitude_sp: np.ndarray                     # quaternion [w, x, y, z] FRD -> NED
    torque_frd_n_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    saturated: bool = False
