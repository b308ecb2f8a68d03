"""Allocation: generalized input -> what a multicopter can be told to do.

- translational u_p (N, NED, gravity compensation included) + reference yaw -> collective thrust (N) and a desired
  attitude (PX4's thrust-vector-to-attitude), with a tilt limit and thrust limits (vertical has priority);
- rotational u_eta (generalized, N m) -> body torques tau_frd = W^-T u_eta, then a quad-X rotor check so the
  thrust/torque pair is one the rotors can make (roll/pitch kept first, yaw reduced first, like PX4's mixer);
- normalized thrust as PX4 reads it: thrust_n / (m g) * hover_thrust (MPC_THR_HOVER).

It reports what was applied; the observer is fed that, not what the law asked for.
"""
from __future__ import annotations

import math

import numpy as np

from ..frames import GRAVITY_M_S2, rotation_to_quat


class Allocator:
    """Limits and geometry of the nominal vehicle (quad-X, see README for the motor order)."""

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

    # --- translational ----------------------------------------------------------------------------------------

    def thrust_and_attitude(self, force_ned_n: np.ndarray, yaw_rad: float
                            ) -> tuple[float, np.ndarray, bool]:
        """Thrust (N) and desired rotation R_sp (FRD -> NED) for the thrust force u_p; True if a limit acted."""
        fn, fe, fd = float(force_ned_n[0]), float(force_ned_n[1]), float(force_ned_n[2])
        f_up = -fd
        limited = False
        if not (math.isfinite(fn) and math.isfinite(fe) and math.isfinite(f_up)):
            fn, fe, f_up, limited = 0.0, 0.0, self.mass_kg * GRAVITY_M_S2, True
        if f_up < self.thrust_min_n:
            f_up, limited = self.thrust_min_n, True
        elif f_up > self.thrust_max_n:
            f_up, limited = self.thrust_max_n, True
        f_h = math.hypot(fn, fe)
        f_h_max = min(f_up * self.tan_tilt_max, math.sqrt(max(self.thrust_max_n ** 2 - f_up ** 2, 0.0)))
        if f_h > f_h_max:
            scale = f_h_max / f_h
            fn, fe, f_h, limited = fn * scale, fe * scale, f_h_max, True
        thrust_n = math.sqrt(f_up * f_up + f_h * f_h)
        # body z (FRD, down through the vehicle) points against the thrust force
        zb = np.array([-fn, -fe, f_up]) / thrust_n
        yc = np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])
        xb = np.array([yc[1] * zb[2] - yc[2] * zb[1], yc[2] * zb[0] - yc[0] * zb[2], yc[0] * zb[1] - yc[1] * zb[0]])
        xb /= math.sqrt(float(xb @ xb))
        yb = np.array([zb[1] * xb[2] - zb[2] * xb[1], zb[2] * xb[0] - zb[0] * xb[2], zb[0] * xb[1] - zb[1] * xb[0]])
        r_sp = np.column_stack((xb, yb, zb))
        return thrust_n, r_sp, limited

    def normalized_thrust(self, thrust_n: float) -> float:
        """PX4 normalized collective thrust in [0, 1] with hover_thrust at m g."""
        return min(max(thrust_n / (self.mass_kg * GRAVITY_M_S2) * self.hover_thrust, 0.0), 1.0)

    def thrust_from_normalized(self, thrust_normalized: float) -> float:
        return thrust_normalized / self.hover_thrust * self.mass_kg * GRAVITY_M_S2

    # --- rotational -------------------------------------------------------------------------------------------

    def rotor_thrusts(self, thrust_n: float, torque_frd_n_m: np.ndarray) -> np.ndarray:
        """Quad-X inverse mix: rotor thrusts (N) of motors 1..4 for a collective thrust and body torques."""
        tx, ty, tz = float(torque_frd_n_m[0]), float(torque_frd_n_m[1]), float(torque_frd_n_m[2])
        a, b, c = tx / (4.0 * self.ry), ty / (4.0 * self.rx), (tz / (4.0 * self.km) if self.km > 0 else 0.0)
        t = thrust_n / 4.0
        # motor 1 (+x,+y) CCW, 2 (-x,-y) CCW, 3 (+x,-y) CW, 4 (-x,+y) CW
        return np.array([t - a + b + c, t + a - b + c, t + a + b - c, t - a - b - c])

    def thrust_and_torque(self, thrust_n: float, torque_frd_n_m: np.ndarray) -> tuple[float, np.ndarray, bool]:
        """The thrust/torque pair the rotors can make: yaw reduced first, then roll/pitch scaled; thrust kept
        where possible, else shifted. Returns (thrust_n, torque_frd_n_m, limited)."""
        tau = np.array(torque_frd_n_m, dtype=float)
        lo, hi = 0.0, self.rotor_max_n
        rotors = self.rotor_thrusts(thrust_n, tau)
        if rotors.min() >= lo and rotors.max() <= hi:
            return thrust_n, tau, False
        t = thrust_n / 4.0
        # 1) roll/pitch only: scale them to fit around the mean rotor thrust
        rp = self.rotor_thrusts(0.0, np.array([tau[0], tau[1], 0.0]))
        room = min(t - lo, hi - t)
        span = float(np.abs(rp).max())
        if span > room:
            if span > 0.5 * (hi - lo):  # cannot fit even at mid thrust: scale roll/pitch and centre the thrust
                tau[:2] *= 0.5 * (hi - lo) / span
                t = 0.5 * (hi + lo)
            else:  # shift the collective thrust so roll/pitch fit
                t = min(max(t, lo + span), hi - span)
            rp = self.rotor_thrusts(0.0, np.array([tau[0], tau[1], 0.0]))
        # 2) yaw gets what is left
        yaw_unit = np.array([1.0, 1.0, -1.0, -1.0]) / (4.0 * self.km) if self.km > 0 else np.zeros(4)
        base = t + rp
        if self.km > 0 and tau[2] != 0.0:
            per = yaw_unit * tau[2]
            k = 1.0
            for bi, pi in zip(base, per):
                if pi > 0:
                    k = min(k, (hi - bi) / pi)
                elif pi < 0:
                    k = min(k, (lo - bi) / pi)
            tau[2] *= max(k, 0.0)
        return 4.0 * t, tau, True

    @staticmethod
    def attitude_quaternion(r_sp: np.ndarray) -> np.ndarray:
        return rotation_to_quat(r_sp)
