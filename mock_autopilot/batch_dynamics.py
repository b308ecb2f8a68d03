"""N quadrotor rigid bodies and their mixers as one numpy state (the batch twin of `dynamics` + `control.Mixer`).

Same physics, same discretization, same formulas as `QuadrotorDynamics.step` and `Mixer.mix`, written on arrays
so that N vehicles advance with one set of numpy calls; where the scalar code branches per vehicle, masks select.
Layout is component-major: a 3-vector per vehicle is an array of shape (3, N) (row i = component i of every
vehicle, contiguous), a quaternion (4, N), per-vehicle scalars (N,). World NED, body FRD, SI units.

Per-vehicle parameters: mass (kg) and principal inertia (kg m^2). Geometry, rotor limits, motor lag and drag are
shared (one `VehicleSettings`).
"""
from __future__ import annotations

import math

import numpy as np

from offboard.frames import GRAVITY_M_S2
from offboard.settings import VehicleSettings

from .dynamics import _lag_factor

_MIN_YAW_MARGIN = 0.15   # as control._MIN_YAW_MARGIN (PX4: some yaw response at full thrust)
# normalized quad-X mixing rows (control._ROLL, _PITCH, _YAW, _THRUST), PX4 motor order, as (4, 1) columns
_ROLL = np.array([-0.5, 0.5, 0.5, -0.5])[:, None]
_PITCH = np.array([0.5, -0.5, 0.5, -0.5])[:, None]
_YAW = np.array([0.5, 0.5, -0.5, -0.5])[:, None]
_THRUST = np.array([1.0, 1.0, 1.0, 1.0])[:, None]


