"""What the mock autopilot does with what it receives: parsing and counting of datagrams, dispatch of messages
(commands, modes, setpoints with validation, parameters, TIMESYNC), signing rejections. server.py, which owns
the socket, the faults and time, hands it the datagrams that pass the rx faults; it answers, reads the clock and
releases the lockstep gate through the server's `Endpoint` (endpoint.py) and never sees the server itself.

Setpoints (accepted in OFFBOARD for PX4, GUIDED / GUIDED_NOGPS for ArduPilot):
  SET_ATTITUDE_TARGET as PX4 reads type_mask: bit 7 (128) clear -> attitude q + thrust (yaw-rate feed-forward
  if bit 2 clear); else bits 0 and 1 clear -> body rates + thrust (yaw rate 0 if bit 2 set); bit 6 (64) set ->
  thrust not given, i.e. 0 as PX4 leaves it. thrust is normalized collective thrust 0..1 (ArduPilot: climb rate
  unless GUID_OPTIONS bit 3).
  SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED): position / velocity / acceleration per axis by type_mask
  bits 0-8, yaw unless bit 10; flown by the Plant's PX4-like cascaded position controller. Yaw rate is ignored.
  SET_ACTUATOR_CONTROL_TARGET (MOCK ONLY: PX4 has dropped it): group_mlx 0, controls[0..2] = roll, pitch, yaw
  torque normalized -1..1 (times VehicleSettings.max_torque_frd_n_m), controls[3] = thrust 0..1.
  Non-finite or out-of-range setpoints (thrust outside 0..1, |q| not ~1, |rate| > 50 rad/s, |pos| > 1e4 m,
  |vel| > 100 m/s, |acc| > 100 m/s^2, torque outside -1..1) are dropped and counted (`stats.setpoints_rejected`).
  In lockstep a setpoint's timestamp answers the state sample it was computed from (clock.py).

Parsing: unsigned datagrams that are clean MAVLink 2 go through the lean codec (offboard/mavcodec.py), which
gives pymavlink's messages, except SET_ATTITUDE_TARGET (the lockstep answer), which it gives as its wire-order
values (no message object); everything else (signing on, MAVLink 1, anything malformed) through pymavlink.
Malformed, truncated or wrong-CRC datagrams are dropped and counted per peer (`stats`), never raised. Every
datagram handed to the parser lands in exactly one of stats.dgram_ok / dgram_bad / dgram_unknown (unknown
message id) / dgram_rejected (signing), so rx_datagrams == those four + fault-dropped + in flight - duplicated.

Signing rejections (`MockOptions.signing_key`, offboard/mavsign.py): an unsigned, badly signed or replayed packet
of a type not in the allow-list (default HEARTBEAT, RADIO_STATUS) is dropped before any handler, counted
(stats.signing) and announced by STATUSTEXT at most once per second of mock time ("Rejected unsigned
COMMAND_LONG from 127.0.0.1:PORT"; texts longer than 50 characters go out as MAVLink 2 STATUSTEXT chunks).
"""
from __future__ import annotations

import math
import struct
import sys
from typing import Callable

from pymavlink.dialects.v20 import common as mav

from offboard.mavcodec import wire_index, wire_values_for
from offboard.mavsign import is_signing_rejection

from .commander import Setpoint
from .personality import Mode
from .endpoint import Endpoint
from .stats import PeerStats, Stats
from .streams import MSG_LPN, Streams

ANSWER_IDS = (mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
              mav.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET)
REJECT_ANNOUNCE_US = 1_000_000
# the lockstep answer comes as wire-order values (the lean codec's hot path, no message object): field positions
_SAT = mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
_VALUES_IDS = frozenset((_SAT,))
_SAT_T, _SAT_SYS, _SAT_COMP, _SAT_MASK, _SAT_Q, _SAT_RATES, _SAT_THRUST = (wire_index(_SAT, f) for f in (
    "time_boot_ms", "target_system", "target_component", "type_mask", "q", "body_roll_rate", "thrust"))


