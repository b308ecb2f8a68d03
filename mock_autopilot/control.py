"""PX4-like inner loops of the mock autopilot: attitude P, rate PID, mixer, cascaded position controller.

Each loop is pure (no clock, no I/O): the caller passes dt. World NED, body FRD, SI units; quaternions
[w, x, y, z] FRD -> NED. Normalized collective thrust t in [0, 1] means t * 4 * Tmax newtons (PX4 convention;
MPC_THR_HOVER = vehicle.hover_thrust).

The math of each loop is one compiled function (offboard.jit.njit) on float tuples and two float vectors, its
parameters (`*_P_*` slots) and its state (`*_X_*` slots): `attitude_control`, `rate_control`, `mix`,
`position_control`. The classes hold those vectors, keep the public API and call the functions;
`mock_autopilot.plant` calls the functions directly from its compiled step.

References (PX4-Autopilot): mc_att_control/AttitudeControl (Brescianini et al. 2013, reduced attitude first),
mc_rate_control/RateControl, control_allocator/ControlAllocationSequentialDesaturation (airmode off),
mc_pos_control/PositionControl and ControlMath (thrust vector -> attitude, tilt limit).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from offboard.frames import GRAVITY_M_S2, quat_multiply_tuple, rotation_to_quat_tuple
from offboard.jit import njit
from offboard.settings import VehicleSettings

from .dynamics import Vec3f, Vec4f, float3, float4
from .settings import InnerLoopSettings, PositionLoopSettings, SimVehicleSettings

Quat = tuple[float, float, float, float]
_ZERO: Vec3f = (0.0, 0.0, 0.0)


# --- small quaternion helpers on tuples ---------------------------------------------------------------------------

@njit
def _qinv(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


@njit
def _qnormalize(q: Quat) -> Quat:
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


@njit
def _qzaxis(q: Quat) -> Vec3f:
    """Body z axis expressed in the world frame (third column of R)."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


@njit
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


@njit
def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


# --- attitude ------------------------------------------------------------------------------------------------------

# AttitudeController.params slots
ATT_P_GAIN = 0          # 3: error -> rate gains (1/s), yaw gain divided by the yaw weight (as PX4)
ATT_P_YAW_WEIGHT = 3
ATT_P_RATE_LIMIT = 4    # 3: rad/s
ATT_NP = 7


@njit
def attitude_control(p: np.ndarray, q: Quat, q_sp: Quat, yaw_rate_ff_rad_s: float, has_rates_ff: bool,
                     rates_ff_frd: Vec3f) -> Vec3f:
    """Body-rate setpoint (rad/s, FRD) from attitude q and setpoint q_sp (both FRD -> NED, q_sp normalized
    here), parameters p (ATT_P_*). yaw_rate_ff_rad_s: world-z (heading) rate fed forward; rates_ff_frd (if
    has_rates_ff) added as is; both before the limits."""
    qd = _qnormalize(q_sp)
    qd_red = _quat_between(_qzaxis(q), _qzaxis(qd))
    if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
        qd_red = qd   # thrust axes opposite: full attitude control gives no yaw input anyway
    else:
        qd_red = quat_multiply_tuple(qd_red, q)
    # qd = qd_red * qd_dyaw: scale the remaining yaw rotation by the yaw weight
    dyaw = quat_multiply_tuple(_qinv(qd_red), qd)
    if dyaw[0] < 0.0:
        dyaw = (-dyaw[0], -dyaw[1], -dyaw[2], -dyaw[3])
    dw = _clip(dyaw[0], -1.0, 1.0)
    dz = _clip(dyaw[3], -1.0, 1.0)
    yaw_weight = p[ATT_P_YAW_WEIGHT]
    qd = quat_multiply_tuple(qd_red, (math.cos(yaw_weight * math.acos(dw)), 0.0, 0.0,
                                      math.sin(yaw_weight * math.asin(dz))))
    qe = quat_multiply_tuple(_qinv(q), qd)
    sgn = 2.0 if qe[0] >= 0.0 else -2.0
    rx = sgn * qe[1] * p[ATT_P_GAIN]
    ry = sgn * qe[2] * p[ATT_P_GAIN + 1]
    rz = sgn * qe[3] * p[ATT_P_GAIN + 2]
    if yaw_rate_ff_rad_s != 0.0:
        # world z axis in the body frame: third row of R
        w, x, y, z = q
        f = yaw_rate_ff_rad_s
        rx += 2.0 * (x * z - w * y) * f
        ry += 2.0 * (y * z + w * x) * f
        rz += (1.0 - 2.0 * (x * x + y * y)) * f
    if has_rates_ff:
        rx += rates_ff_frd[0]
        ry += rates_ff_frd[1]
        rz += rates_ff_frd[2]
    lx, ly, lz = p[ATT_P_RATE_LIMIT], p[ATT_P_RATE_LIMIT + 1], p[ATT_P_RATE_LIMIT + 2]
    return (_clip(rx, -lx, lx), _clip(ry, -ly, ly), _clip(rz, -lz, lz))


