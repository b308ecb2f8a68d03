"""Autopilot personalities: how PX4 and ArduPilot Copter name and encode flight modes on the wire.

The commander works with the internal `Mode` names below; a personality turns them into HEARTBEAT fields
(autopilot type, base_mode flags, custom_mode) and turns DO_SET_MODE / SET_MODE requests back into a `Mode`.

PX4 (src/modules/commander/px4_custom_mode.h): custom_mode = main_mode << 16 | sub_mode << 24, main modes
MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7; AUTO sub modes READY 1, TAKEOFF 2,
LOITER 3 (Hold), MISSION 4, RTL 5, LAND 6.
ArduPilot Copter (ArduCopter/mode.h): custom_mode is the mode number, STABILIZE 0, ACRO 1, ALT_HOLD 2, AUTO 3,
GUIDED 4, LOITER 5, RTL 6, CIRCLE 7, LAND 9, POSHOLD 16, BRAKE 17, GUIDED_NOGPS 20.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav


class Mode(enum.Enum):
    """Internal flight modes of the mock (what the commander does, independent of the wire encoding)."""
    MANUAL = "MANUAL"            # no RC in the mock: flown like POSITION with centred sticks
    STABILIZED = "STABILIZED"
    ALTITUDE = "ALTITUDE"
    POSITION = "POSITION"
    HOLD = "HOLD"                # PX4 AUTO.LOITER, ArduPilot LOITER / BRAKE
    TAKEOFF = "TAKEOFF"
    LAND = "LAND"
    RTL = "RTL"
    OFFBOARD = "OFFBOARD"        # PX4 OFFBOARD
    GUIDED = "GUIDED"            # ArduPilot GUIDED
    GUIDED_NOGPS = "GUIDED_NOGPS"


#: modes in which the mock holds position with the position controller (no RC, sticks centred)
POSITION_LIKE = frozenset({Mode.MANUAL, Mode.STABILIZED, Mode.ALTITUDE, Mode.POSITION, Mode.HOLD})

PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 5, 6, 7
PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION, PX4_AUTO_RTL, PX4_AUTO_LAND = 1, 2, 3, 4, 5, 6

_PX4_ENCODE: dict[Mode, tuple[int, int]] = {
    Mode.MANUAL: (PX4_MAIN_MANUAL, 0),
    Mode.STABILIZED: (PX4_MAIN_STABILIZED, 0),
    Mode.ALTITUDE: (PX4_MAIN_ALTCTL, 0),
    Mode.POSITION: (PX4_MAIN_POSCTL, 0),
    Mode.HOLD: (PX4_MAIN_AUTO, PX4_AUTO_LOITER),
    Mode.TAKEOFF: (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF),
    Mode.LAND: (PX4_MAIN_AUTO, PX4_AUTO_LAND),
    Mode.RTL: (PX4_MAIN_AUTO, PX4_AUTO_RTL),
    Mode.OFFBOARD: (PX4_MAIN_OFFBOARD, 0),
}

AP_STABILIZE, AP_ALT_HOLD, AP_GUIDED, AP_LOITER, AP_RTL, AP_LAND = 0, 2, 4, 5, 6, 9
AP_POSHOLD, AP_BRAKE, AP_GUIDED_NOGPS = 16, 17, 20

_AP_ENCODE: dict[Mode, int] = {
    Mode.STABILIZED: AP_STABILIZE, Mode.ALTITUDE: AP_ALT_HOLD, Mode.GUIDED: AP_GUIDED, Mode.HOLD: AP_LOITER,
    Mode.RTL: AP_RTL, Mode.LAND: AP_LAND, Mode.POSITION: AP_POSHOLD, Mode.GUIDED_NOGPS: AP_GUIDED_NOGPS,
}
_AP_DECODE: dict[int, Mode] = {v: k for k, v in _AP_ENCODE.items()}
_AP_DECODE[AP_BRAKE] = Mode.HOLD


@dataclass(frozen=True)
class Personality:
    """Wire identity of one autopilot family."""
    name: str                     # "px4" | "ardupilot"
    autopilot_type: int           # MAV_AUTOPILOT_*
    initial_mode: Mode
    offboard_modes: frozenset     # modes in which external setpoints fly the vehicle
    refused_result: int           # MAV_RESULT for a refused arm / mode switch
    int_params_bytewise: bool     # PX4 sends INT32 params bytewise in PARAM_VALUE; ArduPilot casts

    def encode_mode(self, mode: Mode, armed: bool) -> tuple[int, int]:
        """(base_mode, custom_mode) for HEARTBEAT."""
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if mode not in (Mode.MANUAL,):
            base |= mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        if mode in (Mode.HOLD, Mode.TAKEOFF, Mode.LAND, Mode.RTL, Mode.OFFBOARD, Mode.GUIDED, Mode.GUIDED_NOGPS):
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
            if self.name == "px4":
                base |= mav.MAV_MODE_FLAG_AUTO_ENABLED
        if self.name == "px4":
            main, sub = _PX4_ENCODE[mode]
            return base, (main << 16) | (sub << 24)
        return base, _AP_ENCODE.get(mode, AP_STABILIZE)

    def decode_mode(self, base_mode: float, custom_main: float, custom_sub: float = 0.0) -> Mode | None:
        """Mode asked for by DO_SET_MODE (param1, param2, param3) or SET_MODE (base_mode, custom_mode split).
        None if the mock does not know or fly that mode."""
        try:
            main, sub = int(custom_main), int(custom_sub)
        except (ValueError, OverflowError):
            return None
        if self.name == "px4":
            if main == PX4_MAIN_AUTO:
                return {PX4_AUTO_TAKEOFF: Mode.TAKEOFF, PX4_AUTO_LOITER: Mode.HOLD, PX4_AUTO_LAND: Mode.LAND,
                        PX4_AUTO_RTL: Mode.RTL, PX4_AUTO_READY: Mode.HOLD}.get(sub)
            return {PX4_MAIN_MANUAL: Mode.MANUAL, PX4_MAIN_ALTCTL: Mode.ALTITUDE, PX4_MAIN_POSCTL: Mode.POSITION,
                    PX4_MAIN_OFFBOARD: Mode.OFFBOARD, PX4_MAIN_STABILIZED: Mode.STABILIZED}.get(main)
        return _AP_DECODE.get(main)

    def split_custom_mode(self, custom_mode: int) -> tuple[int, int]:
        """SET_MODE.custom_mode -> (main, sub) as DO_SET_MODE carries them."""
        if self.name == "px4":
            return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return custom_mode, 0


PX4 = Personality("px4", mav.MAV_AUTOPILOT_PX4, Mode.HOLD, frozenset({Mode.OFFBOARD}),
                  mav.MAV_RESULT_TEMPORARILY_REJECTED, True)
ARDUPILOT = Personality("ardupilot", mav.MAV_AUTOPILOT_ARDUPILOTMEGA, Mode.STABILIZED,
                        frozenset({Mode.GUIDED, Mode.GUIDED_NOGPS}), mav.MAV_RESULT_FAILED, False)


def personality(name: str) -> Personality:
    """'px4' or 'ardupilot'."""
    try:
        return {"px4": PX4, "ardupilot": ARDUPILOT}[name]
    except KeyError:
        raise ValueError(f"autopilot: {name!r} is not one of px4, ardupilot") from None