class Intake:
    """Message intake of one mock: its parser, the handler table and the signing-rejection announcer.

    Counts into `stats`; reads simulated time, the lockstep gate, home and identity from the endpoint; answers
    through ep.send / ep.statustext and the Streams packers. parser: a pymavlink MAVLink object of the
    endpoint dialect (robust_parsing, signing configured if any); codec: the lean codec (offboard/mavcodec.py),
    None with signing (pymavlink then checks every packet)."""

    def __init__(self, ep: Endpoint, streams: Streams, parser, codec, stats: Stats, signing=None) -> None:
        self._ep = ep
        self._clock = ep.clock
        self._parser = parser
        self._codec = codec
        self._msg_classes = ep.dialect.mavlink_map
        self._wire_values = wire_values_for(ep.dialect)
        self._mav = ep.mav
        self._send = ep.send
        self._add_peer = ep.add_peer
        self._known_peers: set = set()
        self._streams = streams
        self.stats = stats
        self.signing = signing
        self.commander = ep.commander
        self.personality = ep.personality
        self._reject_announce_us = -REJECT_ANNOUNCE_US
        self._reject_suppressed = 0
        self._handlers = {
            mav.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            mav.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            mav.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            mav.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: self._on_set_attitude_target,
            mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self._on_set_position_target,
            mav.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET: self._on_set_actuator_control_target,
            mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            mav.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            mav.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
            mav.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._on_mission_request_list,
            mav.MAVLINK_MSG_ID_MISSION_COUNT: self._on_mission_count,
            mav.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: self._on_mission_clear_all,
            mav.MAVLINK_MSG_ID_MISSION_REQUEST_INT: self._on_mission_request_item,
            mav.MAVLINK_MSG_ID_MISSION_REQUEST: self._on_mission_request_item,
        }
        self._values_handlers = {_SAT: self._attitude_target}    # the same messages as wire-order values

    def process_datagram(self, data: bytes, addr) -> None:
        """Parse one datagram from addr, count it (exactly one of stats.dgram_*), dispatch its messages."""
        stats = self.stats
        stats.rx_parsed += 1
        peer = stats.peers.get(addr)
        if peer is None:
            peer = stats.peers[addr] = PeerStats()
        p = self._parser
        codec = self._codec
        msgs = codec.parse(data, p, _VALUES_IDS) if codec is not None else None    # clean unsigned v2: lean codec
        if msgs is not None:
            bad = 0
        else:
            p.buf = bytearray()
            p.buf_index = 0
            p.expected_length = 8
            p.have_prefix_error = False
            try:
                msgs = p.parse_buffer(data) or ()
            except Exception:                    # robust_parsing should prevent this; never let it escape
                msgs = ()
            bad = 1 if p.buf_len() > 0 or not msgs else 0     # truncated / unparsable / empty datagram
        unknown = rejected = 0
        for m in msgs:
            if type(m) is tuple:                 # the lean codec's values of a _VALUES_IDS message (the answer)
                msg_id, arg = m[0], m[3]
                h = self._values_handlers.get(msg_id)
            else:
                msg_id, arg = m.get_msgId(), m
                h = self._handlers.get(msg_id)
            if msg_id < 0:
                if msg_id == mav.MAVLINK_MSG_ID_BAD_DATA:   # bad prefix, CRC, length, or refused by signing
                    if self.signing is not None and is_signing_rejection(m):
                        rejected += 1
                        self._on_signing_rejection(peer, addr)
                    else:
                        bad += 1
                else:
                    unknown += 1
                continue
            peer.rx_ok += 1
            stats.rx_ok += 1
            if addr not in self._known_peers:
                self._known_peers.add(addr)
                self._add_peer(addr)
            if h is not None:
                try:
                    h(arg, peer)
                except Exception as exc:         # a handler bug must not kill the endpoint
                    stats.rx_bad += 1
                    print(f"mock-autopilot: error handling {self._msg_classes[msg_id].msgname}: {exc!r}",
                          file=sys.stderr)
        if bad:
            peer.rx_bad += bad
            stats.rx_bad += bad
            stats.dgram_bad += 1
        elif rejected:
            stats.dgram_rejected += 1
        elif unknown:
            stats.dgram_unknown += 1
        else:
            stats.dgram_ok += 1
        if unknown:
            stats.rx_unknown += unknown
        if self.commander.outbox:
            self._ep.flush_texts()

    def _on_signing_rejection(self, peer: PeerStats, addr) -> None:
        """Count it; STATUSTEXT at most once per second of mock time (with the number suppressed since)."""
        r = self.signing.take_rejection()
        peer.signing_rejected += 1
        t_us = self._clock.t_us
        if t_us - self._reject_announce_us < REJECT_ANNOUNCE_US:
            self._reject_suppressed += 1
            return
        self._reject_announce_us = t_us
        what = f"{r.reason} {r.msg_name}" if r is not None else "packet"
        host, port = addr[0], addr[1]
        text = f"Rejected {what} from {host}:{port}"
        if self._reject_suppressed:
            text += f" (+{self._reject_suppressed} since)"
            self._reject_suppressed = 0
        self._ep.statustext(4, text)
        if self._ep.announce:
            print(f"mock-autopilot: {text}", flush=True)

    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        ep = self._ep
        if target_system not in (0, ep.sysid):
            self.stats.ignored_other_system += 1
            return False
        return target_component is None or target_component in (0, ep.compid)

    def _on_heartbeat(self, m, peer: PeerStats) -> None:
        peer.sysid = m.get_srcSystem()

    def _on_timesync(self, m, peer: PeerStats) -> None:
        if m.tc1 == 0:
            self._send(self._mav.timesync_encode(self._clock.t_us * 1000, m.ts1))

    # commands

    def _on_command_long(self, m, peer: PeerStats) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        self._command(m, m.command, (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7))

    def _on_command_int(self, m, peer: PeerStats) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        self._command(m, m.command, (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z))

    def _command(self, m, command: int, p: tuple) -> None:
        try:
            result, after = self._execute(command, p)
        except (ValueError, OverflowError, TypeError):      # malformed parameters (NaN where a number is due)
            result, after = mav.MAV_RESULT_DENIED, None
        key = (command, result)
        self.stats.commands[key] = self.stats.commands.get(key, 0) + 1
        self._send(self._mav.command_ack_encode(command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))
        if after is not None:
            after()

    def _execute(self, command: int, p: tuple) -> tuple[int, Callable | None]:
        c = self.commander
        t = self._clock.t_s
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                return c.arm(t, p[1])[0], None
            return c.disarm(t, p[1])[0], None
        if command == mav.MAV_CMD_DO_SET_MODE:
            mode = self.personality.decode_mode(p[0], p[1], p[2])
            return c.set_mode(t, mode)[0], None
        if command == mav.MAV_CMD_NAV_TAKEOFF:
            return c.takeoff(t, p[6], self._ep.home[2])[0], None
        if command == mav.MAV_CMD_NAV_LAND:
            return c.land(t)[0], None
        if command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return c.rtl(t)[0], None
        if command == mav.MAV_CMD_NAV_LOITER_UNLIM:
            return c.set_mode(t, Mode.HOLD)[0], None
        if command == mav.MAV_CMD_NAV_GUIDED_ENABLE and self.personality.name == "px4":
            return c.set_mode(t, Mode.OFFBOARD if p[0] > 0.5 else Mode.HOLD)[0], None
        if command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._streams.set_interval(int(p[0]), p[1]), None
        if command == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = int(p[0])
            if msg_id not in self._streams.table:
                return mav.MAV_RESULT_DENIED, None
            iv = self._streams.table[msg_id][0]
            return mav.MAV_RESULT_ACCEPTED, lambda: self._send(
                self._mav.message_interval_encode(msg_id, iv if iv > 0 else -1))
        if command == mav.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int(p[0]))
        if command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return mav.MAV_RESULT_ACCEPTED, self._streams.emit_autopilot_version
        if command == mav.MAV_CMD_GET_HOME_POSITION:
            return mav.MAV_RESULT_ACCEPTED, self._streams.emit_home_position
        return mav.MAV_RESULT_UNSUPPORTED, None

    def _request_message(self, msg_id: int) -> tuple[int, Callable | None]:
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return mav.MAV_RESULT_ACCEPTED, self._streams.emit_autopilot_version
        if msg_id == MSG_LPN:
            return mav.MAV_RESULT_ACCEPTED, lambda: self._streams.emit_sample(resend=True)
        if msg_id in self._streams.emitters:
            return mav.MAV_RESULT_ACCEPTED, self._streams.emitters[msg_id]
        return mav.MAV_RESULT_UNSUPPORTED, None

    def _on_set_mode(self, m, peer: PeerStats) -> None:
        if not self._for_us(m.target_system):
            return
        main, sub = self.personality.split_custom_mode(m.custom_mode)
        result, _ = self.commander.set_mode(self._clock.t_s, self.personality.decode_mode(m.base_mode, main, sub))
        command = mav.MAV_CMD_DO_SET_MODE if self.personality.name == "px4" else mav.MAVLINK_MSG_ID_SET_MODE
        self._send(self._mav.command_ack_encode(command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))

    # setpoints

    def _reject(self, peer: PeerStats, reason: str) -> None:
        st = self.stats
        st.setpoints_rejected += 1
        peer.setpoints_rejected += 1
        st.reject_reasons[reason] = st.reject_reasons.get(reason, 0) + 1

    def _setpoint(self, peer: PeerStats, t_ms: int, sp: Setpoint | None, reason: str | None) -> None:
        self.stats.setpoints += 1
        peer.setpoints += 1
        if sp is None:
            self._reject(peer, reason or "invalid")
        elif not self.commander.setpoint(self._clock.t_s, sp):
            self._reject(peer, "not accepted in this mode")
        gate = self._ep.gate
        if gate is not None and gate.answer(t_ms):
            self._ep.answered()

    def _on_set_attitude_target(self, m, peer: PeerStats) -> None:
        """Read by pymavlink (signed link, MAVLink 1): as its wire-order values."""
        self._attitude_target(self._wire_values(m), peer)

    def _attitude_target(self, v: tuple, peer: PeerStats) -> None:
        """SET_ATTITUDE_TARGET as its wire-order values (offboard.mavcodec.wire_index)."""
        if not self._for_us(v[_SAT_SYS], v[_SAT_COMP]):
            return
        sp, reason = decode_attitude_target(v[_SAT_MASK], v[_SAT_Q:_SAT_Q + 4], v[_SAT_RATES], v[_SAT_RATES + 1],
                                            v[_SAT_RATES + 2], v[_SAT_THRUST])
        self._setpoint(peer, v[_SAT_T], sp, reason)

    def _on_set_position_target(self, m, peer: PeerStats) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        sp, reason = decode_position_target(m.coordinate_frame, m.type_mask, (m.x, m.y, m.z),
                                            (m.vx, m.vy, m.vz), (m.afx, m.afy, m.afz), m.yaw)
        self._setpoint(peer, m.time_boot_ms, sp, reason)

    def _on_set_actuator_control_target(self, m, peer: PeerStats) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        sp, reason = decode_actuator_control(m.group_mlx, m.controls)
        self._setpoint(peer, m.time_usec // 1000, sp, reason)

    # parameters

    def _send_param(self, prm) -> None:
        table = self.commander.params
        self._send(self._mav.param_value_encode(prm.name.encode(), table.wire_value(prm), prm.type,
                                                len(table.visible), table.index(prm)))

    def _on_param_request_list(self, m, peer: PeerStats) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        for prm in self.commander.params.visible:
            self._send_param(prm)

    def _on_param_request_read(self, m, peer: PeerStats) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        table = self.commander.params
        if m.param_index >= 0:
            if m.param_index < len(table.visible):
                self._send_param(table.visible[m.param_index])
            return
        prm = table.get(_param_name(m.param_id))
        if prm is not None:
            self._send_param(prm)

    def _on_param_set(self, m, peer: PeerStats) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        table = self.commander.params
        name = _param_name(m.param_id)
        prm = table.get(name)
        if prm is None:
            self._ep.statustext(4, f"unknown parameter {name}")
            return
        value = table.decode(prm, m.param_value, m.param_type)
        if value is None:
            self._ep.statustext(4, f"{name}: value out of range [{prm.min:g}, {prm.max:g}]")
        else:
            table.set(name, value)
        self._send_param(prm)


    # mission protocol: the mock stores no mission, geofence or rally points, and says so the way PX4 does for an
    # empty vehicle (a ground station's start-up reads all three lists and reports a failed transfer otherwise)

    def _on_mission_request_list(self, m, peer: PeerStats) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        self._send(self._mav.mission_count_encode(m.get_srcSystem(), m.get_srcComponent(), 0,
                                                  getattr(m, "mission_type", 0)))

    def _on_mission_count(self, m, peer: PeerStats) -> None:
        """An upload: an empty list (clearing) is accepted; items are refused, the mock has nowhere to fly them."""
        if not self._for_us(m.target_system, m.target_component):
            return
        result = mav.MAV_MISSION_ACCEPTED if m.count == 0 else mav.MAV_MISSION_UNSUPPORTED
        if m.count:
            self._ep.statustext(4, "mock: missions, geofences and rally points are not stored")
        self._send(self._mav.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(), result,
                                                getattr(m, "mission_type", 0)))

    def _on_mission_clear_all(self, m, peer: PeerStats) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        self._send(self._mav.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(), mav.MAV_MISSION_ACCEPTED,
                                                getattr(m, "mission_type", 0)))

    def _on_mission_request_item(self, m, peer: PeerStats) -> None:
        """An item of an empty list: there is none."""
        if not self._for_us(m.target_system, m.target_component):
            return
        self._send(self._mav.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(),
                                                mav.MAV_MISSION_INVALID_SEQUENCE, getattr(m, "mission_type", 0)))


