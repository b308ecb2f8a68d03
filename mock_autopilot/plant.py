"""The mock's whole simulated vehicle: rigid body + disturbances + PX4-like inner loops at the physics rate.

One setpoint is active at a time (the last one set): attitude, body rates, normalized torque, position/velocity/
acceleration, or motors off (disarmed). `step()` advances one physics_dt_s (inner loops run every step).
Normalized thrust is PX4's collective thrust 0..1 (t * 4 Tmax newtons). World NED, body FRD, SI units.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from offboard.frames import euler_to_quat
from offboard.settings import VehicleSettings

from .control import AttitudeController, Mixer, PositionController, RateController
from .disturbance import Disturbances
from .dynamics import QuadrotorDynamics, RigidBodyState

_ZERO = (0.0, 0.0, 0.0)
_MOTORS_OFF = (0.0, 0.0, 0.0, 0.0)


def _yaw_of(q: Sequence[float]) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class Plant:
    """Simulated quadrotor with PX4-like attitude/rate/position loops and mixer."""

    MODES = ("off", "attitude", "rates", "torque", "position")

    def __init__(self, vehicle: VehicleSettings, disturbances: Disturbances | None = None,
                 position_ned_m: Sequence[float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0,
                 physics_dt_s: float = 0.001) -> None:
        if not physics_dt_s > 0.0:
            raise ValueError(f"physics_dt_s: {physics_dt_s!r} must be > 0")
        self.vehicle = vehicle
        self.disturbances = disturbances if disturbances is not None and not disturbances.is_zero else None
        self.physics_dt_s = float(physics_dt_s)
        self.dynamics = QuadrotorDynamics(vehicle, position_ned_m, yaw_rad)
        self.attitude_controller = AttitudeController(vehicle.inner_loop)
        self.rate_controller = RateController(vehicle.inner_loop, vehicle.inertia_kg_m2)
        self.mixer = Mixer(vehicle)
        self.position_controller = PositionController(vehicle)
        self._thrust_full_n = vehicle.max_total_thrust_n
        self._tau_scale = tuple(float(v) for v in vehicle.max_torque_frd_n_m)
        self._steps = 0
        self._yaw_held = False
        self._ext_force: tuple = _ZERO
        self._ext_torque: tuple = _ZERO
        self._wind: tuple = _ZERO
        self.last_motor_cmd: tuple = _MOTORS_OFF
        self.last_thrust_n = 0.0
        self._last_torque: tuple = _ZERO
        self.set_motors_off()

    # --- setpoints -------------------------------------------------------------------------------------------------

    @property
    def mode(self) -> str:
        return self._mode

    def set_motors_off(self) -> None:
        """Disarmed: motors at zero, loops reset."""
        self._mode = "off"
        self.rate_controller.reset()
        self.position_controller.reset()

    def set_attitude_target(self, q_frd_to_ned: Sequence[float], thrust_norm: float,
                            body_rates_ff_frd: Sequence[float] | None = None) -> None:
        """Attitude (quaternion [w, x, y, z], FRD -> NED), normalized collective thrust, optional body-rate
        feed-forward (rad/s, FRD)."""
        self._enter("attitude")
        q = [float(v) for v in q_frd_to_ned]
        n = math.sqrt(sum(v * v for v in q))
        if not n > 0.0 or not math.isfinite(n):
            raise ValueError("q_frd_to_ned: zero or non-finite quaternion")
        self._q_sp = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
        self._thrust_norm = _clip01(thrust_norm)
        self._rates_ff = None if body_rates_ff_frd is None else tuple(float(v) for v in body_rates_ff_frd)

    def set_rates_target(self, rates_frd_rad_s: Sequence[float], thrust_norm: float) -> None:
        """Body rates (rad/s, FRD) and normalized collective thrust."""
        self._enter("rates")
        self._rates_sp = tuple(float(v) for v in rates_frd_rad_s)
        self._thrust_norm = _clip01(thrust_norm)

    def set_torque_target(self, torque_norm_frd: Sequence[float], thrust_norm: float) -> None:
        """Normalized body torque (each -1..1, times vehicle.max_torque_frd_n_m) and normalized thrust."""
        self._enter("torque")
        self._torque_sp = tuple(max(-1.0, min(1.0, float(v))) * s
                                for v, s in zip(torque_norm_frd, self._tau_scale))
        self._thrust_norm = _clip01(thrust_norm)

    def set_position_target(self, position_ned_m: Sequence[float | None] | None = None,
                            velocity_ned_m_s: Sequence[float | None] | None = None,
                            acceleration_ned_m_s2: Sequence[float | None] | None = None,
                            yaw_rad: float | None = None) -> None:
        """Position (m), velocity (m/s), acceleration (m/s^2) setpoints NED, None (whole or per axis) = not
        controlled; yaw None holds the heading of the first such call (repeated calls keep holding it)."""
        was_position = self._mode == "position"
        self._enter("position")
        self._pos_sp = None if position_ned_m is None else tuple(position_ned_m)
        self._vel_sp = None if velocity_ned_m_s is None else tuple(velocity_ned_m_s)
        self._acc_sp = None if acceleration_ned_m_s2 is None else tuple(acceleration_ned_m_s2)
        if yaw_rad is not None:
            self._yaw_sp = float(yaw_rad)
            self._yaw_held = False
        elif not (was_position and self._yaw_held):
            self._yaw_sp = _yaw_of(self.dynamics.quaternion_tuple)   # hold the heading from now on
            self._yaw_held = True

    def _enter(self, mode: str) -> None:
        if mode != self._mode:
            if self._mode in ("off", "torque"):
                self.rate_controller.reset()
            if mode == "position":
                self.position_controller.reset()
            self._mode = mode

    # --- simulation ------------------------------------------------------------------------------------------------

    def step(self) -> None:
        """Advance one physics step: disturbances, inner loops, mixer, rigid body."""
        dt = self.physics_dt_s
        dyn = self.dynamics
        t = dyn.t_s
        if self.disturbances is not None:
            self._ext_force, self._ext_torque, self._wind = self.disturbances.update(t, dyn.position_tuple)
        mode = self._mode
        if mode == "off":
            cmd = _MOTORS_OFF
            self.last_thrust_n = 0.0
            self._last_torque = _ZERO
        else:
            rates = dyn.rates_tuple
            if mode == "torque":
                torque = self._torque_sp
            else:
                thrust_norm = None
                if mode == "position":
                    q_sp, thrust_norm = self.position_controller.update(
                        dt, dyn.position_tuple, dyn.velocity_tuple, self._yaw_sp,
                        self._pos_sp, self._vel_sp, self._acc_sp)
                    self._thrust_norm = thrust_norm
                    rates_sp = self.attitude_controller.update(dyn.quaternion_tuple, q_sp)
                elif mode == "attitude":
                    rates_sp = self.attitude_controller.update(dyn.quaternion_tuple, self._q_sp, 0.0,
                                                               self._rates_ff)
                else:
                    rates_sp = self._rates_sp
                landed = dyn.on_ground
                if landed:
                    self.rate_controller.reset()   # PX4 keeps the integrators at zero while landed
                    if mode == "position":
                        self.position_controller.reset_integral_z()
                torque = self.rate_controller.update(rates, rates_sp, dt, update_integral=not landed)
            cmd, self.last_thrust_n, self._last_torque = self.mixer.mix(self._thrust_norm * self._thrust_full_n,
                                                                        torque)
            if mode != "torque":
                self.rate_controller.set_saturation(self.mixer.saturation_positive, self.mixer.saturation_negative)
        self.last_motor_cmd = cmd
        dyn.step(dt, cmd, self._ext_force, self._ext_torque, self._wind)
        self._steps += 1

    def run(self, duration_s: float) -> None:
        """Step for duration_s (whole physics steps)."""
        for _ in range(int(round(duration_s / self.physics_dt_s))):
            self.step()

    # --- outputs ---------------------------------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self.dynamics.t_s

    @property
    def state(self) -> RigidBodyState:
        return self.dynamics.state

    @property
    def last_torque_frd_n_m(self) -> np.ndarray:
        """Torque (N m, FRD) the inner loop asked of the mixer, as allocated after saturation."""
        return np.array(self._last_torque)

    @property
    def wind_ned_m_s(self) -> np.ndarray:
        return np.array(self._wind)

    @property
    def external_force_ned_n(self) -> np.ndarray:
        return np.array(self._ext_force)

    @property
    def external_torque_frd_n_m(self) -> np.ndarray:
        return np.array(self._ext_torque)

    @property
    def disturbance_force_ned_n(self) -> np.ndarray:
        """True disturbance force (N, NED) of the last step: injected external force + aerodynamic drag
        (air-relative, so it includes the wind) — everything beyond thrust and gravity."""
        return np.array(self._ext_force) + self.dynamics.drag_force_ned_n

    @property
    def disturbance_torque_frd_n_m(self) -> np.ndarray:
        """True disturbance torque (N m, FRD) of the last step: injected external torque + rotational damping."""
        return np.array(self._ext_torque) + self.dynamics.damping_torque_frd_n_m


def _clip01(v: float) -> float:
    v = float(v)
    return 0.0 if not v > 0.0 else (1.0 if v > 1.0 else v)


def level_quaternion(yaw_rad: float = 0.0) -> np.ndarray:
    """Level attitude with heading yaw_rad (FRD -> NED)."""
    return euler_to_quat(0.0, 0.0, yaw_rad)
