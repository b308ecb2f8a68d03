"""The mock's commander: arming, pre-arm checks, flight modes, offboard intake, failsafes, landed state, params.

Pure logic: no sockets, no clocks. The caller (server.py) passes simulated time `t_s` (s) to every call, feeds
validated setpoints, and calls `tick(t_s)` regularly (every 10 ms of simulated time); the commander drives the
`Plant` through its setpoint methods and queues STATUSTEXT lines in `outbox` (severity, text).

Behaviour, as PX4 (ArduPilot differences noted):
- Arming: refused (PX4 TEMPORARILY_REJECTED, ArduPilot FAILED) with a STATUSTEXT reason when a pre-arm check
  fails (`prearm_fail` option / MOCK_PREARM_FAIL param, battery below 10 %, or OFFBOARD without setpoints);
  param2 = 21196 (PX4) or 2989 (ArduPilot) forces it. Disarming in the air is refused unless forced (21196).
- Auto-disarm: COM_DISARM_LAND s after landing, COM_DISARM_PRFLT s after arming without taking off (<= 0 off).
- OFFBOARD (PX4): entry is refused unless a setpoint arrived within the last min(0.5 s, COM_OF_LOSS_T) (a > 2 Hz
  stream); in OFFBOARD, no setpoint for COM_OF_LOSS_T -> failsafe: Hold at once, then after COM_FAIL_ACT_T the
  COM_OBL_RC_ACT action (0 Position, 1 Altitude, 2 Manual: no RC in the mock, so Land as PX4 falls back;
  3 Return; 4 Land; 5 Hold; 6 Terminate; 7 Disarm). A mode switch by the user ends the failsafe.
- GUIDED / GUIDED_NOGPS (ArduPilot): SET_ATTITUDE_TARGET accepted only here; its thrust is a climb rate
  (0.5 = hold, 1 = WPNAV_SPEED_UP, 0 = -WPNAV_SPEED_DN) unless GUID_OPTIONS bit 3 (8) makes it thrust; no
  attitude target for GUID_TIMEOUT s -> level attitude, zero climb rate.
- Hold / Position / Manual / Altitude (no RC: centred sticks) hold the position captured at entry; Takeoff climbs
  at MPC_TKO_SPEED to the takeoff altitude then switches to Hold; Land descends at MPC_LAND_SPEED; RTL flies home
  at the current altitude and lands. All of these are flown by the Plant's PX4-like position controller.
- Landed state (EXTENDED_SYS_STATE): ON_GROUND once the plant has been on the ground for 0.2 s, TAKEOFF /
  LANDING in those modes, IN_AIR otherwise.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Sequence

from pymavlink.dialects.v20 import common as mav

from offboard.frames import GRAVITY_M_S2

from .personality import Mode, Personality

TICK_S = 0.01                 # commander period in simulated time
FORCE_MAGIC_PX4 = 21196
FORCE_ARM_MAGIC_AP = 2989
LANDED_HYSTERESIS_S = 0.2
STREAM_MAX_GAP_S = 0.5        # "> 2 Hz" setpoint stream
BATTERY_MIN_ARM = 0.10

SEV_EMERGENCY, SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 0, 2, 4, 5, 6

# --- parameters ---------------------------------------------------------------------------------------------------

REAL32, INT32 = mav.MAV_PARAM_TYPE_REAL32, mav.MAV_PARAM_TYPE_INT32


@dataclass
class Param:
    name: str
    value: float
    type: int            # MAV_PARAM_TYPE_REAL32 | INT32
    min: float
    max: float
    visible: bool = True  # listed / readable over MAVLink in this personality
    description: str = ""


def _px4_params(hover_thrust: float) -> list[Param]:
    return [
        Param("COM_OF_LOSS_T", 1.0, REAL32, 0.0, 60.0, description="offboard loss timeout, s"),
        Param("COM_OBL_RC_ACT", 0, INT32, 0, 7, description="offboard loss action (0 Pos,1 Alt,2 Man,3 RTL,4 Land,"
                                                           "5 Hold,6 Term,7 Disarm)"),
        Param("COM_FAIL_ACT_T", 5.0, REAL32, 0.0, 25.0, description="Hold before the failsafe action, s"),
        Param("COM_DISARM_LAND", 2.0, REAL32, -1.0, 20.0, description="auto-disarm after landing, s (<=0 off)"),
        Param("COM_DISARM_PRFLT", 10.0, REAL32, -1.0, 20.0, description="auto-disarm without takeoff, s"),
        Param("MPC_THR_HOVER", round(hover_thrust, 4), REAL32, 0.1, 0.8, description="hover thrust, normalized"),
        Param("MPC_THR_MIN", 0.12, REAL32, 0.05, 0.5, description="minimum collective thrust, normalized"),
        Param("LNDMC_LOW_T_THR", 0.3, REAL32, 0.1, 0.9, description="land detector: low thrust = MPC_THR_MIN + "
              "this * (MPC_THR_HOVER - MPC_THR_MIN)"),
        Param("MIS_TAKEOFF_ALT", 2.5, REAL32, 0.0, 100.0, description="takeoff altitude above home, m"),
        Param("MPC_TKO_SPEED", 1.5, REAL32, 0.1, 5.0, description="takeoff climb speed, m/s"),
        Param("MPC_LAND_SPEED", 0.7, REAL32, 0.1, 3.0, description="landing descent speed, m/s"),
        Param("MAV_SYS_ID", 1, INT32, 1, 250, description="MAVLink system id"),
        Param("MOCK_PREARM_FAIL", 0, INT32, 0, 1, description="mock only: 1 makes the pre-arm check fail"),
    ]


def _ap_params(hover_thrust: float) -> list[Param]:
    return [
        Param("MOT_THST_HOVER", round(hover_thrust, 4), REAL32, 0.125, 0.6875, description="hover throttle"),
        Param("GUID_OPTIONS", 0, INT32, 0, 4095, description="bit 3 (8): SET_ATTITUDE_TARGET thrust is thrust"),
        Param("GUID_TIMEOUT", 3.0, REAL32, 0.1, 5.0, description="guided attitude/velocity target timeout, s"),
        Param("WPNAV_SPEED_UP", 250.0, REAL32, 10.0, 1000.0, description="climb rate at thrust 1, cm/s"),
        Param("WPNAV_SPEED_DN", 150.0, REAL32, 10.0, 500.0, description="descent rate at thrust 0, cm/s"),
        Param("LAND_SPEED", 50.0, REAL32, 30.0, 200.0, description="final landing speed, cm/s"),
        Param("SYSID_THISMAV", 1, INT32, 1, 255, description="MAVLink system id"),
        Param("MOCK_PREARM_FAIL", 0, INT32, 0, 1, description="mock only: 1 makes the pre-arm check fail"),
    ]


class ParamTable:
    """Named parameters with PX4 (bytewise INT32) or ArduPilot (cast) wire encoding."""

    def __init__(self, params: Sequence[Param], bytewise: bool) -> None:
        self._by_name = {p.name: p for p in params}
        self.bytewise = bytewise
        self.visible = [p for p in params if p.visible]

    def __getitem__(self, name: str) -> float:
        return self._by_name[name].value

    def get(self, name: str) -> Param | None:
        p = self._by_name.get(name)
        return p if p is not None and p.visible else None

    def index(self, p: Param) -> int:
        return self.visible.index(p)

    def wire_value(self, p: Param) -> float:
        """The float PARAM_VALUE carries."""
        if p.type == INT32 and self.bytewise:
            return struct.unpack("<f", struct.pack("<i", int(p.value)))[0]
        return float(p.value)

    def decode(self, p: Param, wire: float, wire_type: int) -> float | None:
        """PARAM_SET value -> parameter value, None if invalid (NaN, out of range)."""
        if p.type == INT32:
            candidates = []
            if self.bytewise:
                candidates.append(float(struct.unpack("<i", struct.pack("<f", wire))[0]))
            if math.isfinite(wire) and float(wire).is_integer():
                candidates.append(float(wire))   # tolerate C-cast encoders (e.g. plain pymavlink)
            for v in candidates:
                if p.min <= v <= p.max:
                    return int(v)
            return None
        if not math.isfinite(wire) or not (p.min <= wire <= p.max):
            return None
        return float(wire)

    def set(self, name: str, value: float) -> None:
        self._by_name[name].value = value


# --- setpoints ----------------------------------------------------------------------------------------------------

@dataclass(slots=True)            # not frozen: a frozen dataclass costs 3 us to make, this 0.9 (one per setpoint)
class Setpoint:
    """A validated external setpoint (units SI, NED / FRD). kind: attitude | rates | torque | position."""
    kind: str
    thrust: float = 0.0
    q: tuple | None = None                 # [w, x, y, z] FRD -> NED
    rates_ff: tuple | None = None          # attitude: body-rate feed-forward (rad/s, FRD)
    rates: tuple | None = None             # rates: body rates (rad/s, FRD)
    torque: tuple | None = None            # torque: normalized -1..1 (FRD)
    position: tuple | None = None          # position: per axis None = not controlled
    velocity: tuple | None = None
    acceleration: tuple | None = None
    yaw: float | None = None


# --- battery ------------------------------------------------------------------------------------------------------

class Battery:
    """A simple 4S LiPo: current grows with total rotor thrust; voltage sags with load and charge used."""

    def __init__(self, capacity_mah: float = 5000.0, cells: int = 4) -> None:
        self.capacity_mah = capacity_mah
        self.cells = cells
        self.used_mah = 0.0
        self.current_a = 0.0

    def update(self, dt_s: float, thrust_fraction: float) -> None:
        self.current_a = 0.4 + 45.0 * max(0.0, thrust_fraction) ** 1.5
        self.used_mah += self.current_a * dt_s / 3.6

    @property
    def remaining(self) -> float:
        return max(0.0, 1.0 - self.used_mah / self.capacity_mah)

    @property
    def voltage_v(self) -> float:
        return self.cells * (3.5 + 0.7 * self.remaining) - 0.01 * self.current_a


# --- commander ----------------------------------------------------------------------------------------------------

class Commander:
    """Modes, arming and failsafes of one simulated vehicle; drives `plant` (mock_autopilot.plant.Plant)."""

    def __init__(self, plant, personality: Personality, prearm_fail: str | None = None,
                 home_yaw_rad: float = 0.0) -> None:
        self.plant = plant
        self.p = personality
        self.px4 = personality.name == "px4"
        v = plant.vehicle
        hover = v.hover_thrust if v.hover_thrust_param is None else v.hover_thrust_param   # what PX4 reports
        params = _px4_params(hover)
        if not self.px4:
            for prm in params:
                prm.visible = False
            params = [q for q in params if q.name != "MOCK_PREARM_FAIL"] + _ap_params(hover)
        self.params = ParamTable(params, personality.int_params_bytewise)
        self.prearm_fail_reason = prearm_fail
        if prearm_fail:
            self.params.set("MOCK_PREARM_FAIL", 1)
        self.battery = Battery()
        self.mode: Mode = personality.initial_mode
        self.armed = False
        self.landed_state = mav.MAV_LANDED_STATE_ON_GROUND
        self.failsafe: str | None = None
        self.outbox: list[tuple[int, str]] = []
        self.events: list[tuple[float, str]] = []   # (t_s, text) of every STATUSTEXT, for tests and logs
        self._t = 0.0
        self._last_sp_t = -math.inf
        self._prev_sp_t = -math.inf
        self._last_sp: Setpoint | None = None
        self._last_att_t = -math.inf
        self._ap_att: Setpoint | None = None
        self._vz_int = 0.0
        self._ground_time = LANDED_HYSTERESIS_S
        self._on_ground = True
        self._airborne_since_arm = False
        self._armed_t = 0.0
        self._landed_t = 0.0
        self._failsafe_action_t = math.inf
        self._target: list[float] | None = None
        self._goal: list[float] | None = None
        self._yaw_hold = home_yaw_rad
        self._rtl_phase = 0
        self._plant_off = True
        plant.set_motors_off()

    # --- reporting ------------------------------------------------------------------------------------------

    def say(self, severity: int, text: str) -> None:
        self.outbox.append((severity, text))          # the server chunks texts > 50 characters
        self.events.append((self._t, text))

    @property
    def prearm_reasons(self) -> list[str]:
        reasons = []
        if self.params["MOCK_PREARM_FAIL"]:
            reasons.append(self.prearm_fail_reason or "injected failure (MOCK_PREARM_FAIL)")
        if self.battery.remaining < BATTERY_MIN_ARM:
            reasons.append("low battery")
        return reasons

    @property
    def prearm_ok(self) -> bool:
        return not self.prearm_reasons

    @property
    def in_air(self) -> bool:
        return self.landed_state != mav.MAV_LANDED_STATE_ON_GROUND

    def offboard_available(self, t_s: float) -> bool:
        """A setpoint stream (> 2 Hz) is present: the last setpoint is recent enough."""
        window = min(STREAM_MAX_GAP_S, self.params["COM_OF_LOSS_T"]) if self.px4 else STREAM_MAX_GAP_S
        return t_s - self._last_sp_t <= window

    # --- arming ---------------------------------------------------------------------------------------------

    def arm(self, t_s: float, force: float = 0.0) -> tuple[int, str | None]:
        """MAV_CMD_COMPONENT_ARM_DISARM param1 = 1. Returns (MAV_RESULT, refusal reason)."""
        self._t = t_s
        if self.armed:
            return mav.MAV_RESULT_ACCEPTED, None
        forced = _magic(force) in (FORCE_MAGIC_PX4, FORCE_ARM_MAGIC_AP)
        reasons = [] if forced else list(self.prearm_reasons)
        if not forced and self.px4 and self.mode is Mode.OFFBOARD and not self.offboard_available(t_s):
            reasons.append("no offboard signal")
        if not forced and self.in_air:
            reasons.append("vehicle not landed")
        if reasons:
            prefix = "Arming denied: " if self.px4 else "PreArm: "
            for r in reasons:
                self.say(SEV_CRITICAL, prefix + r)
            return self.p.refused_result, reasons[0]
        self.armed = True
        self._armed_t = t_s
        self._airborne_since_arm = False
        self._vz_int = 0.0
        self.say(SEV_INFO, "Armed by external command" if self.px4 else "Arming motors")
        self._enter_mode_guidance(t_s)
        return mav.MAV_RESULT_ACCEPTED, None

    def disarm(self, t_s: float, force: float = 0.0, reason: str = "external command") -> tuple[int, str | None]:
        self._t = t_s
        if not self.armed:
            return mav.MAV_RESULT_ACCEPTED, None
        if self.in_air and _magic(force) != FORCE_MAGIC_PX4:
            self.say(SEV_CRITICAL, "Disarming denied: not landed")
            return self.p.refused_result, "not landed"
        self._do_disarm(reason)
        return mav.MAV_RESULT_ACCEPTED, None

    def _do_disarm(self, reason: str) -> None:
        self.armed = False
        self.failsafe = None
        self._failsafe_action_t = math.inf
        self._motors_off()
        self.say(SEV_INFO, f"Disarmed by {reason}" if self.px4 else "Disarming motors")

    # --- modes ----------------------------------------------------------------------------------------------

    def set_mode(self, t_s: float, mode: Mode | None) -> tuple[int, str | None]:
        """DO_SET_MODE / SET_MODE. None = a mode the mock does not fly."""
        self._t = t_s
        if mode is None:
            self.say(SEV_WARNING, "Mode change denied: unsupported mode")
            return (mav.MAV_RESULT_UNSUPPORTED if self.px4 else mav.MAV_RESULT_FAILED), "unsupported mode"
        if mode is Mode.OFFBOARD and not self.offboard_available(t_s):
            self.say(SEV_CRITICAL, "Switching to Offboard is currently not available")
            return self.p.refused_result, "no offboard signal"
        if mode in (Mode.TAKEOFF,) and not self.px4:
            return mav.MAV_RESULT_FAILED, "unsupported mode"
        if mode is self.mode:
            return mav.MAV_RESULT_ACCEPTED, None
        self.failsafe = None
        self._failsafe_action_t = math.inf
        self._switch(t_s, mode)
        return mav.MAV_RESULT_ACCEPTED, None

    def takeoff(self, t_s: float, altitude_amsl_m: float, home_alt_m: float) -> tuple[int, str | None]:
        """MAV_CMD_NAV_TAKEOFF. PX4: param7 AMSL (NaN -> MIS_TAKEOFF_ALT); ArduPilot: param7 above home,
        GUIDED and armed only."""
        self._t = t_s
        if self.px4:
            if math.isfinite(altitude_amsl_m):
                rel = altitude_amsl_m - home_alt_m
                if not 0.0 < rel <= 1000.0:
                    return mav.MAV_RESULT_DENIED, "takeoff altitude out of range"
                self._takeoff_alt = rel
            else:
                self._takeoff_alt = self.params["MIS_TAKEOFF_ALT"]
            self.failsafe = None
            self._switch(t_s, Mode.TAKEOFF, force=True)
            return mav.MAV_RESULT_ACCEPTED, None
        if self.mode is not Mode.GUIDED or not self.armed or self.in_air:
            return mav.MAV_RESULT_FAILED, "takeoff needs GUIDED, armed, landed"
        rel = altitude_amsl_m if math.isfinite(altitude_amsl_m) else 0.0
        if not 0.0 < rel <= 1000.0:
            return mav.MAV_RESULT_FAILED, "takeoff altitude out of range"
        self._takeoff_alt = rel
        self._ap_takeoff(t_s, rel)
        return mav.MAV_RESULT_ACCEPTED, None

    def land(self, t_s: float) -> tuple[int, str | None]:
        self._t = t_s
        self.failsafe = None
        self._switch(t_s, Mode.LAND)
        return mav.MAV_RESULT_ACCEPTED, None

    def rtl(self, t_s: float) -> tuple[int, str | None]:
        self._t = t_s
        self.failsafe = None
        self._switch(t_s, Mode.RTL)
        return mav.MAV_RESULT_ACCEPTED, None

    def _switch(self, t_s: float, mode: Mode, force: bool = False) -> None:
        if mode is self.mode and not force:
            return
        self.mode = mode
        self._enter_mode_guidance(t_s)

    # --- setpoints ------------------------------------------------------------------------------------------

    def setpoint(self, t_s: float, sp: Setpoint) -> bool:
        """A validated external setpoint arrived. Returns False if this personality/mode refuses its kind."""
        self._t = t_s
        if not self.px4 and sp.kind in ("attitude", "rates"):
            if self.mode not in self.p.offboard_modes:
                return False
            self._last_att_t = t_s
            self._ap_att = sp
        self._prev_sp_t, self._last_sp_t = self._last_sp_t, t_s
        self._last_sp = sp
        if self.armed and self.mode in self.p.offboard_modes:
            self._apply(sp)
        return True

    def _apply(self, sp: Setpoint) -> None:
        plant = self.plant
        self._plant_off = False
        k = sp.kind
        if k == "position":
            plant.set_position_target(sp.position, sp.velocity, sp.acceleration, sp.yaw)
            self._ap_att = None
        elif not self.px4 and k in ("attitude", "rates") and not (int(self.params["GUID_OPTIONS"]) & 8):
            self._fly_ap_climb_rate(sp)
        elif k == "attitude":
            plant.set_attitude_target(sp.q, sp.thrust, sp.rates_ff)
        elif k == "rates":
            plant.set_rates_target(sp.rates, sp.thrust)
        elif k == "torque":
            plant.set_torque_target(sp.torque, sp.thrust)

    def _fly_ap_climb_rate(self, sp: Setpoint) -> None:
        """ArduPilot guided attitude: thrust field is a climb-rate demand; hold it with a small PI on vz."""
        up = self.params["WPNAV_SPEED_UP"] / 100.0
        dn = self.params["WPNAV_SPEED_DN"] / 100.0
        th = sp.thrust
        climb = (th - 0.5) * 2.0 * up if th >= 0.5 else (th - 0.5) * 2.0 * dn
        vz = self.plant.dynamics.velocity_tuple[2]
        err = vz + climb                          # NED: climbing means vz = -climb
        self._vz_int = max(-0.2, min(0.2, self._vz_int + 0.05 * err * TICK_S))
        q = sp.q if sp.q is not None else self.plant.dynamics.quaternion_tuple
        w, x, y, _ = q
        cos_tilt = max(0.5, 1.0 - 2.0 * (x * x + y * y))
        thrust = (self.plant.vehicle.hover_thrust * (1.0 + 0.25 * err) + self._vz_int) / cos_tilt
        thrust = max(0.0, min(1.0, thrust))
        if sp.kind == "rates":
            self.plant.set_rates_target(sp.rates, thrust)
        else:
            self.plant.set_attitude_target(q, thrust, sp.rates_ff)

    # --- periodic -------------------------------------------------------------------------------------------

    def tick(self, t_s: float) -> None:
        """Advance the commander to simulated time t_s (call every TICK_S)."""
        self._t = t_s
        plant = self.plant
        dyn = plant.dynamics
        thrust_frac = plant.last_thrust_n / plant.vehicle.max_total_thrust_n if self.armed else 0.0
        self.battery.update(TICK_S, thrust_frac)
        self._update_landed(t_s, dyn.on_ground)
        if not self.armed:
            if not self._plant_off:
                self._motors_off()
            return
        # auto-disarm
        if self._airborne_since_arm:
            lim = self.params["COM_DISARM_LAND"] if self.px4 else 2.0
            if lim > 0 and not self.in_air and t_s - self._landed_t >= lim:
                self._do_disarm("auto disarm on land" if self.px4 else "land")
                return
        else:
            lim = self.params["COM_DISARM_PRFLT"] if self.px4 else 10.0
            if lim > 0 and t_s - self._armed_t >= lim and self.mode is not Mode.TAKEOFF:
                self._do_disarm("auto preflight disarming")
                return
        mode = self.mode
        if mode in self.p.offboard_modes:
            self._tick_offboard(t_s)
        elif mode is Mode.TAKEOFF:
            self._tick_takeoff(t_s)
        elif mode is Mode.LAND:
            self._tick_land(t_s)
        elif mode is Mode.RTL:
            self._tick_rtl(t_s)
        else:
            self._tick_hold(t_s)
        if self.failsafe is not None and t_s >= self._failsafe_action_t:
            self._failsafe_action(t_s)

    def _low_thrust(self) -> bool:
        """PX4's land detector's low-thrust condition: the collective thrust (normalized, MPC_THR_HOVER at m g) at
        most MPC_THR_MIN + LNDMC_LOW_T_THR * (MPC_THR_HOVER - MPC_THR_MIN); motors off counts as low."""
        if not self.armed or self._plant_off:
            return True
        p = self.params
        hover, low = p["MPC_THR_HOVER"], p["MPC_THR_MIN"]
        limit = low + p["LNDMC_LOW_T_THR"] * (hover - low)
        plant = self.plant
        return plant.last_thrust_n / (plant.vehicle.mass_kg * GRAVITY_M_S2) * hover <= limit

    def _update_landed(self, t_s: float, on_ground: bool) -> None:
        if on_ground and self.px4 and not self._low_thrust():
            self._ground_time = 0.0      # PX4: ground contact needs low thrust (a vehicle pushing up is not landed)
        elif on_ground:
            self._ground_time += TICK_S
        else:
            self._ground_time = 0.0
            if self.armed:
                self._airborne_since_arm = True
        landed = self._ground_time >= LANDED_HYSTERESIS_S
        was_in_air = self.in_air
        if landed:
            if was_in_air:
                self._landed_t = t_s
                if self.armed:
                    self.say(SEV_INFO, "Landing detected")
            self.landed_state = mav.MAV_LANDED_STATE_ON_GROUND
        elif self.mode is Mode.TAKEOFF:
            self.landed_state = mav.MAV_LANDED_STATE_TAKEOFF
        elif self.mode is Mode.LAND or (self.mode is Mode.RTL and self._rtl_phase == 1):
            self.landed_state = mav.MAV_LANDED_STATE_LANDING
        else:
            if not was_in_air and self.armed:
                self.say(SEV_INFO, "Takeoff detected")
            self.landed_state = mav.MAV_LANDED_STATE_IN_AIR

    def _tick_offboard(self, t_s: float) -> None:
        if self.px4:
            if t_s - self._last_sp_t > self.params["COM_OF_LOSS_T"]:
                self.failsafe = "offboard_loss"
                self._failsafe_action_t = t_s + self.params["COM_FAIL_ACT_T"]
                self.say(SEV_CRITICAL, "Failsafe activated: no offboard signal, Hold")
                self._switch(t_s, Mode.HOLD)
            return
        # ArduPilot guided
        if self._ap_att is not None:
            if t_s - self._last_att_t > self.params["GUID_TIMEOUT"]:
                yaw = _yaw(self.plant.dynamics.quaternion_tuple)
                level = Setpoint("attitude", thrust=0.5, q=_yaw_quat(yaw))
                self._fly_ap_climb_rate(level)
            elif not (int(self.params["GUID_OPTIONS"]) & 8):
                self._fly_ap_climb_rate(self._ap_att)
        elif self._target is not None and self._goal is not None:
            self._ramp_target(self.params["MPC_TKO_SPEED"])

    def _failsafe_action(self, t_s: float) -> None:
        act = int(self.params["COM_OBL_RC_ACT"])
        self._failsafe_action_t = math.inf
        if act == 5:
            return
        if act in (6, 7):
            self.say(SEV_CRITICAL, "Failsafe: " + ("terminate" if act == 6 else "disarm"))
            self._do_disarm("failsafe")
            return
        mode = Mode.RTL if act == 3 else Mode.LAND
        self.say(SEV_CRITICAL, f"Failsafe: {'Return' if act == 3 else 'Land'}")
        self._switch(t_s, mode)

    # --- guidance of the autopilot's own modes -------------------------------------------------------------

    def _enter_mode_guidance(self, t_s: float) -> None:
        """Initialise the position-controller targets when a mode starts (or on arming)."""
        if not self.armed:
            self._motors_off()
            return
        dyn = self.plant.dynamics
        pos = list(dyn.position_tuple)
        self._yaw_hold = _yaw(dyn.quaternion_tuple)
        self._target, self._goal = None, None
        mode = self.mode
        if mode in self.p.offboard_modes:
            if self._last_sp is not None and self.offboard_available(t_s) and (
                    self.px4 or self._last_sp.kind == "position" or self._ap_att is not None):
                self._apply(self._last_sp)
            elif not self.px4:
                self._ap_att = None
                self._hold_here(pos)
            return
        if mode is Mode.TAKEOFF:
            alt = getattr(self, "_takeoff_alt", self.params["MIS_TAKEOFF_ALT"])
            self._target = pos
            self._goal = [pos[0], pos[1], -alt]
        elif mode is Mode.LAND:
            self._target = pos
            self._goal = [pos[0], pos[1], pos[2] + 1000.0]
        elif mode is Mode.RTL:
            self._rtl_phase = 0
            self._target = pos
            self._goal = [0.0, 0.0, min(pos[2], -2.0)]
        else:
            self._hold_here(pos)

    def _hold_here(self, pos: list[float]) -> None:
        if not self.in_air:
            self._motors_off()
            self._target = None
            return
        self._target = list(pos)
        self._goal = None
        self._send_target((0.0, 0.0, 0.0))

    def _ap_takeoff(self, t_s: float, rel_alt: float) -> None:
        pos = list(self.plant.dynamics.position_tuple)
        self._ap_att = None
        self._target = pos
        self._goal = [pos[0], pos[1], -rel_alt]
        self._ramp_target(self.params["MPC_TKO_SPEED"])

    def _tick_hold(self, t_s: float) -> None:
        if self._target is None:
            if self.in_air:
                self._hold_here(list(self.plant.dynamics.position_tuple))
            elif not self._plant_off:
                self._motors_off()

    def _tick_takeoff(self, t_s: float) -> None:
        goal = self._goal
        done = self._ramp_target(self.params["MPC_TKO_SPEED"])
        z = self.plant.dynamics.position_tuple[2]
        if done and goal is not None and abs(z - goal[2]) < 0.15:
            self.say(SEV_INFO, "Takeoff complete, Hold")
            self._switch(t_s, Mode.HOLD)

    def _tick_land(self, t_s: float) -> None:
        if not self.in_air and self._airborne_since_arm:
            if not self._plant_off:
                self._motors_off()
            return
        if not self.in_air and not self._airborne_since_arm:
            if not self._plant_off:
                self._motors_off()
            return
        self._ramp_target(self.params["MPC_LAND_SPEED"])

    def _tick_rtl(self, t_s: float) -> None:
        if self._rtl_phase == 0:
            goal = self._goal
            done = self._ramp_target(5.0)
            p = self.plant.dynamics.position_tuple
            if done and goal is not None and math.hypot(p[0] - goal[0], p[1] - goal[1]) < 0.5:
                self._rtl_phase = 1
                self._target = list(p)
                self._goal = [p[0], p[1], p[2] + 1000.0]
        else:
            self._tick_land(t_s)

    def _ramp_target(self, speed_m_s: float) -> bool:
        """Move the position target toward the goal at speed_m_s; True once it is there."""
        tgt, goal = self._target, self._goal
        d = [g - c for g, c in zip(goal, tgt)]
        dist = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        step = speed_m_s * TICK_S
        if dist <= step:
            self._target = list(goal)
            self._send_target((0.0, 0.0, 0.0))
            return True
        k = step / dist
        self._target = [c + k * e for c, e in zip(tgt, d)]
        self._send_target(tuple(speed_m_s * e / dist for e in d))
        return False

    def _send_target(self, vel_ff: tuple) -> None:
        self._plant_off = False
        self.plant.set_position_target(tuple(self._target), vel_ff, None, self._yaw_hold)

    def _motors_off(self) -> None:
        self._plant_off = True
        self.plant.set_motors_off()


def _magic(v: float) -> int:
    """A command parameter as an integer code (NaN / inf -> 0)."""
    return int(round(v)) if math.isfinite(v) and abs(v) < 2 ** 31 else 0


def _yaw(q: Sequence[float]) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _yaw_quat(yaw: float) -> tuple:
    return (math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0))


__all__ = ["Commander", "Setpoint", "Param", "ParamTable", "Battery", "TICK_S", "GRAVITY_M_S2"]