# --- setpoint decoding (pure) -------------------------------------------------------------------------------------

MAX_RATE_RAD_S = 50.0
MAX_POS_M = 1e4
MAX_VEL_M_S = 100.0
MAX_ACC_M_S2 = 100.0


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


def decode_attitude_target(type_mask: int, q, roll_rate: float, pitch_rate: float, yaw_rate: float,
                           thrust: float) -> tuple[Setpoint | None, str | None]:
    """SET_ATTITUDE_TARGET -> Setpoint as PX4 reads type_mask (see module docstring); (None, reason) if invalid."""
    use_att = not (type_mask & 128)
    use_rates = not (type_mask & 1) and not (type_mask & 2)
    yaw_rate_given = not (type_mask & 4)
    if type_mask & 64:
        thrust = 0.0
    isfinite = math.isfinite
    if not isfinite(thrust) or not 0.0 <= thrust <= 1.0:
        return None, "thrust outside 0..1"
    if use_att:                                  # (scalar code: this runs for every lockstep answer)
        w, x, y, z = q
        if not (isfinite(w) and isfinite(x) and isfinite(y) and isfinite(z)):
            return None, "non-finite quaternion"
        n = math.sqrt(w * w + x * x + y * y + z * z)
        if abs(n - 1.0) > 0.1:
            return None, "quaternion not normalized"
        ff = None
        if yaw_rate_given:
            if not isfinite(yaw_rate) or abs(yaw_rate) > MAX_RATE_RAD_S:
                return None, "body rate out of range"
            ff = (0.0, 0.0, float(yaw_rate))
        return Setpoint("attitude", thrust=float(thrust), q=(w / n, x / n, y / n, z / n), rates_ff=ff), None
    if use_rates:
        r = (roll_rate, pitch_rate, yaw_rate if yaw_rate_given else 0.0)
        if not _finite(*r) or max(abs(v) for v in r) > MAX_RATE_RAD_S:
            return None, "body rate out of range"
        return Setpoint("rates", thrust=float(thrust), rates=tuple(float(v) for v in r)), None
    return None, "type_mask ignores attitude and rates"


