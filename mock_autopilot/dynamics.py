"""6-DOF quadrotor rigid body: quaternion attitude, motor lag, linear drag, ground contact.

World NED, body FRD, SI units. Quaternion [w, x, y, z] rotates FRD vectors into NED (as `offboard.frames`).
Rotor layout as PX4 quad-X (COMMON.md): motor 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW;
thrust along -z_body; tau_x = -sum(y_i T_i), tau_y = sum(x_i T_i), tau_z = km (T1 + T2 - T3 - T4).

External force (NED) and torque (FRD) are explicit inputs of `step`, as is the wind (it acts through the drag).
The math is one compiled kernel, `rigid_body_step` (offboard.jit.njit), on two float vectors: the parameters
(`P_*` slots) and the state with the last step's outputs (`X_*` slots). `QuadrotorDynamics` holds them and keeps
the public API; `mock_autopilot.plant` calls the kernel directly from its compiled step.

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

from offboard.frames import GRAVITY_M_S2, euler_to_quat, quat_multiply_tuple
from offboard.jit import njit

from .settings import SimVehicleSettings

Vec3f = tuple[float, float, float]
Vec4f = tuple[float, float, float, float]

# parameter slots (QuadrotorDynamics.params)
P_MASS_KG = 0
P_INERTIA_KG_M2 = 1        # 3: principal inertia x, y, z
P_ROTOR_X_M = 4
P_ROTOR_Y_M = 5
P_YAW_MOMENT_M = 6         # yaw torque per rotor thrust
P_TMAX_N = 7               # max thrust per rotor
P_DRAG_N_S_M = 8           # 3: linear drag, body axes
P_ANGULAR_DRAG_N_M_S = 11  # 3: rotational damping, body axes
P_TAU_UP_S = 14            # motor time constant, spinning up
P_TAU_DOWN_S = 15          # motor time constant, spinning down
P_GROUND_Z_NED_M = 16
N_P = 17

# state slots (QuadrotorDynamics.x): state, then outputs of the last step, then the motor-lag cache
X_T_S = 0
X_POS_NED_M = 1            # 3
X_VEL_NED_M_S = 4          # 3
X_QUAT = 7                 # 4: w, x, y, z (FRD -> NED)
X_RATES_FRD_RAD_S = 11     # 3
X_ROTOR_THRUST_N = 14      # 4: PX4 motor order
X_ON_GROUND = 18           # 1.0 resting on the ground, else 0.0
X_ACC_NED_M_S2 = 19        # 3: kinematic acceleration over the last step (gravity included)
X_ANG_ACC_FRD_RAD_S2 = 22  # 3
X_THRUST_N = 25            # rotor thrust sum of the last step
X_TORQUE_FRD_N_M = 26      # 3: rotor torque of the last step
X_DRAG_NED_N = 29          # 3: drag force of the last step
X_DAMPING_FRD_N_M = 32     # 3: rotational damping torque of the last step
X_LAG_DT_S = 35            # dt the lag factors below are for (-1: none yet)
X_LAG_UP = 36
X_LAG_DOWN = 37
N_X = 38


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


@njit
def _lag_factor(dt_s: float, tau_s: float) -> float:
    """Fraction of the way a first-order lag moves to its target in dt (exact discretization)."""
    return 1.0 if tau_s <= 0.0 else 1.0 - math.exp(-dt_s / tau_s)


@njit
def rigid_body_step(p: np.ndarray, x: np.ndarray, dt_s: float, motor_cmd: Vec4f, force_ext_ned_n: Vec3f,
                    torque_ext_frd_n_m: Vec3f, wind_ned_m_s: Vec3f) -> None:
    """Advance state x (X_* slots) by dt_s with parameters p (P_* slots): motor commands in [0, 1] (PX4 order;
    NaN = 0), external force (N, NED), external torque (N m, FRD), wind velocity (m/s, NED). dt_s <= 0: no-op."""
    dt = dt_s
    if dt <= 0.0:
        return
    if dt != x[X_LAG_DT_S]:
        x[X_LAG_DT_S] = dt
        x[X_LAG_UP] = _lag_factor(dt, p[P_TAU_UP_S])
        x[X_LAG_DOWN] = _lag_factor(dt, p[P_TAU_DOWN_S])
    tmax = p[P_TMAX_N]
    up, down = x[X_LAG_UP], x[X_LAG_DOWN]

    # motors: first-order lag to cmd * Tmax
    c1, c2, c3, c4 = motor_cmd
    t1, t2, t3, t4 = x[X_ROTOR_THRUST_N], x[X_ROTOR_THRUST_N + 1], x[X_ROTOR_THRUST_N + 2], x[X_ROTOR_THRUST_N + 3]
    g1 = (c1 if c1 < 1.0 else 1.0) * tmax if c1 > 0.0 else 0.0   # NaN -> 0
    g2 = (c2 if c2 < 1.0 else 1.0) * tmax if c2 > 0.0 else 0.0
    g3 = (c3 if c3 < 1.0 else 1.0) * tmax if c3 > 0.0 else 0.0
    g4 = (c4 if c4 < 1.0 else 1.0) * tmax if c4 > 0.0 else 0.0
    t1 += (g1 - t1) * (up if g1 > t1 else down)
    t2 += (g2 - t2) * (up if g2 > t2 else down)
    t3 += (g3 - t3) * (up if g3 > t3 else down)
    t4 += (g4 - t4) * (up if g4 > t4 else down)
    x[X_ROTOR_THRUST_N], x[X_ROTOR_THRUST_N + 1], x[X_ROTOR_THRUST_N + 2], x[X_ROTOR_THRUST_N + 3] = t1, t2, t3, t4

    thrust = t1 + t2 + t3 + t4
    rx, ry, km = p[P_ROTOR_X_M], p[P_ROTOR_Y_M], p[P_YAW_MOMENT_M]
    tau_x = ry * (-t1 + t2 + t3 - t4)
    tau_y = rx * (t1 - t2 + t3 - t4)
    tau_z = km * (t1 + t2 - t3 - t4)
    x[X_THRUST_N] = thrust
    x[X_TORQUE_FRD_N_M], x[X_TORQUE_FRD_N_M + 1], x[X_TORQUE_FRD_N_M + 2] = tau_x, tau_y, tau_z

    # rotation matrix FRD -> NED
    qw, qx, qy, qz = x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3]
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
    vx, vy, vz = x[X_VEL_NED_M_S], x[X_VEL_NED_M_S + 1], x[X_VEL_NED_M_S + 2]
    air_x = vx - wind_ned_m_s[0]
    air_y = vy - wind_ned_m_s[1]
    air_z = vz - wind_ned_m_s[2]
    fbx = -p[P_DRAG_N_S_M] * (r00 * air_x + r10 * air_y + r20 * air_z)
    fby = -p[P_DRAG_N_S_M + 1] * (r01 * air_x + r11 * air_y + r21 * air_z)
    fbz = -p[P_DRAG_N_S_M + 2] * (r02 * air_x + r12 * air_y + r22 * air_z)
    x[X_DRAG_NED_N] = r00 * fbx + r01 * fby + r02 * fbz
    x[X_DRAG_NED_N + 1] = r10 * fbx + r11 * fby + r12 * fbz
    x[X_DRAG_NED_N + 2] = r20 * fbx + r21 * fby + r22 * fbz
    fbz -= thrust
    m = p[P_MASS_KG]
    fnx = r00 * fbx + r01 * fby + r02 * fbz + force_ext_ned_n[0]
    fny = r10 * fbx + r11 * fby + r12 * fbz + force_ext_ned_n[1]
    fnz = r20 * fbx + r21 * fby + r22 * fbz + force_ext_ned_n[2] + m * GRAVITY_M_S2
    acc_x, acc_y, acc_z = fnx / m, fny / m, fnz / m

    # Euler's equations: J w' = tau - w x J w
    wx, wy, wz = x[X_RATES_FRD_RAD_S], x[X_RATES_FRD_RAD_S + 1], x[X_RATES_FRD_RAD_S + 2]
    jx, jy, jz = p[P_INERTIA_KG_M2], p[P_INERTIA_KG_M2 + 1], p[P_INERTIA_KG_M2 + 2]
    kx = -p[P_ANGULAR_DRAG_N_M_S] * wx
    ky = -p[P_ANGULAR_DRAG_N_M_S + 1] * wy
    kz = -p[P_ANGULAR_DRAG_N_M_S + 2] * wz
    x[X_DAMPING_FRD_N_M], x[X_DAMPING_FRD_N_M + 1], x[X_DAMPING_FRD_N_M + 2] = kx, ky, kz
    mx = tau_x + torque_ext_frd_n_m[0] + kx - (jz - jy) * wy * wz
    my = tau_y + torque_ext_frd_n_m[1] + ky - (jx - jz) * wz * wx
    mz = tau_z + torque_ext_frd_n_m[2] + kz - (jy - jx) * wx * wy
    dwx, dwy, dwz = mx / jx, my / jy, mz / jz

    ground = p[P_GROUND_Z_NED_M]
    if x[X_ON_GROUND] != 0.0 and acc_z >= 0.0:
        # resting: the ground carries the weight; no motion until thrust exceeds it
        _stop(x, dt, vx, vy, vz, wx, wy, wz)
        x[X_POS_NED_M + 2] = ground
        x[X_T_S] += dt
        return

    # translation
    nvx = vx + acc_x * dt
    nvy = vy + acc_y * dt
    nvz = vz + acc_z * dt
    px = x[X_POS_NED_M] + (vx + 0.5 * acc_x * dt) * dt
    py = x[X_POS_NED_M + 1] + (vy + 0.5 * acc_y * dt) * dt
    pz = x[X_POS_NED_M + 2] + (vz + 0.5 * acc_z * dt) * dt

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
    nqw, nqx, nqy, nqz = quat_multiply_tuple((qw, qx, qy, qz), (ew, ex, ey, ez))
    n = 1.0 / math.sqrt(nqw * nqw + nqx * nqx + nqy * nqy + nqz * nqz)
    x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3] = nqw * n, nqx * n, nqy * n, nqz * n

    if pz >= ground and nvz >= 0.0:
        # touch down (or stay down): inelastic contact, no tunnelling
        x[X_ON_GROUND] = 1.0
        _stop(x, dt, vx, vy, vz, wx, wy, wz)
        x[X_POS_NED_M], x[X_POS_NED_M + 1], x[X_POS_NED_M + 2] = px, py, ground
    else:
        x[X_ON_GROUND] = 0.0
        x[X_ACC_NED_M_S2], x[X_ACC_NED_M_S2 + 1], x[X_ACC_NED_M_S2 + 2] = acc_x, acc_y, acc_z
        x[X_VEL_NED_M_S], x[X_VEL_NED_M_S + 1], x[X_VEL_NED_M_S + 2] = nvx, nvy, nvz
        x[X_ANG_ACC_FRD_RAD_S2], x[X_ANG_ACC_FRD_RAD_S2 + 1], x[X_ANG_ACC_FRD_RAD_S2 + 2] = dwx, dwy, dwz
        x[X_RATES_FRD_RAD_S], x[X_RATES_FRD_RAD_S + 1], x[X_RATES_FRD_RAD_S + 2] = nwx, nwy, nwz
        x[X_POS_NED_M], x[X_POS_NED_M + 1], x[X_POS_NED_M + 2] = px, py, pz
    x[X_T_S] += dt


@njit
def _stop(x: np.ndarray, dt_s: float, vx: float, vy: float, vz: float, wx: float, wy: float, wz: float) -> None:
    """Ground contact: velocities and rates to zero within the step (the accelerations say so)."""
    x[X_ACC_NED_M_S2], x[X_ACC_NED_M_S2 + 1], x[X_ACC_NED_M_S2 + 2] = -vx / dt_s, -vy / dt_s, -vz / dt_s
    x[X_VEL_NED_M_S], x[X_VEL_NED_M_S + 1], x[X_VEL_NED_M_S + 2] = 0.0, 0.0, 0.0
    x[X_ANG_ACC_FRD_RAD_S2], x[X_ANG_ACC_FRD_RAD_S2 + 1], x[X_ANG_ACC_FRD_RAD_S2 + 2] = (-wx / dt_s, -wy / dt_s,
                                                                                         -wz / dt_s)
    x[X_RATES_FRD_RAD_S], x[X_RATES_FRD_RAD_S + 1], x[X_RATES_FRD_RAD_S + 2] = 0.0, 0.0, 0.0


def float3(v: Sequence[float]) -> Vec3f:
    """3 numbers as a tuple of Python floats (the kernels' argument type: one compiled signature)."""
    return (float(v[0]), float(v[1]), float(v[2]))


def float4(v: Sequence[float]) -> Vec4f:
    """4 numbers as a tuple of Python floats."""
    return (float(v[0]), float(v[1]), float(v[2]), float(v[3]))


class QuadrotorDynamics:
    """Quadrotor rigid body driven by 4 normalized motor commands; `params` and `x` are the kernel's vectors."""

    def __init__(self, vehicle: SimVehicleSettings, position_ned_m: Sequence[float] = (0.0, 0.0, 0.0),
                 yaw_rad: float = 0.0, ground_z_ned_m: float = 0.0) -> None:
        self.vehicle = vehicle
        p = np.zeros(N_P)
        p[P_MASS_KG] = vehicle.mass_kg
        p[P_INERTIA_KG_M2:P_INERTIA_KG_M2 + 3] = float3(vehicle.inertia_kg_m2)
        p[P_ROTOR_X_M] = vehicle.rotor_x_m
        p[P_ROTOR_Y_M] = vehicle.rotor_y_m
        p[P_YAW_MOMENT_M] = vehicle.yaw_moment_per_thrust_m
        p[P_TMAX_N] = vehicle.max_thrust_per_rotor_n
        p[P_DRAG_N_S_M:P_DRAG_N_S_M + 3] = float3(vehicle.drag_n_s_m)
        p[P_ANGULAR_DRAG_N_M_S:P_ANGULAR_DRAG_N_M_S + 3] = float3(vehicle.angular_drag_n_m_s)
        p[P_TAU_UP_S] = vehicle.motor_time_constant_up_s
        p[P_TAU_DOWN_S] = vehicle.motor_time_constant_down_s
        p[P_GROUND_Z_NED_M] = ground_z_ned_m
        self.params = p
        self.x = np.zeros(N_X)
        self.x[X_LAG_DT_S] = -1.0
        self.reset(position_ned_m, yaw_rad)

    # --- state ---------------------------------------------------------------------------------------------------

    def reset(self, position_ned_m: Sequence[float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0,
              quaternion: Sequence[float] | None = None, velocity_ned_m_s: Sequence[float] = (0.0, 0.0, 0.0),
              rates_frd_rad_s: Sequence[float] = (0.0, 0.0, 0.0), motor_thrust_n: Sequence[float] | None = None,
              t_s: float = 0.0) -> None:
        """Place the vehicle: at rest, level with heading yaw_rad, unless quaternion etc. are given."""
        x = self.x
        lag = x[X_LAG_DT_S:X_LAG_DOWN + 1].copy()
        x[:] = 0.0
        x[X_LAG_DT_S:X_LAG_DOWN + 1] = lag
        x[X_T_S] = float(t_s)
        x[X_POS_NED_M:X_POS_NED_M + 3] = float3(position_ned_m)
        x[X_VEL_NED_M_S:X_VEL_NED_M_S + 3] = float3(velocity_ned_m_s)
        q = euler_to_quat(0.0, 0.0, float(yaw_rad)) if quaternion is None else np.asarray(quaternion, float)
        n = math.sqrt(float(q @ q))
        x[X_QUAT:X_QUAT + 4] = [float(v) / n for v in q]
        x[X_RATES_FRD_RAD_S:X_RATES_FRD_RAD_S + 3] = float3(rates_frd_rad_s)
        tmax = float(self.params[P_TMAX_N])
        thrusts = (0.0, 0.0, 0.0, 0.0) if motor_thrust_n is None else motor_thrust_n
        x[X_ROTOR_THRUST_N:X_ROTOR_THRUST_N + 4] = [min(max(float(v), 0.0), tmax) for v in thrusts]
        t1, t2, t3, t4 = x[X_ROTOR_THRUST_N:X_ROTOR_THRUST_N + 4].tolist()
        x[X_THRUST_N] = t1 + t2 + t3 + t4
        ground = self.ground_z_ned_m
        if x[X_POS_NED_M + 2] >= ground:
            x[X_ON_GROUND] = 1.0
            x[X_POS_NED_M + 2] = ground
            x[X_VEL_NED_M_S:X_VEL_NED_M_S + 3] = 0.0

    @property
    def ground_z_ned_m(self) -> float:
        return float(self.params[P_GROUND_Z_NED_M])

    @ground_z_ned_m.setter
    def ground_z_ned_m(self, z_ned_m: float) -> None:
        self.params[P_GROUND_Z_NED_M] = float(z_ned_m)

    @property
    def t_s(self) -> float:
        return float(self.x[X_T_S])

    @property
    def on_ground(self) -> bool:
        return bool(self.x[X_ON_GROUND] != 0.0)

    @property
    def applied_thrust_n(self) -> float:
        """Rotor thrust sum (N) of the last step, after motor lag and limits."""
        return float(self.x[X_THRUST_N])

    @property
    def state(self) -> RigidBodyState:
        x = self.x
        return RigidBodyState(
            t_s=float(x[X_T_S]),
            position_ned_m=x[X_POS_NED_M:X_POS_NED_M + 3].copy(),
            velocity_ned_m_s=x[X_VEL_NED_M_S:X_VEL_NED_M_S + 3].copy(),
            quaternion=x[X_QUAT:X_QUAT + 4].copy(),
            rates_frd_rad_s=x[X_RATES_FRD_RAD_S:X_RATES_FRD_RAD_S + 3].copy(),
            acceleration_ned_m_s2=x[X_ACC_NED_M_S2:X_ACC_NED_M_S2 + 3].copy(),
            angular_acceleration_frd_rad_s2=x[X_ANG_ACC_FRD_RAD_S2:X_ANG_ACC_FRD_RAD_S2 + 3].copy(),
            motor_thrust_n=x[X_ROTOR_THRUST_N:X_ROTOR_THRUST_N + 4].copy(),
            on_ground=self.on_ground,
        )

    @property
    def applied_torque_frd_n_m(self) -> np.ndarray:
        """Rotor-produced torque (N m, FRD) of the last step, after motor lag and limits."""
        return self.x[X_TORQUE_FRD_N_M:X_TORQUE_FRD_N_M + 3].copy()

    @property
    def drag_force_ned_n(self) -> np.ndarray:
        """Aerodynamic drag force (N, NED) of the last step, from the air-relative velocity."""
        return self.x[X_DRAG_NED_N:X_DRAG_NED_N + 3].copy()

    @property
    def damping_torque_frd_n_m(self) -> np.ndarray:
        """Rotational damping torque (N m, FRD) of the last step."""
        return self.x[X_DAMPING_FRD_N_M:X_DAMPING_FRD_N_M + 3].copy()

    # cheap scalar views (Python floats)
    @property
    def quaternion_tuple(self) -> Vec4f:
        return tuple(self.x[X_QUAT:X_QUAT + 4].tolist())

    @property
    def rates_tuple(self) -> Vec3f:
        return tuple(self.x[X_RATES_FRD_RAD_S:X_RATES_FRD_RAD_S + 3].tolist())

    @property
    def position_tuple(self) -> Vec3f:
        return tuple(self.x[X_POS_NED_M:X_POS_NED_M + 3].tolist())

    @property
    def velocity_tuple(self) -> Vec3f:
        return tuple(self.x[X_VEL_NED_M_S:X_VEL_NED_M_S + 3].tolist())

    # --- integration ---------------------------------------------------------------------------------------------

    def step(self, dt_s: float, motor_cmd: Sequence[float],
             force_ext_ned_n: Sequence[float] = (0.0, 0.0, 0.0),
             torque_ext_frd_n_m: Sequence[float] = (0.0, 0.0, 0.0),
             wind_ned_m_s: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Advance dt_s seconds with motor commands in [0, 1] (PX4 order), external force (N, NED),
        external torque (N m, FRD) and wind velocity (m/s, NED)."""
        rigid_body_step(self.params, self.x, float(dt_s), float4(motor_cmd), float3(force_ext_ned_n),
                        float3(torque_ext_frd_n_m), float3(wind_ned_m_s))