class BatchDynamics:
    """N rigid bodies driven by 4 normalized motor commands each (shape (4, N))."""

    def __init__(self, vehicle: VehicleSettings, mass_kg: np.ndarray, inertia_kg_m2: np.ndarray,
                 ground_z_ned_m: float = 0.0) -> None:
        self.vehicle = vehicle
        self.mass_kg = np.ascontiguousarray(mass_kg, dtype=float)
        self.n = n = self.mass_kg.shape[0]
        j = np.asarray(inertia_kg_m2, dtype=float)
        if j.shape != (n, 3):
            raise ValueError(f"inertia_kg_m2: shape {j.shape}, expected ({n}, 3)")
        self.inertia = np.ascontiguousarray(j.T)        # (3, N)
        self.ground_z_ned_m = float(ground_z_ned_m)
        self._tmax = float(vehicle.max_thrust_per_rotor_n)
        self._drag = np.array(vehicle.drag_n_s_m, dtype=float)[:, None]
        self._neg_drag = -self._drag
        self._neg_ang_drag = -np.array(vehicle.angular_drag_n_m_s, dtype=float)[:, None]
        self._weight = self.mass_kg * GRAVITY_M_S2
        self._lag_dt = -1.0
        self._up = self._down = 1.0
        self.t_s = 0.0
        self.position = np.zeros((3, n))
        self.velocity = np.zeros((3, n))
        self.quaternion = np.zeros((4, n))
        self.quaternion[0] = 1.0
        self.rates = np.zeros((3, n))
        self.motor_thrust = np.zeros((4, n))
        self.acceleration = np.zeros((3, n))
        self.angular_acceleration = np.zeros((3, n))
        self.on_ground = np.zeros(n, dtype=bool)

    def reset(self, position_ned_m, yaw_rad: float, motor_thrust_n: np.ndarray) -> None:
        """At rest, level with heading yaw_rad, at position_ned_m (3,), rotors at motor_thrust_n ((N,) each)."""
        self.t_s = 0.0
        self.position[:] = np.asarray(position_ned_m, dtype=float)[:, None]
        self.velocity[:] = 0.0
        half = 0.5 * float(yaw_rad)
        # euler_to_quat(0, 0, yaw) and the normalization QuadrotorDynamics.reset applies
        q = np.array([math.cos(half), 0.0, 0.0, math.sin(half)])
        q = q / math.sqrt(float(q @ q))
        self.quaternion[:] = q[:, None]
        self.rates[:] = 0.0
        self.motor_thrust[:] = np.clip(np.asarray(motor_thrust_n, dtype=float), 0.0, self._tmax)
        self.acceleration[:] = 0.0
        self.angular_acceleration[:] = 0.0
        self.on_ground[:] = self.position[2] >= self.ground_z_ned_m
        if self.on_ground.any():
            g = self.on_ground
            self.position[2, g] = self.ground_z_ned_m
            self.velocity[:, g] = 0.0

    def rotation(self) -> tuple[np.ndarray, ...]:
        """The 9 entries r00..r22 (each (N,)) of R (FRD -> NED) from the quaternions."""
        qw, qx, qy, qz = self.quaternion
        return (1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy),
                2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
                2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))

    def step(self, dt_s: float, motor_cmd: np.ndarray, force_ext_ned_n, torque_ext_frd_n_m, wind_ned_m_s) -> None:
        """Advance dt_s with motor commands (4, N) in [0, 1], external force (N, NED) and torque (N m, FRD) and
        wind (m/s, NED); each of the last three (3,) shared or (3, N) per vehicle."""
        dt = float(dt_s)
        if dt <= 0.0:
            return
        if dt != self._lag_dt:
            v = self.vehicle
            self._lag_dt = dt
            self._up = _lag_factor(dt, v.motor_time_constant_up_s)
            self._down = _lag_factor(dt, v.motor_time_constant_down_s)

        # motors: first-order lag to cmd * Tmax (NaN -> 0)
        th = self.motor_thrust
        goal = np.minimum(motor_cmd, 1.0)
        goal *= self._tmax
        goal[~(motor_cmd > 0.0)] = 0.0
        factor = np.where(goal > th, self._up, self._down)
        goal -= th
        goal *= factor
        th += goal
        t1, t2, t3, t4 = th
        thrust = t1 + t2 + t3 + t4
        v = self.vehicle
        tau_x = v.rotor_y_m * (-t1 + t2 + t3 - t4)
        tau_y = v.rotor_x_m * (t1 - t2 + t3 - t4)
        tau_z = v.yaw_moment_per_thrust_m * (t1 + t2 - t3 - t4)

        r00, r01, r02, r10, r11, r12, r20, r21, r22 = self.rotation()

        # body forces: thrust along -z plus linear drag of the air-relative velocity
        vel = self.velocity
        air = vel - np.asarray(wind_ned_m_s, dtype=float).reshape(3, -1)
        ax_, ay_, az_ = air
        fb = np.empty((3, self.n))
        fb[0] = r00 * ax_ + r10 * ay_ + r20 * az_
        fb[1] = r01 * ax_ + r11 * ay_ + r21 * az_
        fb[2] = r02 * ax_ + r12 * ay_ + r22 * az_
        fb *= self._neg_drag
        fbx, fby, fbz = fb
        fbz -= thrust
        fe = np.asarray(force_ext_ned_n, dtype=float).reshape(3, -1)
        m = self.mass_kg
        acc = np.empty((3, self.n))
        acc[0] = r00 * fbx + r01 * fby + r02 * fbz + fe[0]
        acc[1] = r10 * fbx + r11 * fby + r12 * fbz + fe[1]
        acc[2] = r20 * fbx + r21 * fby + r22 * fbz + fe[2] + self._weight
        acc /= m

        # Euler's equations: J w' = tau - w x J w
        w = self.rates
        wx, wy, wz = w
        jx, jy, jz = self.inertia
        te = np.asarray(torque_ext_frd_n_m, dtype=float).reshape(3, -1)
        k = self._neg_ang_drag * w
        dw = np.empty((3, self.n))
        dw[0] = tau_x + te[0] + k[0] - (jz - jy) * wy * wz
        dw[1] = tau_y + te[1] + k[1] - (jx - jz) * wz * wx
        dw[2] = tau_z + te[2] + k[2] - (jy - jx) * wx * wy
        dw /= self.inertia

        ground = self.ground_z_ned_m
        resting = self.on_ground & (acc[2] >= 0.0)

        # translation (exact for constant acceleration)
        new_p = vel + 0.5 * acc * dt
        new_p *= dt
        new_p += self.position
        new_v = acc * dt
        new_v += vel

        # rotation: rate update, then exact exponential map with the mid-step rate
        new_w = dw * dt
        new_w += w
        h = w + new_w
        h *= 0.25
        h *= dt
        hx, hy, hz = h
        half = np.sqrt(hx * hx + hy * hy + hz * hz)
        small = half <= 1e-9
        if small.any():
            safe = np.where(small, 1.0, half)
            s = np.where(small, 1.0 - half * half / 6.0, np.sin(safe) / safe)
            ew = np.where(small, 1.0 - 0.5 * half * half, np.cos(half))
        else:
            s = np.sin(half) / half
            ew = np.cos(half)
        h *= s
        ex, ey, ez = h
        qw, qx, qy, qz = self.quaternion
        nq = np.empty((4, self.n))
        nq[0] = qw * ew - qx * ex - qy * ey - qz * ez
        nq[1] = qw * ex + qx * ew + qy * ez - qz * ey
        nq[2] = qw * ey - qx * ez + qy * ew + qz * ex
        nq[3] = qw * ez + qx * ey - qy * ex + qz * ew
        nw_, nx_, ny_, nz_ = nq
        nq *= 1.0 / np.sqrt(nw_ * nw_ + nx_ * nx_ + ny_ * ny_ + nz_ * nz_)

        touch = (new_p[2] >= ground) & (new_v[2] >= 0.0)
        if resting.any() or touch.any():
            self._contact(dt, resting, touch, acc, dw, new_p, new_v, new_w, nq)
        else:
            self.on_ground[:] = False
        self.acceleration = acc
        self.angular_acceleration = dw
        self.position = new_p
        self.velocity = new_v
        self.rates = new_w
        self.quaternion = nq
        self.t_s += dt

    def _contact(self, dt: float, resting: np.ndarray, touch: np.ndarray, acc, dw, new_p, new_v, new_w, nq) -> None:
        """Ground contact as the scalar code: resting vehicles stay put (attitude kept), touching ones stop."""
        stop = resting | touch
        acc[:, stop] = -self.velocity[:, stop] / dt
        dw[:, stop] = -self.rates[:, stop] / dt
        new_v[:, stop] = 0.0
        new_w[:, stop] = 0.0
        new_p[2, stop] = self.ground_z_ned_m
        new_p[:2, resting] = self.position[:2, resting]
        nq[:, resting] = self.quaternion[:, resting]
        self.on_ground[:] = stop