def _axes(vals, mask: int, shift: int, limit: float) -> tuple[tuple | None, bool]:
    out = []
    for i, v in enumerate(vals):
        if mask & (1 << (shift + i)):
            out.append(None)
        elif not math.isfinite(v) or abs(v) > limit:
            return None, False
        else:
            out.append(float(v))
    return (None if all(v is None for v in out) else tuple(out)), True


def decode_position_target(frame: int, type_mask: int, pos, vel, acc,
                           yaw: float) -> tuple[Setpoint | None, str | None]:
    """SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) -> Setpoint; (None, reason) if invalid."""
    if frame != mav.MAV_FRAME_LOCAL_NED:
        return None, "unsupported coordinate frame"
    if type_mask & 512:
        return None, "force setpoints unsupported"
    p, ok_p = _axes(pos, type_mask, 0, MAX_POS_M)
    v, ok_v = _axes(vel, type_mask, 3, MAX_VEL_M_S)
    a, ok_a = _axes(acc, type_mask, 6, MAX_ACC_M_S2)
    if not (ok_p and ok_v and ok_a):
        return None, "position/velocity/acceleration out of range"
    if p is None and v is None and a is None:
        return None, "type_mask ignores everything"
    y = None
    if not type_mask & 1024:
        if not math.isfinite(yaw) or abs(yaw) > 4 * math.pi:
            return None, "yaw out of range"
        y = float(yaw)
    return Setpoint("position", position=p, velocity=v, acceleration=a, yaw=y), None


