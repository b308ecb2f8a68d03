"""Allocation: generalized input -> what a multicopter can be told to do.

- translational u_p (N, NED, gravity compensation included) + reference yaw -> collective thrust (N) and a desired
  attitude (PX4's thrust-vector-to-attitude), with a tilt limit and thrust limits (vertical has priority);
- rotational u_eta (generalized, N m) -> body torques tau_frd = W^-T u_eta, then a quad-X rotor check so the
  thrust/torque pair is one the rotors can make (roll/pitch kept first, yaw reduced first, like PX4's mixer);
- normalized thrust as PX4 reads it: thrust_n / (m g) * hover_thrust (MPC_THR_HOVER).

It reports what was applied; the observer is fed that, not what the law asked for.

The scalar functions (`thrust_and_attitude_rows`, `rotor_mix`, `thrust_and_torque`, `normalized_thrust`) are
compiled with numba (`offboard.jit.njit`) and take the limits and geometry as a float array (`Allocator.params`,
slots ALLOC_*); `Allocator` holds them and calls the same functions.
"""
from __future__ import annotations

import math

import numpy as np

from ..frames import GRAVITY_M_S2, quat_conjugate, quat_multiply, rotation_to_quat
from ..jit import njit

# slots of Allocator.params
ALLOC_MASS_KG = 0               # nominal mass (normalized thrust, fallback thrust)
ALLOC_THRUST_MIN_N = 1          # collective thrust limits (N)
ALLOC_THRUST_MAX_N = 2
ALLOC_TAN_TILT_MAX = 3          # tan of the tilt limit
ALLOC_ROTOR_MAX_N = 4           # thrust limit of one rotor (N)
ALLOC_ROTOR_X_M = 5             # rotor arm along x / y (m)
ALLOC_ROTOR_Y_M = 6
ALLOC_YAW_MOMENT_M = 7          # yaw moment per rotor thrust (m); <= 0: no yaw authority
ALLOC_HOVER_THRUST = 8          # PX4 normalized thrust at m g
ALLOC_N_PARAMS = 9


@njit
def thrust_and_attitude_rows(params: np.ndarray, fn: float, fe: float, fd: float, yaw_rad: float
                             ) -> tuple[float, tuple, bool]:
    """(thrust_n, R_sp (FRD -> NED) as 9 floats row-major, limited) for the thrust force (fn, fe, fd) (N, NED).
    PX4's thrust-to-attitude with the vertical component first: thrust limits act on it, the tilt and the rest
    of the thrust cut horizontal."""
    thrust_min_n, thrust_max_n = float(params[ALLOC_THRUST_MIN_N]), float(params[ALLOC_THRUST_MAX_N])
    f_up = -fd
    limited = False
    if not math.isfinite(fn + fe + f_up):
        fn, fe, f_up, limited = 0.0, 0.0, float(params[ALLOC_MASS_KG]) * GRAVITY_M_S2, True
    if f_up < thrust_min_n:
        f_up, limited = thrust_min_n, True
    elif f_up > thrust_max_n:
        f_up, limited = thrust_max_n, True
    f_h = math.hypot(fn, fe)
    f_h_max = min(f_up * float(params[ALLOC_TAN_TILT_MAX]), math.sqrt(max(thrust_max_n ** 2 - f_up ** 2, 0.0)))
    if f_h > f_h_max:
        scale = f_h_max / f_h
        fn, fe, f_h, limited = fn * scale, fe * scale, f_h_max, True
    thrust_n = math.sqrt(f_up * f_up + f_h * f_h)
    # body z (FRD, down through the vehicle) points against the thrust force; x from the yaw (PX4)
    z0, z1, z2 = -fn / thrust_n, -fe / thrust_n, f_up / thrust_n
    c0, c1 = -math.sin(yaw_rad), math.cos(yaw_rad)            # y_C = (-sin yaw, cos yaw, 0)
    x0, x1, x2 = c1 * z2, -c0 * z2, c0 * z1 - c1 * z0         # x_b = y_C x z_b
    n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    x0, x1, x2 = x0 / n, x1 / n, x2 / n
    y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0  # y_b = z_b x x_b
    return thrust_n, (x0, y0, z0, x1, y1, z1, x2, y2, z2), limited


