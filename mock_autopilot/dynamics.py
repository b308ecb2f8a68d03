"""6-DOF quadrotor rigid body: quaternion attitude, motor lag, linear drag, ground contact.

World NED, body FRD, SI units. Quaternion [w, x, y, z] rotates FRD vectors into NED (as `offboard.frames`).
Rotor layout as PX4 quad-X (COMMON.md): motor 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW;
thrust along -z_body; tau_x = -sum(y_i T_i), tau_y = sum(x_i T_i), tau_z = km (T1 + T2 - T3 - T4).

External force (NED) and torque (FRD) are explicit inputs of `step`, as is the wind (it acts through the drag).
The hot path is scalar Python floats: on 3-vectors that is several times faster than numpy calls.

Integration per step dt (1 ms typical):
- motor thrust: exact first-order lag towards cmd * Tmax (separate up/down time constants), clipped [0, Tmax];
- translation: v += a dt, p += (v_old + a dt / 2) dt (exact for constant acceleration);
- rotation: w += w' dt (Euler's equations), q <- q * exp(w_mid dt / 2) with w_mid the mid-step rate, renormalized.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from offboard.frames import GRAVITY_M_S2, euler_to_quat
from offboard.settings import VehicleSettings


@dataclass(slots=True)
class RigidBodyState:
    """A snapshot of the vehicle (arrays are copies the caller may keep)."""
    t_s: float
    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    quaternion: np.ndarray               # [w, x, y, z], FRD -> NED
    rates_frd_rad_s: np.ndarray
    acceleration_ned_m_s2: np.ndarray    # true kinematic acceleration over the last step (gravity included)
    angular_acceleration_frd_rad_s2: np.ndarray
    motor_thrust_n: np.ndarray           # 4 rotors, PX4 order
    on_ground: bool


def _lag_factor(dt_s: float, tau_s: float) -> float:
    """Fraction of the way a first-order lag moves to its target in dt (exact discretization)."""
    return 1.0 if tau_s <= 0.0 else 1.0 - math.exp(-dt_s / tau_s)


class QuadrotorDynamics:
    """Quadrotor rigid body driven by 4 normalized motor commands."""

    def __init__(self, vehicle: VehicleSettings, position_ned_m: Sequence[float] = (0.0, 0.0, 0.0),
                 yaw_rad: float = 0.0, ground_z_ned_m: float = 0.0) -> None:
        self.vehicle = vehicle
        self.ground_z_ned_m = float(ground_z_ned_m)
        self._m = float(vehicle.mass_kg)
        self._jx, self._jy, self._jz = (float(v) for v in vehicle.inertia_kg_m2)
        self._rx = float(vehicle.rotor_x_m)
        self._ry = float(vehicle.rotor_y_m)
        self._km = float(vehicle.yaw_moment_per_thrust_m)
        self._tmax = float(vehicle.max_thrust_per_rotor_n)
        self._dx, self._dy, self._dz = (float(v) for v in vehicle.drag_n_s_m)
        self._ax, self._ay, self._az = (float(v) for v in vehicle.angular_drag_n_m_s)
        self._lag_dt = -1.0
        self._lag_up = self._lag_down = 1.0
        self.reset(position_ned_m, yaw_rad)

    # --- state ---------------------------------------------------------------------------------------------------

    def reset(self, position_ned_m: Sequence[float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0,
              quaternion: Sequence[float] | None = None, velocity_ned_m_s: Sequence[float] = (0.0, 0.0, 0.0),
              rates_frd_rad_s: Sequence[float] = (0.0, 0.0, 0.0), motor_thrust_n: Sequence[float] | None = None,
              t_s: float = 0.0) -> None:
        """Place the vehicle: at rest, level with heading yaw_rad, unless quaternion etc. are given."""
        self.t_s = float(t_s)
        self._px, self._py, self._pz = (float(v) for v in position_ned_m)
        self._vx, self._vy, self._vz = (float(v) for v in velocity_ned_m_s)
        q = euler_to_quat(0.0, 0.0, float(yaw_rad)) if quaternion is None else np.asarray(quaternion, float)
        n = math.sqrt(float(q @ q))
        self._qw, self._qx, self._qy, self._qz = (float(v) / n for v in q)
        self._wx, self._wy, self._wz = (float(v) for v in rates_frd_rad_s)
        thrusts = (0.0, 0.0, 0.0, 0.0) if motor_thrust_n is None else motor_thrust_n
        self._t1, self._t2, self._t3, self._t4 = (min(max(float(v), 0.0), self._tmax) for v in thrusts)
        self._acc = (0.0, 0.0, 0.0)
        self._dw = (0.0, 0.0, 0.0)
        self.applied_thrust_n = self._t1 + self._t2 + self._t3 + self._t4
        self._applied_torque = (0.0, 0.0, 0.0)
        self._drag_ned = (0.0, 0.0, 0.0)
        self._damping_frd = (0.0, 0.0, 0.0)
        self.on_ground = self._pz >= self.ground_z_ned_m
        if self.on_ground:
            self._pz = self.ground_z_ned_m
            self._vx = self._vy = self._vz = 0.0

    @property
    def state(self) -> RigidBodyState:
        return RigidBodyState(
            t_s=self.t_s,
            position_ned_m=np.array((self._px, self._py, self._pz)),
            velocity_ned_m_s=np.array((self._vx, self._vy, self._vz)),
            quaternion=np.array((self._qw, self._qx, self._qy, self._qz)),
            rates_frd_rad_s=np.array((self._wx, self._wy, self._wz)),
            acceleration_ned_m_s2=np.array(self._acc),
            angular_acceleration_frd_rad_s2=np.array(self._dw),
            motor_thrust_n=np.array((self._t1, self._t2, self._t3, self._t4)),
            on_ground=self.on_ground,
        )

    @property
    def applied_torque_frd_n_m(self) -> np.ndarray:
        """Rotor-produced torque (N m, FRD) of the last step, after motor lag and limits."""
        return np.array(self._applied_torque)

    @property
    def drag_force_ned_n(self) -> np.ndarray:
        """Aerodynamic drag force (N, NED) of the last step, from the air-relative velocity."""
        return np.array(self._drag_ned)

    @property
    def damping_torque_frd_n_m(self) -> np.ndarray:
        """Rotational damping torque (N m, FRD) of the last step."""
        return np.array(self._damping_frd)

    # cheap scalar views for the inner loops (no allocation beyond a tuple)
    @property
    def quaternion_tuple(self) -> tuple[float, float, float, float]:
        return (self._qw, self._qx, self._qy, self._qz)

    @property
    def rates_tuple(self) -> tuple[float, float, float]:
        return (self._wx, self._wy, self._wz)

    @property
    def position_tuple(self) -> tuple[float, float, float]:
        return (self._px, self._py, self._pz)

    @property
    def velocity_tuple(self) -> tuple[float, float, float]:
        return (self._vx, self._vy, self._vz)

    # --- integration ---------------------------------------------------------------------------------------------

    def step(self, dt_s: float, motor_cmd: Sequence[float],
             force_ext_ned_n: Sequence[float] = (0.0, 0.0, 0.0),
             torque_ext_frd_n_m: Sequence[float] = (0.0, 0.0, 0.0),
             wind_ned_m_s: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Advance dt_s seconds with motor commands in [0, 1] (PX4 order), external force (N, NED),
        external torque (N m, FRD) and wind velocity (m/s, NED)."""
        dt = float(dt_s)
        if dt <= 0.0:
            return
        if dt != self._lag_dt:
            v = self.vehicle
            self._lag_dt = dt
            self._lag_up = _lag_factor(dt, v.motor_time_constant_up_s)
            self._lag_down = _lag_factor(dt, v.motor_time_constant_down_s)
        tmax = self._tmax
        up, down = self._lag_up, self._lag_down

        # motors: first-order lag to cmd * Tmax
        c1, c2, c3, c4 = motor_cmd
        c1, c2, c3, c4 = float(c1), float(c2), float(c3), float(c4)
        t1, t2, t3, t4 = self._t1, self._t2, self._t3, self._t4
        g1 = (c1 if c1 < 1.0 else 1.0) * tmax if c1 > 0.0 else 0.0   # NaN -> 0
        g2 = (c2 if c2 < 1.0 else 1.0) * tmax if c2 > 0.0 else 0.0
        g3 = (c3 if c3 < 1.0 else 1.0) * tmax if c3 > 0.0 else 0.0
        g4 = (c4 if c4 < 1.0 else 1.0) * tmax if c4 > 0.0 else 0.0
        t1 += (g1 - t1) * (up if g1 > t1 else down)
        t2 += (g2 - t2) * (up if g2 > t2 else down)
        t3 += (g3 - t3) * (up if g3 > t3 else down)
        t4 += (g4 - t4) * (up if g4 > t4 else down)
        self._t1, self._t2, self._t3, self._t4 = t1, t2, t3, t4

        thrust = t1 + t2 + t3 + t4
        rx, ry, km = self._rx, self._ry, self._km
        tau_x = ry * (-t1 + t2 + t3 - t4)
        tau_y = rx * (t1 - t2 + t3 - t4)
        tau_z = km * (t1 + t2 - t3 - t4)
        self.applied_thrust_n = thrust
        self._applied_torque = (tau_x, tau_y, tau_z)

        # rotation matrix FRD -> NED
        qw, qx, qy, qz = self._qw, self._qx, self._qy, self._qz
        r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
        r01 = 2.0 * (qx * qy - qw * qz)
        r02 = 2.0 * (qx * qz + qw * qy)
        r10 = 2.0 * (qx * qy + qw * qz)
        r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
        r12 = 2.0 * (qy * qz - qw * qx)
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)

        # body forces: thrust along -z plus linear drag of the air-relative velocity
        vx, vy, vz = self._vx, self._vy, self._vz
        wnx, wny, wnz = wind_ned_m_s
        ax_ = vx - float(wnx)
        ay_ = vy - float(wny)
        az_ = vz - float(wnz)
        fbx = -self._dx * (r00 * ax_ + r10 * ay_ + r20 * az_)
        fby = -self._dy * (r01 * ax_ + r11 * ay_ + r21 * az_)
        fbz = -self._dz * (r02 * ax_ + r12 * ay_ + r22 * az_)
        dnx = r00 * fbx + r01 * fby + r02 * fbz
        dny = r10 * fbx + r11 * fby + r12 * fbz
        dnz = r20 * fbx + r21 * fby + r22 * fbz
        self._drag_ned = (dnx, dny, dnz)
        fbz -= thrust
        fex, fey, fez = force_ext_ned_n
        m = self._m
        fnx = r00 * fbx + r01 * fby + r02 * fbz + float(fex)
        fny = r10 * fbx + r11 * fby + r12 * fbz + float(fey)
        fnz = r20 * fbx + r21 * fby + r22 * fbz + float(fez) + m * GRAVITY_M_S2
        acc_x, acc_y, acc_z = fnx / m, fny / m, fnz / m

        # Euler's equations: J w' = tau - w x J w
        wx, wy, wz = self._wx, self._wy, self._wz
        jx, jy, jz = self._jx, self._jy, self._jz
        tex, tey, tez = torque_ext_frd_n_m
        kx, ky, kz = -self._ax * wx, -self._ay * wy, -self._az * wz
        self._damping_frd = (kx, ky, kz)
        mx = tau_x + float(tex) + kx - (jz - jy) * wy * wz
        my = tau_y + float(tey) + ky - (jx - jz) * wz * wx
        mz = tau_z + float(tez) + kz - (jy - jx) * wx * wy
        dwx, dwy, dwz = mx / jx, my / jy, mz / jz

        ground = self.ground_z_ned_m
        if self.on_ground and acc_z >= 0.0:
            # resting: the ground carries the weight; no motion until thrust exceeds it
            self._acc = (-vx / dt, -vy / dt, -vz / dt)
            self._vx = self._vy = self._vz = 0.0
            self._dw = (-wx / dt, -wy / dt, -wz / dt)
            self._wx = self._wy = self._wz = 0.0
            self._pz = ground
            self.t_s += dt
            return

        # translation
        nvx = vx + acc_x * dt
        nvy = vy + acc_y * dt
        nvz = vz + acc_z * dt
        px = self._px + (vx + 0.5 * acc_x * dt) * dt
        py = self._py + (vy + 0.5 * acc_y * dt) * dt
        pz = self._pz + (vz + 0.5 * acc_z * dt) * dt

        # rotation: rate update, then exact exponential map with the mid-step rate
        nwx = wx + dwx * dt
        nwy = wy + dwy * dt
        nwz = wz + dwz * dt
        hx = 0.25 * (wx + nwx) * dt   # half of the rotation vector
        hy = 0.25 * (wy + nwy) * dt
        hz = 0.25 * (wz + nwz) * dt
        half = math.sqrt(hx * hx + hy * hy + hz * hz)
        if half > 1e-9:
            s = math.sin(half) / half
            ew = math.cos(half)
        else:
            s = 1.0 - half * half / 6.0
            ew = 1.0 - 0.5 * half * half
        ex, ey, ez = hx * s, hy * s, hz * s
        nqw = qw * ew - qx * ex - qy * ey - qz * ez
        nqx = qw * ex + qx * ew + qy * ez - qz * ey
        nqy = qw * ey - qx * ez + qy * ew + qz * ex
        nqz = qw * ez + qx * ey - qy * ex + qz * ew
        n = 1.0 / math.sqrt(nqw * nqw + nqx * nqx + nqy * nqy + nqz * nqz)
        self._qw, self._qx, self._qy, self._qz = nqw * n, nqx * n, nqy * n, nqz * n

        if pz >= ground and nvz >= 0.0:
            # touch down (or stay down): inelastic contact, no tunnelling
            self.on_ground = True
            self._acc = (-vx / dt, -vy / dt, -vz / dt)
            self._vx = self._vy = self._vz = 0.0
            self._dw = (-wx / dt, -wy / dt, -wz / dt)
            self._wx = self._wy = self._wz = 0.0
            self._px, self._py, self._pz = px, py, ground
        else:
            self.on_ground = False
            self._acc = (acc_x, acc_y, acc_z)
            self._vx, self._vy, self._vz = nvx, nvy, nvz
            self._dw = (dwx, dwy, dwz)
            self._wx, self._wy, self._wz = nwx, nwy, nwz
            self._px, self._py, self._pz = px, py, pz
        self.t_s += dt