class AttitudeController:
    """PX4 quaternion attitude control: tilt (reduced attitude) first, yaw weighted by MC_YAW_WEIGHT
    -> body-rate setpoint (rad/s, FRD), clipped at max_rate_deg_s."""

    def __init__(self, settings: InnerLoopSettings) -> None:
        self.settings = settings
        kx, ky, kz = (float(v) for v in settings.attitude_p)
        yaw_weight = min(max(float(settings.yaw_weight), 0.0), 1.0)
        if yaw_weight > 1e-4:
            kz /= yaw_weight   # compensate the yaw-weight rescaling of the error (as PX4)
        p = np.zeros(ATT_NP)
        p[ATT_P_GAIN:ATT_P_GAIN + 3] = (kx, ky, kz)
        p[ATT_P_YAW_WEIGHT] = yaw_weight
        p[ATT_P_RATE_LIMIT:ATT_P_RATE_LIMIT + 3] = [math.radians(float(v)) for v in settings.max_rate_deg_s]
        self.params = p

    def update(self, q: Sequence[float], q_sp: Sequence[float], yaw_rate_ff_rad_s: float = 0.0,
               body_rates_ff_frd: Sequence[float] | None = None) -> Vec3f:
        """Rate setpoint (rad/s, FRD) from attitude q and setpoint q_sp (both FRD -> NED). yaw_rate_ff_rad_s is
        a world-z (heading) rate fed forward; body_rates_ff_frd is added as is (both before the limits)."""
        has_ff = body_rates_ff_frd is not None
        return attitude_control(self.params, float4(q), float4(q_sp), float(yaw_rate_ff_rad_s), has_ff,
                                float3(body_rates_ff_frd) if has_ff else _ZERO)


# --- rates ---------------------------------------------------------------------------------------------------------

# RateController.params slots
RATE_P_KP = 0           # 3: 1/s (acceleration units) or normalized torque per rad/s (PX4 units, times MC_*RATE_K)
RATE_P_KI = 3           # 3: 1/s^2, or PX4's I (times K)
RATE_P_KD = 6           # 3
RATE_P_INT_LIMIT = 9    # 3: rad/s^2, or normalized torque (MC_RR_INT_LIM, ...)
RATE_P_INERTIA = 12     # 3: kg m^2 (acceleration units) or N m per unit normalized torque (PX4 units)
RATE_P_LP_HZ = 15       # D-term low-pass cutoff
RATE_P_I_SCALE = 16     # integrator attenuation: 1 / (error at which it stops), s/rad
RATE_P_GYROSCOPIC = 17  # 1.0: add w x J w (acceleration units); 0.0: PX4 (none)
RATE_P_GYRO_LP_HZ = 18  # > 0: 2nd-order low-pass on the rates (IMU_GYRO_CUTOFF) and on the D term's derivative
RATE_P_YAW_LP_HZ = 19   # > 0: 1st-order low-pass on the yaw torque (MC_YAW_TQ_CUTOFF)
RATE_NP = 20
# RateController.x slots
RATE_X_INT = 0          # 3: integrator, rad/s^2
RATE_X_PREV_RATES = 3   # 3: last measured rates, rad/s
RATE_X_HAS_PREV = 6     # 1.0 once RATE_X_PREV_RATES holds a measurement
RATE_X_RATE_DOT = 7     # 3: low-passed rate derivative, rad/s^2
RATE_X_LP_DT = 10       # dt the low-pass factor is for (-1: none yet)
RATE_X_LP_A = 11
RATE_X_SAT_POS = 12     # 3: 1.0 where the mixer could give no more torque
RATE_X_SAT_NEG = 15     # 3: 1.0 where the mixer could give no less torque
RATE_X_BQ_G = 18        # 5: biquad coefficients b0, b1, b2, a1, a2 of the rate low-pass (for RATE_X_LP_DT)
RATE_X_BQ_D = 23        # 5: the same for the derivative low-pass
RATE_X_GYRO_Z = 28      # 6: rate low-pass delay elements, 2 per axis
RATE_X_DOT_Z = 34       # 6: derivative low-pass delay elements, 2 per axis
RATE_X_YAW_A = 40       # 1st-order factor of the yaw-torque low-pass (for RATE_X_LP_DT)
RATE_X_YAW_TQ = 41      # low-passed yaw torque, normalized (PX4 units) or rad/s^2
RATE_NX = 42


@njit
def rate_reset(x: np.ndarray) -> None:
    """Zero the integrator and the derivative memory of a RATE_X_* state."""
    for i in range(3):
        x[RATE_X_INT + i] = 0.0
        x[RATE_X_RATE_DOT + i] = 0.0
    x[RATE_X_HAS_PREV] = 0.0
    x[RATE_X_YAW_TQ] = 0.0


@njit
def _biquad_coefficients(x: np.ndarray, at: int, sample_hz: float, cutoff_hz: float) -> None:
    """PX4 math::LowPassFilter2p (2nd-order Butterworth) coefficients b0, b1, b2, a1, a2 into x[at:at + 5];
    a cutoff at or above Nyquist: pass-through."""
    if cutoff_hz <= 0.0 or cutoff_hz >= 0.5 * sample_hz:
        x[at], x[at + 1], x[at + 2], x[at + 3], x[at + 4] = 1.0, 0.0, 0.0, 0.0, 0.0
        return
    ohm = math.tan(math.pi * cutoff_hz / sample_hz)
    k = 2.0 * math.cos(math.pi / 4.0) * ohm
    c = 1.0 + k + ohm * ohm
    b0 = ohm * ohm / c
    x[at], x[at + 1], x[at + 2] = b0, 2.0 * b0, b0
    x[at + 3] = 2.0 * (ohm * ohm - 1.0) / c
    x[at + 4] = (1.0 - k + ohm * ohm) / c


