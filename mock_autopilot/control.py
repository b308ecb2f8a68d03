"""PX4-like inner loops of the mock autopilot: attitude P, rate PID, mixer, cascaded position controller.

Each class is pure (no clock, no I/O): the caller passes dt. World NED, body FRD, SI units; quaternions
[w, x, y, z] FRD -> NED. Normalized collective thrust t in [0, 1] means t * 4 * Tmax newtons (PX4 convention;
MPC_THR_HOVER = vehicle.hover_thrust). Scalar math is written on Python floats (the arrays are tiny).

References (PX4-Autopilot): mc_att_control/AttitudeControl (Brescianini et al. 2013, reduced attitude first),
mc_rate_control/RateControl, control_allocator/ControlAllocationSequentialDesaturation (airmode off),
mc_pos_control/PositionControl and ControlMath (thrust vector -> attitude, tilt limit).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from offboard.frames import GRAVITY_M_S2
from offboard.settings import InnerLoopSettings, PositionLoopSettings, VehicleSettings

Quat = tuple[float, float, float, float]
Vec3f = tuple[float, float, float]


# --- small quaternion helpers on tuples ---------------------------------------------------------------------------

def _qmul(a: Sequence[float], b: Sequence[float]) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def _qinv(q: Sequence[float]) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def _qnormalize(q: Sequence[float]) -> Quat:
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def _qzaxis(q: Sequence[float]) -> Vec3f:
    """Body z axis expressed in the world frame (third column of R)."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def _quat_between(src: Vec3f, dst: Vec3f) -> Quat:
    """Shortest rotation taking unit vector src onto unit vector dst (PX4 matrix::Quaternion(src, dst))."""
    sx, sy, sz = src
    dx, dy, dz = dst
    cx, cy, cz = sy * dz - sz * dy, sz * dx - sx * dz, sx * dy - sy * dx
    dot = sx * dx + sy * dy + sz * dz
    if cx * cx + cy * cy + cz * cz < 1e-10 and dot < 0.0:
        ax, ay, az = abs(sx), abs(sy), abs(sz)   # 180 deg: rotate about an axis orthogonal to src
        if ax < ay:
            e = (1.0, 0.0, 0.0) if ax < az else (0.0, 0.0, 1.0)
        else:
            e = (0.0, 1.0, 0.0) if ay < az else (0.0, 0.0, 1.0)
        cx, cy, cz = sy * e[2] - sz * e[1], sz * e[0] - sx * e[2], sx * e[1] - sy * e[0]
        return _qnormalize((0.0, cx, cy, cz))
    return _qnormalize((dot + 1.0, cx, cy, cz))


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


# --- attitude ------------------------------------------------------------------------------------------------------

