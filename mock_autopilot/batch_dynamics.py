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

from .control import MIN_YAW_MARGIN, PITCH_MIX, ROLL_MIX, THRUST_MIX, YAW_MIX
from .dynamics import _lag_factor

_MIN_YAW_MARGIN = MIN_YAW_MARGIN   # PX4: some yaw response at full thrust
# normalized quad-X mixing rows of control.Mixer, PX4 motor order, as (4, 1) columns
_ROLL = np.array(ROLL_MIX)[:, None]
_PITCH = np.array(PITCH_MIX)[:, None]
_YAW = np.array(YAW_MIX)[:, None]
_THRUST = np.array(THRUST_MIX)[:, None]

# R entries (row-major) as C + K (q_a q_b + S q_c q_d), indices into the 16 products q_i q_j (w, x, y, z = 0..3):
# r00 = 1 - 2 (yy + zz), r01 = 2 (xy - wz), r02 = 2 (xz + wy), r10 = 2 (xy + wz), r11 = 1 - 2 (xx + zz), ...
_R_A = np.array([10, 6, 7, 6, 5, 11, 7, 11, 5])
_R_B = np.array([15, 3, 2, 3, 15, 1, 2, 1, 10])
_R_SIGN = np.array([1.0, -1.0, 1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0])[:, None]
_R_K = np.array([-2.0, 2.0, 2.0, 2.0, -2.0, 2.0, 2.0, 2.0, -2.0])[:, None]
_R_C = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])[:, None]
# rotor thrust -> torque signs: tau_x = ry (-t1 + t2 + t3 - t4), tau_y = rx (t1 - t2 + t3 - t4),
# tau_z = km (t1 + t2 - t3 - t4)
_TAU_SIGN = np.array([[-1.0, 1.0, 1.0, -1.0], [1.0, -1.0, 1.0, -1.0], [1.0, 1.0, -1.0, -1.0]])[:, :, None]
_NEXT = np.array([1, 2, 0])
_PREV = np.array([2, 0, 1])
# Hamilton product q * e row by row in QuadrotorDynamics.step's term order: row i = sum_k sign[i, k] q_k e_(idx[i, k])
_Q_SIGN = np.array([[1.0, -1.0, -1.0, -1.0], [1.0, 1.0, 1.0, -1.0], [1.0, -1.0, 1.0, 1.0],
                    [1.0, 1.0, -1.0, 1.0]])[:, :, None]