def decode_actuator_control(group: int, controls) -> tuple[Setpoint | None, str | None]:
    """SET_ACTUATOR_CONTROL_TARGET group 0 -> torque Setpoint (mock only); (None, reason) if invalid."""
    if group != 0:
        return None, "unsupported actuator group"
    tx, ty, tz, thrust = controls[0], controls[1], controls[2], controls[3]
    if not _finite(tx, ty, tz, thrust) or max(abs(tx), abs(ty), abs(tz)) > 1.0 or not 0.0 <= thrust <= 1.0:
        return None, "actuator controls out of range"
    return Setpoint("torque", thrust=float(thrust), torque=(float(tx), float(ty), float(tz))), None


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\0", 1)[0].strip()


def _peek_msgid(data: bytes) -> int:
    """Message id of a datagram's first packet from its header bytes (-1 if it does not start like MAVLink)."""
    n = len(data)
    if n >= 10 and data[0] == 0xFD:
        return data[7] | (data[8] << 8) | (data[9] << 16)
    if n >= 6 and data[0] == 0xFE:
        return data[5]
    return -1


def _peek_answer_ms(data: bytes) -> int | None:
    """time_boot_ms of a datagram's first packet if it is a lockstep answer (a setpoint), else None."""
    msg_id = _peek_msgid(data)
    if msg_id not in ANSWER_IDS:
        return None
    if data[0] == 0xFD:
        plen, start = data[1], 10
    else:
        plen, start = data[1], 6
    payload = bytes(data[start:start + plen]) + b"\0" * 8      # MAVLink 2 drops trailing zero bytes
    if msg_id == mav.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET:
        return struct.unpack_from("<Q", payload)[0] // 1000
    return struct.unpack_from("<I", payload)[0]