class AttitudeController:
    """PX4 quaternion attitude control: tilt (reduced attitude) first, yaw weighted by MC_YAW_WEIGHT
    -> body-rate setpoint (rad/s, FRD), clipped at max_rate_deg_s."""

    def __init__(self, settings: InnerLoopSettings) -> None:
        self.settings = settings
        kx, ky, kz = (float(v) for v in settings.attitude_p)
        self._yaw_w = _clip(float(settings.yaw_weight), 0.0, 1.0)
        if self._yaw_w > 1e-4:
            kz /= self._yaw_w   # compensate the yaw-weight rescaling of the error (as PX4)
        self._k = (kx, ky, kz)
        self._lim = tuple(math.radians(float(v)) for v in settings.max_rate_deg_s)

    def update(self, q: Sequence[float], q_sp: Sequence[float], yaw_rate_ff_rad_s: float = 0.0,
               body_rates_ff_frd: Sequence[float] | None = None) -> Vec3f:
        """Rate setpoint (rad/s, FRD) from attitude q and setpoint q_sp (both FRD -> NED). yaw_rate_ff_rad_s is
        a world-z (heading) rate fed forward; body_rates_ff_frd is added as is (both before the limits)."""
        q = (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
        qd = _qnormalize((float(q_sp[0]), float(q_sp[1]), float(q_sp[2]), float(q_sp[3])))
        e_z = _qzaxis(q)
        e_z_d = _qzaxis(qd)
        qd_red = _quat_between(e_z, e_z_d)
        if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
            qd_red = qd   # thrust axes opposite: full attitude control gives no yaw input anyway
        else:
            qd_red = _qmul(qd_red, q)
        # qd = qd_red * qd_dyaw: scale the remaining yaw rotation by the yaw weight
        dyaw = _qmul(_qinv(qd_red), qd)
        if dyaw[0] < 0.0:
            dyaw = (-dyaw[0], -dyaw[1], -dyaw[2], -dyaw[3])
        dw = _clip(dyaw[0], -1.0, 1.0)
        dz = _clip(dyaw[3], -1.0, 1.0)
        yw = self._yaw_w
        qd = _qmul(qd_red, (math.cos(yw * math.acos(dw)), 0.0, 0.0, math.sin(yw * math.asin(dz))))
        qe = _qmul(_qinv(q), qd)
        sgn = 2.0 if qe[0] >= 0.0 else -2.0
        kx, ky, kz = self._k
        rx, ry, rz = sgn * qe[1] * kx, sgn * qe[2] * ky, sgn * qe[3] * kz
        if yaw_rate_ff_rad_s:
            # world z axis in the body frame: third row of R
            w, x, y, z = q
            f = float(yaw_rate_ff_rad_s)
            rx += 2.0 * (x * z - w * y) * f
            ry += 2.0 * (y * z + w * x) * f
            rz += (1.0 - 2.0 * (x * x + y * y)) * f
        if body_rates_ff_frd is not None:
            rx += float(body_rates_ff_frd[0])
            ry += float(body_rates_ff_frd[1])
            rz += float(body_rates_ff_frd[2])
        lx, ly, lz = self._lim
        return (_clip(rx, -lx, lx), _clip(ry, -ly, ly), _clip(rz, -lz, lz))


# --- rates ---------------------------------------------------------------------------------------------------------

class RateController:
    """PX4-like body-rate PID -> angular acceleration, then torque = J alpha + w x J w (N m, FRD).

    The D term acts on the measured rate's derivative (low-passed, as PX4's D-term filter); the integrator has
    PX4's anti-windup: frozen in the direction of mixer saturation, attenuated at large errors, clamped."""

    def __init__(self, settings: InnerLoopSettings, inertia_kg_m2: Sequence[float],
                 d_term_lp_hz: float = 30.0) -> None:
        self.settings = settings
        self._p = tuple(float(v) for v in settings.rate_p)
        self._i = tuple(float(v) for v in settings.rate_i)
        self._d = tuple(float(v) for v in settings.rate_d)
        self._ilim = tuple(float(v) for v in settings.rate_integrator_limit)
        self._j = tuple(float(v) for v in inertia_kg_m2)
        self._lp_hz = float(d_term_lp_hz)
        self._lp_dt = -1.0
        self._lp_a = 1.0
        self._i_factor_scale = 1.0 / math.radians(400.0)
        self._sat_pos = (False, False, False)
        self._sat_neg = (False, False, False)
        self.reset()

    def reset(self) -> None:
        """Zero the integrator and the derivative memory."""
        self._int = [0.0, 0.0, 0.0]
        self._prev_rates: Vec3f | None = None
        self._rate_dot = [0.0, 0.0, 0.0]

    @property
    def integrator(self) -> np.ndarray:
        return np.array(self._int)

    def set_saturation(self, positive: Sequence[bool], negative: Sequence[bool]) -> None:
        """Axes on which the mixer could not give more (positive) or less (negative) torque."""
        self._sat_pos = tuple(bool(v) for v in positive)
        self._sat_neg = tuple(bool(v) for v in negative)

    def update(self, rates_frd_rad_s: Sequence[float], rates_sp_frd_rad_s: Sequence[float], dt_s: float,
               update_integral: bool = True) -> Vec3f:
        """Torque setpoint (N m, FRD) for the measured and desired body rates (rad/s)."""
        wx, wy, wz = float(rates_frd_rad_s[0]), float(rates_frd_rad_s[1]), float(rates_frd_rad_s[2])
        rd = self._rate_dot
        prev = self._prev_rates
        if prev is not None and dt_s > 0.0:
            if dt_s != self._lp_dt:
                self._lp_dt = dt_s
                self._lp_a = 1.0 - math.exp(-2.0 * math.pi * self._lp_hz * dt_s)
            a = self._lp_a
            rd[0] += a * ((wx - prev[0]) / dt_s - rd[0])
            rd[1] += a * ((wy - prev[1]) / dt_s - rd[1])
            rd[2] += a * ((wz - prev[2]) / dt_s - rd[2])
        self._prev_rates = (wx, wy, wz)
        ex = float(rates_sp_frd_rad_s[0]) - wx
        ey = float(rates_sp_frd_rad_s[1]) - wy
        ez = float(rates_sp_frd_rad_s[2]) - wz
        kp, kd, it = self._p, self._d, self._int
        ox = kp[0] * ex + it[0] - kd[0] * rd[0]
        oy = kp[1] * ey + it[1] - kd[1] * rd[1]
        oz = kp[2] * ez + it[2] - kd[2] * rd[2]
        if update_integral and dt_s > 0.0:
            ki, lim, sp, sn = self._i, self._ilim, self._sat_pos, self._sat_neg
            sc = self._i_factor_scale
            for i, e in ((0, ex), (1, ey), (2, ez)):
                if (sp[i] and e > 0.0) or (sn[i] and e < 0.0):
                    continue
                f = e * sc
                f = 1.0 - f * f
                if f > 0.0:
                    v = it[i] + f * ki[i] * e * dt_s
                    it[i] = -lim[i] if v < -lim[i] else (lim[i] if v > lim[i] else v)
        jx, jy, jz = self._j
        return (jx * ox + (jz - jy) * wy * wz,
                jy * oy + (jx - jz) * wz * wx,
                jz * oz + (jy - jx) * wx * wy)


# --- mixer ---------------------------------------------------------------------------------------------------------

# Normalized quad-X mixing: motor command u_i (0..1) per unit of normalized thrust (t * 4 Tmax newtons) and of
# normalized torque (tau / vehicle.max_torque_frd_n_m). PX4 order: 1 FR CCW, 2 RL CCW, 3 FL CW, 4 RR CW.
_ROLL = (-0.5, 0.5, 0.5, -0.5)
_PITCH = (0.5, -0.5, 0.5, -0.5)
_YAW = (0.5, 0.5, -0.5, -0.5)
_THRUST = (1.0, 1.0, 1.0, 1.0)
_MIN_YAW_MARGIN = 0.15   # PX4: allow some yaw response at full thrust


def _desaturation_gain(u: list[float], d: Sequence[float], lo: float, hi: float) -> float:
    k_min = 0.0
    k_max = 0.0
    for ui, di in zip(u, d):
        if abs(di) < 0.2:
            continue
        if ui < 0.0:
            k = (0.0 - ui) / di
            k_min = min(k_min, k)
            k_max = max(k_max, k)
        if ui > hi:
            k = (hi - ui) / di
            k_min = min(k_min, k)
            k_max = max(k_max, k)
    return k_min + k_max


def _desaturate(u: list[float], d: Sequence[float], hi: float = 1.0, reduce_only: bool = False) -> None:
    """Shift u along d to bring it into [0, hi] as far as possible (PX4 desaturateActuators); reduce_only
    forbids moving along +d (used for thrust: never raise thrust to unsaturate)."""
    g = _desaturation_gain(u, d, 0.0, hi)
    if reduce_only and g > 0.0:
        return
    for i in range(4):
        u[i] += g * d[i]
    g = 0.5 * _desaturation_gain(u, d, 0.0, hi)   # the gain is not monotonic: a second, half step
    if reduce_only and g > 0.0:
        return
    for i in range(4):
        u[i] += g * d[i]


class Mixer:
    """Collective thrust (N) + body torque (N m, FRD) -> 4 motor commands in [0, 1], PX4 sequential
    desaturation with airmode off: keep roll/pitch, reduce thrust (never raise it), then yaw."""

    def __init__(self, vehicle: VehicleSettings) -> None:
        self.vehicle = vehicle
        self._tmax = float(vehicle.max_thrust_per_rotor_n)
        self._tau_scale = tuple(float(v) for v in vehicle.max_torque_frd_n_m)
        self._rx = float(vehicle.rotor_x_m)
        self._ry = float(vehicle.rotor_y_m)
        self._km = float(vehicle.yaw_moment_per_thrust_m)
        self.saturation_positive = (False, False, False)
        self.saturation_negative = (False, False, False)

    def mix(self, thrust_n: float, torque_frd_n_m: Sequence[float]) -> tuple[tuple, float, Vec3f]:
        """Returns (motor commands (4) in [0, 1], allocated thrust N, allocated torque N m FRD)."""
        sx, sy, sz = self._tau_scale
        t = float(thrust_n) / (4.0 * self._tmax)
        tx, ty, tz = float(torque_frd_n_m[0]), float(torque_frd_n_m[1]), float(torque_frd_n_m[2])
        r = tx / sx
        p = ty / sy
        y = tz / sz if sz > 0.0 else 0.0
        hr, hp, hy = 0.5 * r, 0.5 * p, 0.5 * y
        u1 = t - hr + hp + hy
        u2 = t + hr - hp + hy
        u3 = t + hr + hp - hy
        u4 = t - hr - hp - hy
        if (0.0 <= u1 <= 1.0 and 0.0 <= u2 <= 1.0 and 0.0 <= u3 <= 1.0 and 0.0 <= u4 <= 1.0
                and (sz > 0.0 or tz == 0.0)):
            # unsaturated: the allocation is exact
            self.saturation_positive = self.saturation_negative = (False, False, False)
            return (u1, u2, u3, u4), 4.0 * self._tmax * t, (tx, ty, tz)
        u = [t + r * _ROLL[i] + p * _PITCH[i] for i in range(4)]
        _desaturate(u, _THRUST, reduce_only=True)
        _desaturate(u, _ROLL)
        _desaturate(u, _PITCH)
        # yaw on top, with a small margin above full thrust, then thrust reduction only
        for i in range(4):
            u[i] += y * _YAW[i]
        _desaturate(u, _YAW, hi=1.0 + _MIN_YAW_MARGIN)
        _desaturate(u, _THRUST, reduce_only=True)
        cmd = tuple(0.0 if not ui > 0.0 else (1.0 if ui > 1.0 else ui) for ui in u)
        thrust, tau = self.allocated(cmd)
        eps = 1e-6
        req = (tx, ty, tz)
        scale = self._tau_scale
        self.saturation_positive = tuple(req[i] - tau[i] > eps * scale[i] for i in range(3))
        self.saturation_negative = tuple(req[i] - tau[i] < -eps * scale[i] for i in range(3))
        return cmd, thrust, tau

    def allocated(self, motor_cmd: Sequence[float]) -> tuple[float, Vec3f]:
        """Steady-state thrust (N) and torque (N m, FRD) that motor commands produce."""
        tm = self._tmax
        t1, t2, t3, t4 = (float(c) * tm for c in motor_cmd)
        return (t1 + t2 + t3 + t4,
                (self._ry * (-t1 + t2 + t3 - t4), self._rx * (t1 - t2 + t3 - t4), self._km * (t1 + t2 - t3 - t4)))


# --- position ------------------------------------------------------------------------------------------------------

def thrust_to_attitude(thr_sp_ned: Sequence[float], yaw_rad: float) -> tuple[Quat, float]:
    """PX4 ControlMath::thrustToAttitude: normalized thrust vector (NED) + yaw -> (quaternion, thrust)."""
    tx, ty, tz = (float(v) for v in thr_sp_ned)
    n = math.sqrt(tx * tx + ty * ty + tz * tz)
    if n > 1e-6:
        bz = (-tx / n, -ty / n, -tz / n)
    else:
        bz = (0.0, 0.0, 1.0)
    yc = (-math.sin(yaw_rad), math.cos(yaw_rad), 0.0)
    # body x = y_C x body_z
    bx = (yc[1] * bz[2] - yc[2] * bz[1], yc[2] * bz[0] - yc[0] * bz[2], yc[0] * bz[1] - yc[1] * bz[0])
    if bz[2] < 0.0:
        bx = (-bx[0], -bx[1], -bx[2])   # upside down: keep the nose to yaw
    if abs(bz[2]) < 1e-6:
        bx = (0.0, 0.0, 1.0)   # thrust in the horizontal plane: body x points down (PX4 corner case)
    nx = math.sqrt(bx[0] ** 2 + bx[1] ** 2 + bx[2] ** 2)
    bx = (bx[0] / nx, bx[1] / nx, bx[2] / nx)
    by = (bz[1] * bx[2] - bz[2] * bx[1], bz[2] * bx[0] - bz[0] * bx[2], bz[0] * bx[1] - bz[1] * bx[0])
    # R columns: bx, by, bz -> quaternion (Shepperd)
    m00, m01, m02 = bx[0], by[0], bz[0]
    m10, m11, m12 = bx[1], by[1], bz[1]
    m20, m21, m22 = bx[2], by[2], bz[2]
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    q = _qnormalize(q)
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    return q, n


def _limit_tilt(body: Vec3f, max_angle_rad: float) -> Vec3f:
    """PX4 ControlMath::limitTilt: tilt of the unit body z axis (NED) from (0, 0, 1) at most max_angle."""
    dot = _clip(body[2], -1.0, 1.0)
    angle = min(math.acos(dot), max_angle_rad)
    rx, ry, rz = body[0], body[1], body[2] - dot
    n2 = rx * rx + ry * ry + rz * rz
    if n2 < 1e-12:
        rx, ry, rz, n2 = 1.0, 0.0, 0.0, 1.0
    n = math.sqrt(n2)
    c, s = math.cos(angle), math.sin(angle)
    return (s * rx / n, s * ry / n, c + s * rz / n)


_NAN = float("nan")


class PositionController:
    """PX4-like cascaded position controller (mc_pos_control PositionControl): position P -> velocity PID ->
    acceleration -> thrust vector with tilt limit and hover-thrust feed-forward -> (quaternion setpoint
    FRD -> NED, normalized collective thrust). Setpoints NED; None (or NaN) per axis = not controlled, as
    PX4's type_mask; an axis with nothing controlled gets zero acceleration (hover in z)."""

    def __init__(self, vehicle: VehicleSettings, hover_thrust: float | None = None,
                 settings: PositionLoopSettings | None = None) -> None:
        self.vehicle = vehicle
        s = settings or vehicle.position_loop
        self.settings = s
        self.hover_thrust = float(vehicle.hover_thrust if hover_thrust is None else hover_thrust)
        self._kp = tuple(float(v) for v in s.position_p)
        self._kv = tuple(float(v) for v in s.velocity_p)
        self._ki = tuple(float(v) for v in s.velocity_i)
        self._kd = tuple(float(v) for v in s.velocity_d)
        self._tilt = math.radians(float(vehicle.tilt_max_deg))
        self.reset()

    def reset(self) -> None:
        """Zero the velocity integrator and the derivative memory."""
        self._vel_int = [0.0, 0.0, 0.0]
        self._prev_vel: Vec3f | None = None
        self._vel_dot = [0.0, 0.0, 0.0]
        self._thr_sp = (0.0, 0.0, -self.hover_thrust)

    def reset_integral_z(self) -> None:
        self._vel_int[2] = 0.0

    @property
    def thrust_setpoint_ned(self) -> np.ndarray:
        """Last normalized thrust vector (NED, thrust t along -body z)."""
        return np.array(self._thr_sp)

    def update(self, dt_s: float, position_ned_m: Sequence[float], velocity_ned_m_s: Sequence[float],
               yaw_sp_rad: float, position_sp_ned_m: Sequence[float] | None = None,
               velocity_sp_ned_m_s: Sequence[float] | None = None,
               acceleration_sp_ned_m_s2: Sequence[float] | None = None) -> tuple[Quat, float]:
        """One control step: returns (attitude setpoint quaternion [w, x, y, z], normalized thrust 0..1)."""
        s = self.settings
        pos = [float(v) for v in position_ned_m]
        vel = [float(v) for v in velocity_ned_m_s]
        psp = [_NAN] * 3 if position_sp_ned_m is None else [_NAN if v is None else float(v) for v in position_sp_ned_m]
        vsp = [_NAN] * 3 if velocity_sp_ned_m_s is None else [_NAN if v is None else float(v) for v in velocity_sp_ned_m_s]
        asp = [_NAN] * 3 if acceleration_sp_ned_m_s2 is None else [_NAN if v is None else float(v)
                                                                  for v in acceleration_sp_ned_m_s2]
        # velocity derivative (low-passed finite difference, as PX4's vel_dot with MPC_VELD_LP)
        if self._prev_vel is not None and dt_s > 0.0:
            a = 1.0 - math.exp(-2.0 * math.pi * s.velocity_derivative_lp_hz * dt_s)
            for i in range(3):
                self._vel_dot[i] += a * ((vel[i] - self._prev_vel[i]) / dt_s - self._vel_dot[i])
        self._prev_vel = (vel[0], vel[1], vel[2])

        # position P (+ velocity feed-forward), NaN = not controlled
        for i in range(3):
            pv = (psp[i] - pos[i]) * self._kp[i]
            if pv == pv:   # not NaN
                vsp[i] = pv if vsp[i] != vsp[i] else vsp[i] + pv
        # velocity limits
        if vsp[0] == vsp[0] and vsp[1] == vsp[1]:
            h = math.hypot(vsp[0], vsp[1])
            if h > s.max_speed_xy_m_s:
                vsp[0] *= s.max_speed_xy_m_s / h
                vsp[1] *= s.max_speed_xy_m_s / h
        else:
            for i in (0, 1):
                if vsp[i] == vsp[i]:
                    vsp[i] = _clip(vsp[i], -s.max_speed_xy_m_s, s.max_speed_xy_m_s)
        if vsp[2] == vsp[2]:
            vsp[2] = _clip(vsp[2], -s.max_speed_up_m_s, s.max_speed_down_m_s)

        # velocity PID (+ acceleration feed-forward)
        verr = [vsp[i] - vel[i] for i in range(3)]
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            av = verr[i] * self._kv[i] + self._vel_int[i] - self._vel_dot[i] * self._kd[i]
            if av != av:
                av = asp[i]
            elif asp[i] == asp[i]:
                av += asp[i]
            acc[i] = av if av == av else 0.0

        # acceleration -> thrust vector (hover thrust produces g), tilt limit
        ht = self.hover_thrust
        bx, by, bz = -acc[0], -acc[1], GRAVITY_M_S2
        n = math.sqrt(bx * bx + by * by + bz * bz)
        body_z = _limit_tilt((bx / n, by / n, bz / n), self._tilt)   # body z axis, NED (thrust along -body_z)
        ct = acc[2] * (ht / GRAVITY_M_S2) - ht
        ct /= body_z[2]
        ct = min(ct, -s.thrust_min)
        thr = [body_z[0] * ct, body_z[1] * ct, body_z[2] * ct]

        # vertical anti-windup
        if (thr[2] >= -s.thrust_min and verr[2] >= 0.0) or (thr[2] <= -s.thrust_max and verr[2] <= 0.0):
            verr[2] = 0.0
        # prioritize vertical thrust, keeping a horizontal margin
        thr_xy = math.hypot(thr[0], thr[1])
        tmax2 = s.thrust_max * s.thrust_max
        alloc_h = min(thr_xy, s.thrust_xy_margin)
        thr[2] = max(thr[2], -math.sqrt(max(tmax2 - alloc_h * alloc_h, 0.0)))
        txy_max2 = tmax2 - thr[2] * thr[2]
        txy_max = math.sqrt(txy_max2) if txy_max2 > 0.0 else 0.0
        if thr_xy > txy_max:
            thr[0] *= txy_max / thr_xy
            thr[1] *= txy_max / thr_xy
        # horizontal tracking anti-windup
        prod_x = thr[0] * (GRAVITY_M_S2 / ht)
        prod_y = thr[1] * (GRAVITY_M_S2 / ht)
        if acc[0] * acc[0] + acc[1] * acc[1] > prod_x * prod_x + prod_y * prod_y:
            lim_x, lim_y = prod_x, prod_y
        else:
            lim_x, lim_y = acc[0], acc[1]
        arw = 2.0 / self._kv[0] if self._kv[0] > 0.0 else 0.0
        verr[0] -= arw * (acc[0] - lim_x)
        verr[1] -= arw * (acc[1] - lim_y)
        if dt_s > 0.0:
            for i in range(3):
                e = verr[i]
                if e == e:
                    self._vel_int[i] += e * self._ki[i] * dt_s
        self._thr_sp = (thr[0], thr[1], thr[2])
        q, t = thrust_to_attitude(self._thr_sp, float(yaw_sp_rad))
        return q, min(t, s.thrust_max)