@njit
def _biquad(x: np.ndarray, c: int, z: int, v: float) -> float:
    """One sample through the biquad with coefficients x[c:c + 5] and delay elements x[z], x[z + 1]."""
    d0 = v - x[z] * x[c + 3] - x[z + 1] * x[c + 4]
    out = d0 * x[c] + x[z] * x[c + 1] + x[z + 1] * x[c + 2]
    x[z + 1] = x[z]
    x[z] = d0
    return out


@njit
def _biquad_reset(x: np.ndarray, c: int, z: int, v: float) -> None:
    """Delay elements for a steady output v."""
    s = x[c] + x[c + 1] + x[c + 2]
    d = v / s if abs(s) > 1e-12 else v
    x[z] = d
    x[z + 1] = d


@njit
def rate_control(p: np.ndarray, x: np.ndarray, rates_frd_rad_s: Vec3f, rates_sp_frd_rad_s: Vec3f, dt_s: float,
                 update_integral: bool) -> Vec3f:
    """Torque setpoint (N m, FRD) for measured and desired body rates (rad/s); parameters p (RATE_P_*),
    state x (RATE_X_*) updated."""
    wx, wy, wz = rates_frd_rad_s
    lp2 = p[RATE_P_GYRO_LP_HZ] > 0.0
    if dt_s > 0.0 and dt_s != x[RATE_X_LP_DT]:
        x[RATE_X_LP_DT] = dt_s
        x[RATE_X_LP_A] = 1.0 - math.exp(-2.0 * math.pi * p[RATE_P_LP_HZ] * dt_s)
        x[RATE_X_YAW_A] = 1.0 - math.exp(-2.0 * math.pi * p[RATE_P_YAW_LP_HZ] * dt_s)
        if lp2:
            _biquad_coefficients(x, RATE_X_BQ_G, 1.0 / dt_s, p[RATE_P_GYRO_LP_HZ])
            _biquad_coefficients(x, RATE_X_BQ_D, 1.0 / dt_s, p[RATE_P_LP_HZ])
    d = RATE_X_RATE_DOT
    prev = RATE_X_PREV_RATES
    raw = (wx, wy, wz)
    if lp2:
        # PX4 VehicleAngularVelocity: the rates low-passed, the derivative of the raw rates low-passed
        if x[RATE_X_HAS_PREV] == 0.0:
            for i in range(3):
                _biquad_reset(x, RATE_X_BQ_G, RATE_X_GYRO_Z + 2 * i, raw[i])
                _biquad_reset(x, RATE_X_BQ_D, RATE_X_DOT_Z + 2 * i, 0.0)
                x[d + i] = 0.0
        elif dt_s > 0.0:
            for i in range(3):
                x[d + i] = _biquad(x, RATE_X_BQ_D, RATE_X_DOT_Z + 2 * i, (raw[i] - x[prev + i]) / dt_s)
        wx = _biquad(x, RATE_X_BQ_G, RATE_X_GYRO_Z, raw[0])
        wy = _biquad(x, RATE_X_BQ_G, RATE_X_GYRO_Z + 2, raw[1])
        wz = _biquad(x, RATE_X_BQ_G, RATE_X_GYRO_Z + 4, raw[2])
    elif x[RATE_X_HAS_PREV] != 0.0 and dt_s > 0.0:
        a = x[RATE_X_LP_A]
        x[d] += a * ((wx - x[prev]) / dt_s - x[d])
        x[d + 1] += a * ((wy - x[prev + 1]) / dt_s - x[d + 1])
        x[d + 2] += a * ((wz - x[prev + 2]) / dt_s - x[d + 2])
    x[prev], x[prev + 1], x[prev + 2] = raw
    x[RATE_X_HAS_PREV] = 1.0
    ex = rates_sp_frd_rad_s[0] - wx
    ey = rates_sp_frd_rad_s[1] - wy
    ez = rates_sp_frd_rad_s[2] - wz
    ox = p[RATE_P_KP] * ex + x[RATE_X_INT] - p[RATE_P_KD] * x[RATE_X_RATE_DOT]
    oy = p[RATE_P_KP + 1] * ey + x[RATE_X_INT + 1] - p[RATE_P_KD + 1] * x[RATE_X_RATE_DOT + 1]
    oz = p[RATE_P_KP + 2] * ez + x[RATE_X_INT + 2] - p[RATE_P_KD + 2] * x[RATE_X_RATE_DOT + 2]
    if p[RATE_P_YAW_LP_HZ] > 0.0:
        x[RATE_X_YAW_TQ] += x[RATE_X_YAW_A] * (oz - x[RATE_X_YAW_TQ])
        oz = x[RATE_X_YAW_TQ]
    if update_integral and dt_s > 0.0:
        err = (ex, ey, ez)
        for i in range(3):
            e = err[i]
            if (x[RATE_X_SAT_POS + i] != 0.0 and e > 0.0) or (x[RATE_X_SAT_NEG + i] != 0.0 and e < 0.0):
                continue   # frozen in the direction of mixer saturation
            f = e * p[RATE_P_I_SCALE]
            f = 1.0 - f * f
            if f > 0.0:
                v = x[RATE_X_INT + i] + f * p[RATE_P_KI + i] * e * dt_s
                lim = p[RATE_P_INT_LIMIT + i]
                x[RATE_X_INT + i] = -lim if v < -lim else (lim if v > lim else v)
    jx, jy, jz = p[RATE_P_INERTIA], p[RATE_P_INERTIA + 1], p[RATE_P_INERTIA + 2]
    if p[RATE_P_GYROSCOPIC] == 0.0:
        return (jx * ox, jy * oy, jz * oz)
    return (jx * ox + (jz - jy) * wy * wz,
            jy * oy + (jx - jz) * wz * wx,
            jz * oz + (jy - jx) * wx * wy)