@njit
def normalized_thrust(params: np.ndarray, thrust_n: float) -> float:
    """PX4 normalized collective thrust in [0, 1] with hover_thrust at m g."""
    mass_kg, hover_thrust = float(params[ALLOC_MASS_KG]), float(params[ALLOC_HOVER_THRUST])
    return min(max(thrust_n / (mass_kg * GRAVITY_M_S2) * hover_thrust, 0.0), 1.0)


@njit
def rotor_mix(params: np.ndarray, thrust_n: float, tx: float, ty: float, tz: float
              ) -> tuple[float, float, float, float]:
    """Quad-X inverse mix: rotor thrusts (N) of motors 1..4 for a collective thrust (N) and body torques (N m, FRD).
    Motor 1 (+x,+y) CCW, 2 (-x,-y) CCW, 3 (+x,-y) CW, 4 (-x,+y) CW."""
    km = float(params[ALLOC_YAW_MOMENT_M])
    a, b = tx / (4.0 * float(params[ALLOC_ROTOR_Y_M])), ty / (4.0 * float(params[ALLOC_ROTOR_X_M]))
    c = tz / (4.0 * km) if km > 0 else 0.0
    t = thrust_n / 4.0
    return t - a + b + c, t + a - b + c, t + a + b - c, t - a - b - c


@njit
def _yaw_room(k: float, base_n: float, per_n: float, lo_n: float, hi_n: float) -> float:
    """The yaw scale k, reduced so that one rotor at base_n + k per_n stays within [lo_n, hi_n]."""
    if per_n > 0:
        k = min(k, (hi_n - base_n) / per_n)
    elif per_n < 0:
        k = min(k, (lo_n - base_n) / per_n)
    return k


@njit
def thrust_and_torque(params: np.ndarray, thrust_n: float, tx: float, ty: float, tz: float
                      ) -> tuple[float, tuple[float, float, float], bool]:
    """The thrust/torque pair the rotors can make: roll/pitch kept first (collective thrust shifted, or
    roll/pitch scaled if even that cannot fit), yaw gets what is left. Returns (thrust_n, torque (N m, FRD),
    limited)."""
    lo, hi = 0.0, float(params[ALLOC_ROTOR_MAX_N])
    km = float(params[ALLOC_YAW_MOMENT_M])
    r1, r2, r3, r4 = rotor_mix(params, thrust_n, tx, ty, tz)
    if min(r1, r2, r3, r4) >= lo and max(r1, r2, r3, r4) <= hi:
        return thrust_n, (tx, ty, tz), False
    t = thrust_n / 4.0
    # 1) roll/pitch only: fit them around the mean rotor thrust
    p1, p2, p3, p4 = rotor_mix(params, 0.0, tx, ty, 0.0)
    span = max(abs(p1), abs(p2), abs(p3), abs(p4))
    room = min(t - lo, hi - t)
    if span > room:
        if span > 0.5 * (hi - lo):  # cannot fit even at mid thrust: scale roll/pitch and centre the thrust
            k = 0.5 * (hi - lo) / span
            tx, ty = tx * k, ty * k
            t = 0.5 * (hi + lo)
        else:  # shift the collective thrust so roll/pitch fit
            t = min(max(t, lo + span), hi - span)
    # 2) yaw gets what is left
    if km > 0 and tz != 0.0:
        b1, b2, b3, b4 = rotor_mix(params, 4.0 * t, tx, ty, 0.0)
        per = tz / (4.0 * km)
        k = 1.0
        k = _yaw_room(k, b1, per, lo, hi)       # motors 1, 2 (CCW): + yaw
        k = _yaw_room(k, b2, per, lo, hi)
        k = _yaw_room(k, b3, -per, lo, hi)      # motors 3, 4 (CW): - yaw
        k = _yaw_room(k, b4, -per, lo, hi)
        tz *= max(k, 0.0)
    elif km <= 0:
        tz = 0.0
    return 4.0 * t, (tx, ty, tz), True


def attitude_to_rates(q: np.ndarray, q_sp: np.ndarray, gain_per_s: np.ndarray) -> np.ndarray:
    """Body-rate setpoint (FRD, rad/s) that turns attitude q towards q_sp: omega = K * 2 sign(w) vec(q^-1 q_sp)
    (PX4's attitude P law without yaw weighting); the 'rates' output."""
    qe = quat_multiply(quat_conjugate(q), q_sp)
    sign = 1.0 if qe[0] >= 0.0 else -1.0
    return 2.0 * sign * np.asarray(gain_per_s) * qe[1:]