_Q_EV = np.array([0, 1, 2, 3, 1, 0, 3, 2, 2, 3, 0, 1, 3, 2, 1, 0])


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
        j = self.inertia
        self._dj = np.array([j[2] - j[1], j[0] - j[2], j[1] - j[0]])
        self._geom = np.array([vehicle.rotor_y_m, vehicle.rotor_x_m, vehicle.yaw_moment_per_thrust_m],
                              dtype=float)[:, None]
        # scratch
        self._qq = np.empty((4, 4, n))
        self._r = np.empty((9, n))
        self._fac = np.empty((4, n))
        self._rising = np.empty((4, n), dtype=bool)
        self._tmp4 = np.empty((4, n))
        self._tau_terms = np.empty((3, 4, n))
        self._ev = np.empty((4, n))
        self._q_terms = np.empty((4, 4, n))
        self._cmd = None
        self._goal = None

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

    def rotation(self) -> np.ndarray:
        """R (FRD -> NED) of every vehicle, (3, 3, N), from the quaternions (as frames.quat_to_rotation)."""
        q = self.quaternion
        np.multiply(q[:, None, :], q[None, :, :], out=self._qq)       # q_i q_j, (4, 4, N)
        qq = self._qq.reshape(16, self.n)
        r = self._r
        np.take(qq, _R_B, axis=0, out=r)
        r *= _R_SIGN
        r += np.take(qq, _R_A, axis=0)
        r *= _R_K
        r += _R_C
        return r.reshape(3, 3, self.n)

    def step(self, dt_s: float, motor_cmd: np.ndarray, force_ext_ned_n, torque_ext_frd_n_m, wind_ned_m_s) -> None:
        """Advance dt_s with motor commands (4, N) in [0, 1], external force (N, NED) and torque (N m, FRD) and
        wind (m/s, NED); each of the last three (3, 1) shared or (3, N) per vehicle."""
        dt = float(dt_s)
        if dt <= 0.0:
            return
        if dt != self._lag_dt:
            v = self.vehicle
            self._lag_dt = dt
            self._up = _lag_factor(dt, v.motor_time_constant_up_s)
            self._down = _lag_factor(dt, v.motor_time_constant_down_s)
        n = self.n

        # motors: first-order lag to cmd * Tmax (NaN -> 0); the goal is cached while the same command array comes
        if motor_cmd is not self._cmd:
            goal = np.minimum(motor_cmd, 1.0)
            goal *= self._tmax
            goal[~(motor_cmd > 0.0)] = 0.0
            self._cmd, self._goal = motor_cmd, goal
        goal = self._goal
        th = self.motor_thrust
        rising = np.greater(goal, th, out=self._rising)
        fac = np.multiply(rising, self._up, out=self._fac)       # up where rising, else down (exact)
        fac += np.multiply(~rising, self._down, out=self._tmp4)
        step = np.subtract(goal, th, out=self._tmp4)
        step *= fac
        th += step
        thrust = th.sum(axis=0)                                   # t1 + t2 + t3 + t4
        tau = np.multiply(_TAU_SIGN, th[None, :, :], out=self._tau_terms).sum(axis=1)
        tau *= self._geom                                         # ry (-t1 + t2 + t3 - t4), ...

        r = self.rotation()
        # body forces: thrust along -z plus linear drag of the air-relative velocity
        vel = self.velocity
        air = vel - wind_ned_m_s
        fb = np.einsum("jin,jn->in", r, air)                      # R^T (v - wind)
        fb *= self._neg_drag
        fb[2] -= thrust
        acc = np.einsum("ijn,jn->in", r, fb)                      # R f_body
        acc += force_ext_ned_n
        acc[2] += self._weight
        acc /= self.mass_kg

        # Euler's equations: J w' = tau - w x J w
        w = self.rates
        dw = np.add(tau, torque_ext_frd_n_m, out=tau)
        dw += self._neg_ang_drag * w
        gyro = np.take(w, _NEXT, axis=0)
        gyro *= self._dj                                          # (jz - jy) wy wz, (jx - jz) wz wx, (jy - jx) wx wy
        gyro *= np.take(w, _PREV, axis=0)
        dw -= gyro
        dw /= self.inertia

        # translation (exact for constant acceleration)
        new_p = acc * 0.5
        new_p *= dt
        new_p += vel
        new_p *= dt
        new_p += self.position
        new_v = acc * dt
        new_v += vel

        # rotation: rate update, then exact exponential map with the mid-step rate
        new_w = dw * dt
        new_w += w
        ev = self._ev
        h = ev[1:]
        np.add(w, new_w, out=h)
        h *= 0.25
        h *= dt
        half = np.sqrt(np.einsum("in,in->n", h, h))
        small = half <= 1e-9
        if small.any():
            safe = np.where(small, 1.0, half)
            sfac = np.where(small, 1.0 - half * half / 6.0, np.sin(safe) / safe)
            np.copyto(ev[0], np.where(small, 1.0 - 0.5 * half * half, np.cos(half)))
        else:
            sfac = np.sin(half)
            sfac /= half
            np.cos(half, out=ev[0])
        h *= sfac
        # Hamilton product q * [ew, e], each row summed in the scalar code's order
        terms = np.multiply(_Q_SIGN, self.quaternion[None, :, :], out=self._q_terms)
        terms *= np.take(ev, _Q_EV, axis=0).reshape(4, 4, n)
        nq = terms.sum(axis=1)
        nq *= 1.0 / np.sqrt(np.einsum("in,in->n", nq, nq))

        resting = self.on_ground & (acc[2] >= 0.0) if self.on_ground.any() else None
        touch = (new_p[2] >= self.ground_z_ned_m) & (new_v[2] >= 0.0)
        if resting is not None or touch.any():
            if resting is None:
                resting = np.zeros(n, dtype=bool)
            self._contact(dt, resting, touch & ~resting, acc, dw, new_p, new_v, new_w, nq)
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