def px4_torque_scale_n_m(vehicle: VehicleSettings) -> Vec3f:
    """N m per unit of PX4's normalized torque on each body axis, as PX4's control allocator scales it for a quad-X
    (ControlAllocationPseudoInverse: roll and pitch columns normalized to the larger of the two norms, so a unit
    roll/pitch command moves the motors by +-1/sqrt(2); yaw column to its largest entry, +-1)."""
    t = vehicle.max_thrust_per_rotor_n
    arm = min(vehicle.rotor_x_m, vehicle.rotor_y_m)
    rp = 2.0 * math.sqrt(2.0) * t * arm
    return (rp, rp, 4.0 * vehicle.yaw_moment_per_thrust_m * t)


class RateController:
    """PX4-like body-rate PID -> angular acceleration, then torque = J alpha + w x J w (N m, FRD); or, with
    `rate_units: px4`, PX4's RateControl on normalized torque (gains times MC_*RATE_K) scaled to N m as PX4's
    allocator does for this rotor geometry (`px4_torque_scale_n_m`).

    The D term acts on the measured rate's derivative (low-passed, as PX4's D-term filter); the integrator has
    PX4's anti-windup: frozen in the direction of mixer saturation, attenuated at large errors, clamped. With
    gyro_cutoff_hz > 0 the rates are low-passed (2nd order) before the PID, as PX4's IMU_GYRO_CUTOFF."""

    def __init__(self, settings: InnerLoopSettings, inertia_kg_m2: Sequence[float],
                 d_term_lp_hz: float | None = None, vehicle: VehicleSettings | None = None) -> None:
        self.settings = settings
        p = np.zeros(RATE_NP)
        px4 = settings.rate_units == "px4"
        k = float3(settings.rate_k) if px4 else (1.0, 1.0, 1.0)
        p[RATE_P_KP:RATE_P_KP + 3] = [g * kk for g, kk in zip(float3(settings.rate_p), k)]
        p[RATE_P_KI:RATE_P_KI + 3] = [g * kk for g, kk in zip(float3(settings.rate_i), k)]
        p[RATE_P_KD:RATE_P_KD + 3] = [g * kk for g, kk in zip(float3(settings.rate_d), k)]
        p[RATE_P_INT_LIMIT:RATE_P_INT_LIMIT + 3] = float3(settings.rate_integrator_limit)
        if px4:
            if vehicle is None:
                raise ValueError("rate_units: px4 needs the vehicle (its rotor geometry scales the torque)")
            p[RATE_P_INERTIA:RATE_P_INERTIA + 3] = px4_torque_scale_n_m(vehicle)
            p[RATE_P_GYROSCOPIC] = 0.0
            p[RATE_P_YAW_LP_HZ] = settings.yaw_torque_cutoff_hz
        else:
            p[RATE_P_INERTIA:RATE_P_INERTIA + 3] = float3(inertia_kg_m2)
            p[RATE_P_GYROSCOPIC] = 1.0
        p[RATE_P_LP_HZ] = float(settings.d_term_cutoff_hz if d_term_lp_hz is None else d_term_lp_hz)
        p[RATE_P_GYRO_LP_HZ] = settings.gyro_cutoff_hz
        p[RATE_P_I_SCALE] = 1.0 / math.radians(400.0)
        self.params = p
        self.x = np.zeros(RATE_NX)
        self.x[RATE_X_LP_DT] = -1.0
        self.x[RATE_X_LP_A] = 1.0
        self.reset()

    def reset(self) -> None:
        """Zero the integrator and the derivative memory."""
        rate_reset(self.x)

    @property
    def integrator(self) -> np.ndarray:
        return self.x[RATE_X_INT:RATE_X_INT + 3].copy()

    def set_saturation(self, positive: Sequence[bool], negative: Sequence[bool]) -> None:
        """Axes on which the mixer could not give more (positive) or less (negative) torque."""
        self.x[RATE_X_SAT_POS:RATE_X_SAT_POS + 3] = [1.0 if v else 0.0 for v in positive]
        self.x[RATE_X_SAT_NEG:RATE_X_SAT_NEG + 3] = [1.0 if v else 0.0 for v in negative]

    def update(self, rates_frd_rad_s: Sequence[float], rates_sp_frd_rad_s: Sequence[float], dt_s: float,
               update_integral: bool = True) -> Vec3f:
        """Torque setpoint (N m, FRD) for the measured and desired body rates (rad/s)."""
        return rate_control(self.params, self.x, float3(rates_frd_rad_s), float3(rates_sp_frd_rad_s),
                            float(dt_s), bool(update_integral))