class Allocator:
    """Limits and geometry of the nominal vehicle (quad-X, motor order in docs/layout.md)."""

    def __init__(self, mass_kg: float, max_thrust_per_rotor_n: float, rotor_x_m: float, rotor_y_m: float,
                 yaw_moment_per_thrust_m: float, tilt_max_rad: float, hover_thrust: float,
                 thrust_min_fraction: float = 0.05, thrust_max_fraction: float = 0.95) -> None:
        self.mass_kg = mass_kg
        self.rotor_max_n = max_thrust_per_rotor_n
        self.max_total_n = 4.0 * max_thrust_per_rotor_n
        self.thrust_min_n = thrust_min_fraction * self.max_total_n
        self.thrust_max_n = thrust_max_fraction * self.max_total_n
        self.tan_tilt_max = math.tan(tilt_max_rad)
        self.hover_thrust = hover_thrust
        self.rx, self.ry, self.km = rotor_x_m, rotor_y_m, yaw_moment_per_thrust_m
        self.params = np.empty(ALLOC_N_PARAMS)
        for slot, value in ((ALLOC_MASS_KG, mass_kg), (ALLOC_THRUST_MIN_N, self.thrust_min_n),
                            (ALLOC_THRUST_MAX_N, self.thrust_max_n), (ALLOC_TAN_TILT_MAX, self.tan_tilt_max),
                            (ALLOC_ROTOR_MAX_N, max_thrust_per_rotor_n), (ALLOC_ROTOR_X_M, rotor_x_m),
                            (ALLOC_ROTOR_Y_M, rotor_y_m), (ALLOC_YAW_MOMENT_M, yaw_moment_per_thrust_m),
                            (ALLOC_HOVER_THRUST, hover_thrust)):
            self.params[slot] = value

    # --- translational ----------------------------------------------------------------------------------------

    def thrust_and_attitude(self, force_ned_n, yaw_rad: float) -> tuple[float, np.ndarray, bool]:
        """Thrust (N) and desired rotation R_sp (3x3, FRD -> NED) for the thrust force u_p; True if limited."""
        thrust_n, rows, limited = self.thrust_and_attitude_rows(force_ned_n[0], force_ned_n[1], force_ned_n[2],
                                                                 yaw_rad)
        return thrust_n, np.array(rows).reshape(3, 3), limited

    def thrust_and_attitude_rows(self, fn: float, fe: float, fd: float, yaw_rad: float
                                 ) -> tuple[float, tuple, bool]:
        """Scalar form: (thrust_n, R_sp as 9 floats row-major, limited); see `thrust_and_attitude_rows`."""
        return thrust_and_attitude_rows(self.params, float(fn), float(fe), float(fd), float(yaw_rad))

    def normalized_thrust(self, thrust_n: float) -> float:
        """PX4 normalized collective thrust in [0, 1] with hover_thrust at m g."""
        return normalized_thrust(self.params, float(thrust_n))

    def thrust_from_normalized(self, thrust_normalized: float) -> float:
        return thrust_normalized / self.hover_thrust * self.mass_kg * GRAVITY_M_S2

    # --- rotational -------------------------------------------------------------------------------------------

    def rotor_thrusts(self, thrust_n: float, torque_frd_n_m) -> np.ndarray:
        """Quad-X inverse mix: rotor thrusts (N) of motors 1..4 for a collective thrust and body torques."""
        return np.array(rotor_mix(self.params, float(thrust_n), float(torque_frd_n_m[0]),
                                  float(torque_frd_n_m[1]), float(torque_frd_n_m[2])))

    def thrust_and_torque(self, thrust_n: float, torque_frd_n_m) -> tuple[float, tuple, bool]:
        """The thrust/torque pair the rotors can make (see `thrust_and_torque`): (thrust_n, torque, limited)."""
        return thrust_and_torque(self.params, float(thrust_n), float(torque_frd_n_m[0]), float(torque_frd_n_m[1]),
                                 float(torque_frd_n_m[2]))

    @staticmethod
    def attitude_quaternion(r_sp: np.ndarray) -> np.ndarray:
        return rotation_to_quat(r_sp)