class BatchMixer:
    """`control.Mixer` for N vehicles: collective thrust (N,) + body torque (3, N) -> motor commands (4, N),
    PX4 sequential desaturation (airmode off). Geometry shared."""

    def __init__(self, vehicle: VehicleSettings) -> None:
        self.vehicle = vehicle
        self._tmax = float(vehicle.max_thrust_per_rotor_n)
        self._scale = np.array(vehicle.max_torque_frd_n_m, dtype=float)[:, None]
        self._rx = float(vehicle.rotor_x_m)
        self._ry = float(vehicle.rotor_y_m)
        self._km = float(vehicle.yaw_moment_per_thrust_m)
        self.saturation_positive: np.ndarray | None = None   # (3, N) bool after mix(..., flags=True)
        self.saturation_negative: np.ndarray | None = None

    def mix(self, thrust_n: np.ndarray, torque_frd_n_m: np.ndarray, flags: bool = False) -> np.ndarray:
        """Motor commands (4, N) in [0, 1]; with flags, also sets saturation_positive/negative (3, N)."""
        sx, sy, sz = (float(v) for v in self._scale[:, 0])
        t = thrust_n / (4.0 * self._tmax)
        tx, ty, tz = torque_frd_n_m
        r = tx / sx
        p = ty / sy
        y = tz / sz if sz > 0.0 else np.zeros_like(tz)
        hr, hp, hy = 0.5 * r, 0.5 * p, 0.5 * y
        u = np.empty((4, t.shape[0]))
        a = t - hr
        b = t + hr
        u[0] = a + hp + hy
        u[1] = b - hp + hy
        u[2] = b + hp - hy
        u[3] = a - hp - hy
        ok = (u.min(axis=0) >= 0.0) & (u.max(axis=0) <= 1.0)   # NaN -> not ok (as the scalar chain)
        if sz <= 0.0:
            ok &= tz == 0.0
        if flags:
            self.saturation_positive = np.zeros((3, t.shape[0]), dtype=bool)
            self.saturation_negative = np.zeros((3, t.shape[0]), dtype=bool)
        if ok.all():
            return u
        bad = np.flatnonzero(~ok)
        cmd, tau = self._desaturated(t[bad], r[bad], p[bad], y[bad])
        u[:, bad] = cmd
        if flags:
            req = torque_frd_n_m[:, bad]
            eps = 1e-6 * self._scale
            self.saturation_positive[:, bad] = req - tau > eps
            self.saturation_negative[:, bad] = req - tau < -eps
        return u

    def _desaturated(self, t, r, p, y) -> tuple[np.ndarray, np.ndarray]:
        """The saturated branch of Mixer.mix on a subset: (commands (4, k), allocated torque (3, k))."""
        u = t + r * _ROLL + p * _PITCH
        _desaturate(u, _THRUST, reduce_only=True)
        _desaturate(u, _ROLL)
        _desaturate(u, _PITCH)
        u += y * _YAW
        _desaturate(u, _YAW, hi=1.0 + _MIN_YAW_MARGIN)
        _desaturate(u, _THRUST, reduce_only=True)
        cmd = np.where(u > 0.0, np.minimum(u, 1.0), 0.0)
        cmd[u > 1.0] = 1.0
        t1, t2, t3, t4 = cmd * self._tmax
        tau = np.array([self._ry * (-t1 + t2 + t3 - t4), self._rx * (t1 - t2 + t3 - t4),
                        self._km * (t1 + t2 - t3 - t4)])
        return cmd, tau


def _desaturation_gain(u: np.ndarray, d: np.ndarray, hi: float) -> np.ndarray:
    """control._desaturation_gain per column of u (4, k); every |d_i| >= 0.2 here."""
    k = np.where(u < 0.0, -u / d, np.where(u > hi, (hi - u) / d, 0.0))
    return np.minimum(k.min(axis=0), 0.0) + np.maximum(k.max(axis=0), 0.0)


def _desaturate(u: np.ndarray, d: np.ndarray, hi: float = 1.0, reduce_only: bool = False) -> None:
    """control._desaturate on every column of u (4, k) in place."""
    g = _desaturation_gain(u, d, hi)
    go = np.ones_like(g, dtype=bool) if not reduce_only else ~(g > 0.0)
    u += np.where(go, g, 0.0) * d
    g2 = 0.5 * _desaturation_gain(u, d, hi)
    if reduce_only:
        go &= ~(g2 > 0.0)
    u += np.where(go, g2, 0.0) * d