# --- mixer ---------------------------------------------------------------------------------------------------------

# Normalized quad-X mixing: motor command u_i (0..1) per unit of normalized thrust (t * 4 Tmax newtons) and of
# normalized torque (tau / vehicle.max_torque_frd_n_m). PX4 order: 1 FR CCW, 2 RL CCW, 3 FL CW, 4 RR CW.
ROLL_MIX = (-0.5, 0.5, 0.5, -0.5)
PITCH_MIX = (0.5, -0.5, 0.5, -0.5)
YAW_MIX = (0.5, 0.5, -0.5, -0.5)
THRUST_MIX = (1.0, 1.0, 1.0, 1.0)
MIN_YAW_MARGIN = 0.15   # PX4: allow some yaw response at full thrust

# Mixer.params slots
MIX_P_TMAX_N = 0        # max thrust per rotor
MIX_P_TORQUE_SCALE = 1  # 3: N m per unit normalized torque (vehicle.max_torque_frd_n_m)
MIX_P_ROTOR_X_M = 4
MIX_P_ROTOR_Y_M = 5
MIX_P_YAW_MOMENT_M = 6
MIX_NP = 7
# Mixer.x slots (outputs of the last mix)
MIX_X_SAT_POS = 0       # 3: 1.0 where the allocated torque fell short of the demand
MIX_X_SAT_NEG = 3       # 3: 1.0 where it exceeded the demand
MIX_NX = 6


@njit
def _desaturation_gain(u: Vec4f, d: Vec4f, hi: float) -> float:
    k_min = 0.0
    k_max = 0.0
    for i in range(4):
        ui = u[i]
        di = d[i]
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


@njit
def _shift(u: Vec4f, g: float, d: Vec4f) -> Vec4f:
    return (u[0] + g * d[0], u[1] + g * d[1], u[2] + g * d[2], u[3] + g * d[3])


@njit
def _desaturate(u: Vec4f, d: Vec4f, hi: float, reduce_only: bool) -> Vec4f:
    """u shifted along d to bring it into [0, hi] as far as possible (PX4 desaturateActuators); reduce_only
    forbids moving along +d (used for thrust: never raise thrust to unsaturate)."""
    g = _desaturation_gain(u, d, hi)
    if reduce_only and g > 0.0:
        return u
    u = _shift(u, g, d)
    g = 0.5 * _desaturation_gain(u, d, hi)   # the gain is not monotonic: a second, half step
    if reduce_only and g > 0.0:
        return u
    return _shift(u, g, d)


@njit
def allocated(p: np.ndarray, motor_cmd: Vec4f) -> tuple[float, Vec3f]:
    """Steady-state thrust (N) and torque (N m, FRD) that motor commands produce (parameters MIX_P_*)."""
    tm = p[MIX_P_TMAX_N]
    t1, t2, t3, t4 = motor_cmd[0] * tm, motor_cmd[1] * tm, motor_cmd[2] * tm, motor_cmd[3] * tm
    return (t1 + t2 + t3 + t4,
            (p[MIX_P_ROTOR_Y_M] * (-t1 + t2 + t3 - t4), p[MIX_P_ROTOR_X_M] * (t1 - t2 + t3 - t4),
             p[MIX_P_YAW_MOMENT_M] * (t1 + t2 - t3 - t4)))


@njit
def mix(p: np.ndarray, x: np.ndarray, thrust_n: float, torque_frd_n_m: Vec3f) -> tuple[Vec4f, float, Vec3f]:
    """(motor commands (4) in [0, 1], allocated thrust N, allocated torque N m FRD) for a collective thrust (N)
    and body torque (N m, FRD); parameters p (MIX_P_*), saturation flags written to x (MIX_X_*)."""
    sx, sy, sz = p[MIX_P_TORQUE_SCALE], p[MIX_P_TORQUE_SCALE + 1], p[MIX_P_TORQUE_SCALE + 2]
    tmax = p[MIX_P_TMAX_N]
    t = thrust_n / (4.0 * tmax)
    tx, ty, tz = torque_frd_n_m
    r = tx / sx
    pt = ty / sy
    y = tz / sz if sz > 0.0 else 0.0
    hr, hp, hy = 0.5 * r, 0.5 * pt, 0.5 * y
    u1 = t - hr + hp + hy
    u2 = t + hr - hp + hy
    u3 = t + hr + hp - hy
    u4 = t - hr - hp - hy
    if (0.0 <= u1 <= 1.0 and 0.0 <= u2 <= 1.0 and 0.0 <= u3 <= 1.0 and 0.0 <= u4 <= 1.0
            and (sz > 0.0 or tz == 0.0)):
        # unsaturated: the allocation is exact
        for i in range(6):
            x[MIX_X_SAT_POS + i] = 0.0
        return (u1, u2, u3, u4), 4.0 * tmax * t, (tx, ty, tz)
    u = (t + r * ROLL_MIX[0] + pt * PITCH_MIX[0], t + r * ROLL_MIX[1] + pt * PITCH_MIX[1],
         t + r * ROLL_MIX[2] + pt * PITCH_MIX[2], t + r * ROLL_MIX[3] + pt * PITCH_MIX[3])
    u = _desaturate(u, THRUST_MIX, 1.0, True)
    u = _desaturate(u, ROLL_MIX, 1.0, False)
    u = _desaturate(u, PITCH_MIX, 1.0, False)
    # yaw on top, with a small margin above full thrust, then thrust reduction only
    u = _shift(u, y, YAW_MIX)
    u = _desaturate(u, YAW_MIX, 1.0 + MIN_YAW_MARGIN, False)
    u = _desaturate(u, THRUST_MIX, 1.0, True)
    cmd = (_clip_motor(u[0]), _clip_motor(u[1]), _clip_motor(u[2]), _clip_motor(u[3]))
    thrust, tau = allocated(p, cmd)
    eps = 1e-6
    req = (tx, ty, tz)
    for i in range(3):
        scale = p[MIX_P_TORQUE_SCALE + i]
        x[MIX_X_SAT_POS + i] = 1.0 if req[i] - tau[i] > eps * scale else 0.0
        x[MIX_X_SAT_NEG + i] = 1.0 if req[i] - tau[i] < -eps * scale else 0.0
    return cmd, thrust, tau


@njit
def _clip_motor(u: float) -> float:
    return 0.0 if not u > 0.0 else (1.0 if u > 1.0 else u)


class Mixer:
    """Collective thrust (N) + body torque (N m, FRD) -> 4 motor commands in [0, 1], PX4 sequential
    desaturation with airmode off: keep roll/pitch, reduce thrust (never raise it), then yaw."""

    def __init__(self, vehicle: VehicleSettings) -> None:
        self.vehicle = vehicle
        p = np.zeros(MIX_NP)
        p[MIX_P_TMAX_N] = vehicle.max_thrust_per_rotor_n
        p[MIX_P_TORQUE_SCALE:MIX_P_TORQUE_SCALE + 3] = float3(vehicle.max_torque_frd_n_m)
        p[MIX_P_ROTOR_X_M] = vehicle.rotor_x_m
        p[MIX_P_ROTOR_Y_M] = vehicle.rotor_y_m
        p[MIX_P_YAW_MOMENT_M] = vehicle.yaw_moment_per_thrust_m
        self.params = p
        self.x = np.zeros(MIX_NX)

    @property
    def saturation_positive(self) -> tuple[bool, bool, bool]:
        """Axes on which the last mix could not give the torque asked (it fell short)."""
        return tuple(v != 0.0 for v in self.x[MIX_X_SAT_POS:MIX_X_SAT_POS + 3].tolist())

    @property
    def saturation_negative(self) -> tuple[bool, bool, bool]:
        """Axes on which the last mix gave more torque than asked."""
        return tuple(v != 0.0 for v in self.x[MIX_X_SAT_NEG:MIX_X_SAT_NEG + 3].tolist())

    def mix(self, thrust_n: float, torque_frd_n_m: Sequence[float]) -> tuple[tuple, float, Vec3f]:
        """Returns (motor commands (4) in [0, 1], allocated thrust N, allocated torque N m FRD)."""
        return mix(self.params, self.x, float(thrust_n), float3(torque_frd_n_m))

    def allocated(self, motor_cmd: Sequence[float]) -> tuple[float, Vec3f]:
        """Steady-state thrust (N) and torque (N m, FRD) that motor commands produce."""
        return allocated(self.params, float4(motor_cmd))


# --- position ------------------------------------------------------------------------------------------------------

@njit
def _thrust_to_attitude(thr_sp_ned: Vec3f, yaw_rad: float) -> tuple[Quat, float]:
    tx, ty, tz = thr_sp_ned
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
    nx = math.sqrt(bx[0] * bx[0] + bx[1] * bx[1] + bx[2] * bx[2])
    bx = (bx[0] / nx, bx[1] / nx, bx[2] / nx)
    by = (bz[1] * bx[2] - bz[2] * bx[1], bz[2] * bx[0] - bz[0] * bx[2], bz[0] * bx[1] - bz[1] * bx[0])
    # R columns: bx, by, bz -> unit quaternion with w >= 0
    q = rotation_to_quat_tuple(bx[0], by[0], bz[0], bx[1], by[1], bz[1], bx[2], by[2], bz[2])
    return q, n


def thrust_to_attitude(thr_sp_ned: Sequence[float], yaw_rad: float) -> tuple[Quat, float]:
    """PX4 ControlMath::thrustToAttitude: normalized thrust vector (NED) + yaw -> (quaternion, thrust)."""
    return _thrust_to_attitude(float3(thr_sp_ned), float(yaw_rad))


@njit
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


@njit
def _norm2(a: float, b: float) -> float:
    """sqrt(a^2 + b^2) written out: the same bits compiled and interpreted (math.hypot is CPython's own
    algorithm in one, the C library's in the other)."""
    return math.sqrt(a * a + b * b)

# PositionController.params slots
POSC_P_KP = 0               # 3: position gain, 1/s
POSC_P_KV = 3               # 3: velocity P, 1/s
POSC_P_KI = 6               # 3: velocity I, 1/s^2
POSC_P_KD = 9               # 3: velocity D
POSC_P_TILT_MAX_RAD = 12
POSC_P_HOVER_THRUST = 13
POSC_P_MAX_SPEED_XY = 14    # m/s
POSC_P_MAX_SPEED_UP = 15    # m/s
POSC_P_MAX_SPEED_DOWN = 16  # m/s
POSC_P_THRUST_MIN = 17
POSC_P_THRUST_MAX = 18
POSC_P_THRUST_XY_MARGIN = 19
POSC_P_VEL_DOT_LP_HZ = 20
POSC_NP = 21
# PositionController.x slots
POSC_X_VEL_INT = 0          # 3: velocity integrator, m/s^2
POSC_X_PREV_VEL = 3         # 3: last velocity, m/s
POSC_X_HAS_PREV = 6         # 1.0 once POSC_X_PREV_VEL holds a measurement
POSC_X_VEL_DOT = 7          # 3: low-passed velocity derivative, m/s^2
POSC_X_THRUST_SP = 10       # 3: last normalized thrust vector, NED
POSC_NX = 13


@njit
def position_reset(p: np.ndarray, x: np.ndarray) -> None:
    """Zero the velocity integrator and the derivative memory; thrust setpoint to hover."""
    for i in range(3):
        x[POSC_X_VEL_INT + i] = 0.0
        x[POSC_X_VEL_DOT + i] = 0.0
    x[POSC_X_HAS_PREV] = 0.0
    x[POSC_X_THRUST_SP], x[POSC_X_THRUST_SP + 1], x[POSC_X_THRUST_SP + 2] = 0.0, 0.0, -p[POSC_P_HOVER_THRUST]


@njit
def position_control(p: np.ndarray, x: np.ndarray, dt_s: float, position_ned_m: Vec3f, velocity_ned_m_s: Vec3f,
                     yaw_sp_rad: float, position_sp_ned_m: Vec3f, velocity_sp_ned_m_s: Vec3f,
                     acceleration_sp_ned_m_s2: Vec3f) -> tuple[Quat, float]:
    """One control step: (attitude setpoint quaternion [w, x, y, z], normalized thrust 0..1). Setpoints NED,
    NaN per axis = not controlled; parameters p (POSC_P_*), state x (POSC_X_*) updated."""
    pos = position_ned_m
    vel = velocity_ned_m_s
    psp = position_sp_ned_m
    asp = acceleration_sp_ned_m_s2
    # velocity derivative (low-passed finite difference, as PX4's vel_dot with MPC_VELD_LP)
    if x[POSC_X_HAS_PREV] != 0.0 and dt_s > 0.0:
        a = 1.0 - math.exp(-2.0 * math.pi * p[POSC_P_VEL_DOT_LP_HZ] * dt_s)
        for i in range(3):
            d = POSC_X_VEL_DOT + i
            x[d] += a * ((vel[i] - x[POSC_X_PREV_VEL + i]) / dt_s - x[d])
    x[POSC_X_PREV_VEL], x[POSC_X_PREV_VEL + 1], x[POSC_X_PREV_VEL + 2] = vel
    x[POSC_X_HAS_PREV] = 1.0

    # position P (+ velocity feed-forward), NaN = not controlled
    vsp = [velocity_sp_ned_m_s[0], velocity_sp_ned_m_s[1], velocity_sp_ned_m_s[2]]
    for i in range(3):
        pv = (psp[i] - pos[i]) * p[POSC_P_KP + i]
        if pv == pv:   # not NaN
            vsp[i] = pv if vsp[i] != vsp[i] else vsp[i] + pv
    # velocity limits
    max_xy = p[POSC_P_MAX_SPEED_XY]
    if vsp[0] == vsp[0] and vsp[1] == vsp[1]:
        h = _norm2(vsp[0], vsp[1])
        if h > max_xy:
            vsp[0] *= max_xy / h
            vsp[1] *= max_xy / h
    else:
        for i in range(2):
            if vsp[i] == vsp[i]:
                vsp[i] = _clip(vsp[i], -max_xy, max_xy)
    if vsp[2] == vsp[2]:
        vsp[2] = _clip(vsp[2], -p[POSC_P_MAX_SPEED_UP], p[POSC_P_MAX_SPEED_DOWN])

    # velocity PID (+ acceleration feed-forward)
    verr = [vsp[0] - vel[0], vsp[1] - vel[1], vsp[2] - vel[2]]
    acc = [0.0, 0.0, 0.0]
    for i in range(3):
        av = verr[i] * p[POSC_P_KV + i] + x[POSC_X_VEL_INT + i] - x[POSC_X_VEL_DOT + i] * p[POSC_P_KD + i]
        if av != av:
            av = asp[i]
        elif asp[i] == asp[i]:
            av += asp[i]
        acc[i] = av if av == av else 0.0

    # acceleration -> thrust vector (hover thrust produces g), tilt limit
    ht = p[POSC_P_HOVER_THRUST]
    thrust_min = p[POSC_P_THRUST_MIN]
    thrust_max = p[POSC_P_THRUST_MAX]
    bx, by, bz = -acc[0], -acc[1], GRAVITY_M_S2
    n = math.sqrt(bx * bx + by * by + bz * bz)
    body_z = _limit_tilt((bx / n, by / n, bz / n), p[POSC_P_TILT_MAX_RAD])   # NED (thrust along -body_z)
    ct = acc[2] * (ht / GRAVITY_M_S2) - ht
    ct /= body_z[2]
    ct = min(ct, -thrust_min)
    thr = [body_z[0] * ct, body_z[1] * ct, body_z[2] * ct]

    # vertical anti-windup
    if (thr[2] >= -thrust_min and verr[2] >= 0.0) or (thr[2] <= -thrust_max and verr[2] <= 0.0):
        verr[2] = 0.0
    # prioritize vertical thrust, keeping a horizontal margin
    thr_xy = _norm2(thr[0], thr[1])
    tmax2 = thrust_max * thrust_max
    alloc_h = min(thr_xy, p[POSC_P_THRUST_XY_MARGIN])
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
    kv_x = p[POSC_P_KV]
    arw = 2.0 / kv_x if kv_x > 0.0 else 0.0
    verr[0] -= arw * (acc[0] - lim_x)
    verr[1] -= arw * (acc[1] - lim_y)
    if dt_s > 0.0:
        for i in range(3):
            e = verr[i]
            if e == e:
                x[POSC_X_VEL_INT + i] += e * p[POSC_P_KI + i] * dt_s
    x[POSC_X_THRUST_SP], x[POSC_X_THRUST_SP + 1], x[POSC_X_THRUST_SP + 2] = thr[0], thr[1], thr[2]
    q, t = _thrust_to_attitude((thr[0], thr[1], thr[2]), yaw_sp_rad)
    return q, min(t, thrust_max)


def axes_or_nan(v: Sequence[float | None] | None) -> Vec3f:
    """A setpoint (3 floats or None per axis, or None) as floats with NaN = not controlled."""
    if v is None:
        return (_NAN, _NAN, _NAN)
    return tuple(_NAN if c is None else float(c) for c in v)  # type: ignore[return-value]


class PositionController:
    """PX4-like cascaded position controller (mc_pos_control PositionControl): position P -> velocity PID ->
    acceleration -> thrust vector with tilt limit and hover-thrust feed-forward -> (quaternion setpoint
    FRD -> NED, normalized collective thrust). Setpoints NED; None (or NaN) per axis = not controlled, as
    PX4's type_mask; an axis with nothing controlled gets zero acceleration (hover in z)."""

    def __init__(self, vehicle: SimVehicleSettings, hover_thrust: float | None = None,
                 settings: PositionLoopSettings | None = None) -> None:
        self.vehicle = vehicle
        s = settings or vehicle.position_loop
        self.settings = s
        p = np.zeros(POSC_NP)
        self.params = p
        self.hover_thrust = vehicle.hover_thrust if hover_thrust is None else hover_thrust
        p[POSC_P_KP:POSC_P_KP + 3] = float3(s.position_p)
        p[POSC_P_KV:POSC_P_KV + 3] = float3(s.velocity_p)
        p[POSC_P_KI:POSC_P_KI + 3] = float3(s.velocity_i)
        p[POSC_P_KD:POSC_P_KD + 3] = float3(s.velocity_d)
        p[POSC_P_TILT_MAX_RAD] = math.radians(float(vehicle.tilt_max_deg))
        p[POSC_P_MAX_SPEED_XY] = s.max_speed_xy_m_s
        p[POSC_P_MAX_SPEED_UP] = s.max_speed_up_m_s
        p[POSC_P_MAX_SPEED_DOWN] = s.max_speed_down_m_s
        p[POSC_P_THRUST_MIN] = s.thrust_min
        p[POSC_P_THRUST_MAX] = s.thrust_max
        p[POSC_P_THRUST_XY_MARGIN] = s.thrust_xy_margin
        p[POSC_P_VEL_DOT_LP_HZ] = s.velocity_derivative_lp_hz
        self.x = np.zeros(POSC_NX)
        self.reset()

    @property
    def hover_thrust(self) -> float:
        """Normalized thrust that holds the weight (MPC_THR_HOVER)."""
        return float(self.params[POSC_P_HOVER_THRUST])

    @hover_thrust.setter
    def hover_thrust(self, thrust_norm: float) -> None:
        self.params[POSC_P_HOVER_THRUST] = float(thrust_norm)

    def reset(self) -> None:
        """Zero the velocity integrator and the derivative memory."""
        position_reset(self.params, self.x)

    def reset_integral_z(self) -> None:
        self.x[POSC_X_VEL_INT + 2] = 0.0

    @property
    def thrust_setpoint_ned(self) -> np.ndarray:
        """Last normalized thrust vector (NED, thrust t along -body z)."""
        return self.x[POSC_X_THRUST_SP:POSC_X_THRUST_SP + 3].copy()

    def update(self, dt_s: float, position_ned_m: Sequence[float], velocity_ned_m_s: Sequence[float],
               yaw_sp_rad: float, position_sp_ned_m: Sequence[float] | None = None,
               velocity_sp_ned_m_s: Sequence[float] | None = None,
               acceleration_sp_ned_m_s2: Sequence[float] | None = None) -> tuple[Quat, float]:
        """One control step: returns (attitude setpoint quaternion [w, x, y, z], normalized thrust 0..1)."""
        return position_control(self.params, self.x, float(dt_s), float3(position_ned_m),
                                float3(velocity_ned_m_s), float(yaw_sp_rad), axes_or_nan(position_sp_ned_m),
                                axes_or_nan(velocity_sp_ned_m_s), axes_or_nan(acceleration_sp_ned_m_s2))
