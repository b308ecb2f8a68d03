"""The mock autopilot's MAVLink endpoint over UDP (asyncio DatagramProtocol + pymavlink parse/pack).

Wire behaviour (PX4 SITL unless `autopilot="ardupilot"`): system id 1, component id 1; binds UDP 14580 and
sends everything to the remote address (default 127.0.0.1:14540) and to every peer that has sent it a valid
MAVLink packet. All timestamps are SIMULATED time (see clock.py).

Streams (PX4 mavlink_main.cpp MAVLINK_MODE_ONBOARD rates; change them with MAV_CMD_SET_MESSAGE_INTERVAL):
  HEARTBEAT 1 Hz, ATTITUDE 100 Hz, ATTITUDE_QUATERNION 50 Hz, LOCAL_POSITION_NED 30 Hz, ODOMETRY 30 Hz,
  GLOBAL_POSITION_INT 50 Hz (flat earth around the home position), ALTITUDE 10 Hz, EXTENDED_SYS_STATE 5 Hz,
  SYS_STATUS 5 Hz (MAV_SYS_STATUS_PREARM_CHECK health bit = pre-arm checks pass; battery), HOME_POSITION 0.5 Hz,
  BATTERY_STATUS 0.5 Hz, DEBUG_VECT 10 Hz (two messages, see below). TIMESYNC requests are answered.
  A STATE SAMPLE (ATTITUDE_QUATERNION, ODOMETRY, LOCAL_POSITION_NED with one timestamp) goes out at the
  LOCAL_POSITION_NED rate; a message sent in a sample restarts its own stream timer, so it is not sent twice.
  ODOMETRY: frame LOCAL_NED, child frame BODY_FRD, position NED, velocity in body FRD (as PX4), body rates.
  LOCAL_POSITION_NED: position and velocity NED.

True disturbance (mock only, for logs and plots): DEBUG_VECT name "DIST_F" = disturbance force in N, world NED
(injected force + aerodynamic drag incl. wind), and "DIST_T" = disturbance torque in N m, body FRD (injected
torque + rotational damping); time_usec = simulated time.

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

Malformed, truncated or wrong-CRC datagrams are dropped and counted per peer (`stats`), never raised. Every
datagram handed to the parser lands in exactly one of stats.dgram_ok / dgram_bad / dgram_unknown (unknown
message id) / dgram_rejected (signing), so rx_datagrams == those four + fault-dropped + in flight - duplicated.

Signing (`MockOptions.signing_key`, offboard/mavsign.py): everything sent is signed; an unsigned, badly signed
or replayed packet of a type not in the allow-list (default HEARTBEAT, RADIO_STATUS) is dropped before any
handler, counted (stats.signing) and announced by STATUSTEXT at most once per second of mock time
("Rejected unsigned COMMAND_LONG from 127.0.0.1:PORT"; texts longer than 50 characters go out as MAVLink 2
STATUSTEXT chunks). The signing timestamp is persisted next to the key at start and stop.

Fault injection (`MockOptions.faults`, faults.py): seeded loss / delay / jitter / duplicate / reorder / blackout
on the datagrams received (before parsing) and sent, in MOCK time (simulated time, also in real-time mode).
In lockstep the gate follows the datagrams as they are delivered (see clock.py, "Lockstep under faults").
Before the first lockstep answer (simulated time frozen) the delays run on the wall clock (clock.py 10.).

Python API:
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, lockstep=True))
    await mock.start()            # bound; mock.port is the real port
    ...                           # or: async with MockAutopilot(opts) as mock: ...
    await mock.stop()
    await run(opts)               # until stop_event / cancel (the CLI)
"""
from __future__ import annotations

import asyncio
import math
import socket
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mav_ap
from pymavlink.dialects.v20 import common as mav

from offboard.mavsign import Signing, SigningStats, is_signing_rejection
from offboard.paths import bundled_config

from .clock import LockstepGate, RealTimePacer
from .commander import TICK_S, Commander, Setpoint
from .faults import FaultCounts, FaultSettings, FaultyLink
from .personality import Mode, personality

DEFAULT_VEHICLE = bundled_config("vehicles/x500.yaml")     # ./configs, the checkout, or the installed share
EARTH_RADIUS_M = 6378137.0
WALL_TICK_S = 0.002            # real-time mode: wall period of the stepping loop

# (message name, id, default onboard rate Hz)
STREAMS: list[tuple[str, int, float]] = [
    ("HEARTBEAT", mav.MAVLINK_MSG_ID_HEARTBEAT, 1.0),
    ("ATTITUDE", mav.MAVLINK_MSG_ID_ATTITUDE, 100.0),
    ("ATTITUDE_QUATERNION", mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 50.0),
    ("LOCAL_POSITION_NED", mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 30.0),
    ("ODOMETRY", mav.MAVLINK_MSG_ID_ODOMETRY, 30.0),
    ("GLOBAL_POSITION_INT", mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50.0),
    ("ALTITUDE", mav.MAVLINK_MSG_ID_ALTITUDE, 10.0),
    ("EXTENDED_SYS_STATE", mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0),
    ("SYS_STATUS", mav.MAVLINK_MSG_ID_SYS_STATUS, 5.0),
    ("HOME_POSITION", mav.MAVLINK_MSG_ID_HOME_POSITION, 0.5),
    ("BATTERY_STATUS", mav.MAVLINK_MSG_ID_BATTERY_STATUS, 0.5),
    ("DEBUG_VECT", mav.MAVLINK_MSG_ID_DEBUG_VECT, 10.0),
]
MSG_LPN, MSG_AQ, MSG_ODOM = (mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                             mav.MAVLINK_MSG_ID_ODOMETRY)
ONE_SHOT = {mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION}
ANSWER_IDS = (mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
              mav.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET)
LOCKSTEP_MAX_SKIPS = 3         # lockstep under faults: unanswered delivered samples skipped before free-running
REJECT_ANNOUNCE_US = 1_000_000
STATUSTEXT_LEN = 50

_SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
            | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mav.MAV_SYS_STATUS_SENSOR_GPS
            | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mav.MAV_SYS_STATUS_AHRS | mav.MAV_SYS_STATUS_SENSOR_BATTERY)
_NAN21 = [math.nan] + [0.0] * 20


@dataclass
class MockOptions:
    """Everything `mock-autopilot` takes on its command line (units SI; addresses (host, port))."""
    vehicle_path: str | Path | None = None          # default configs/vehicles/x500.yaml
    scenario_path: str | Path | None = None         # offboard.settings.ScenarioFile: disturbance, seed, vehicle
    vehicle: object | None = None                   # a VehicleSettings object (overrides vehicle_path)
    disturbance: object | None = None               # a DisturbanceSettings object (overrides the scenario's)
    autopilot: str = "px4"
    bind: tuple[str, int] = ("127.0.0.1", 14580)
    remote: tuple[str, int] | None = ("127.0.0.1", 14540)
    speed: float = 1.0
    lockstep: bool = False
    lockstep_grace_s: float = 0.3
    lockstep_idle_speed: float = 1.0
    seed: int | None = None
    prearm_fail: str | None = None
    physics_dt_s: float = 0.001
    home_lat_deg: float = 47.397742                 # PX4 SITL default home (Zurich)
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    sysid: int = 1
    compid: int = 1
    announce: bool = False                          # print 'mock-autopilot: listening on HOST:PORT' on start
    signing_key: str | Path | None = None           # key file (offboard.mavsign); None = no signing
    allow_unsigned: tuple | None = None             # message names accepted unsigned (None: HEARTBEAT, RADIO_STATUS)
    signing_persist: bool = True                    # keep the signing timestamp in KEY.timestamp
    signing_link_id: int = 0
    faults: FaultSettings | None = None             # link fault injection (None = perfect link)


@dataclass
class PeerStats:
    rx_ok: int = 0
    rx_bad: int = 0
    setpoints: int = 0
    setpoints_rejected: int = 0
    signing_rejected: int = 0
    sysid: int | None = None


@dataclass
class Stats:
    """Intake and output counters (read them from MockAutopilot.stats)."""
    rx_ok: int = 0
    rx_bad: int = 0
    rx_datagrams: int = 0
    tx: int = 0
    setpoints: int = 0
    setpoints_rejected: int = 0
    reject_reasons: dict = field(default_factory=dict)
    ignored_other_system: int = 0
    commands: dict = field(default_factory=dict)     # (command id, MAV_RESULT) -> count
    peers: dict = field(default_factory=dict)        # (host, port) -> PeerStats
    rx_unknown: int = 0                              # messages with an unknown id (not handled)
    rx_parsed: int = 0                               # datagrams handed to the parser (after rx faults)
    dgram_ok: int = 0                                # ... every message in it valid
    dgram_bad: int = 0                               # ... some bytes malformed (bad prefix/length/CRC, truncated)
    dgram_unknown: int = 0                           # ... well-formed, but an unknown message id
    dgram_rejected: int = 0                          # ... a message refused by signing
    signing: SigningStats | None = None              # signing counters (None: signing off)
    faults: dict = field(default_factory=dict)       # "rx" / "tx" -> FaultCounts (empty: no faults)
    lockstep_skipped: int = 0                        # delivered samples nobody answered (faults, see clock.py)
    lockstep_not_expected: int = 0                   # samples dropped / stale on the way out: no answer awaited

    def summary(self) -> str:
        out = (f"rx ok {self.rx_ok}, rx bad {self.rx_bad}, setpoints {self.setpoints} "
               f"(rejected {self.setpoints_rejected}), tx {self.tx}, peers {len(self.peers)}")
        out += (f"; datagrams {self.rx_datagrams} (ok {self.dgram_ok}, bad {self.dgram_bad}, unknown id "
                f"{self.dgram_unknown}, signing-rejected {self.dgram_rejected})")
        if self.signing is not None:
            out += "; " + self.signing.summary()
        for d in ("rx", "tx"):
            c = self.faults.get(d)
            if c is not None:
                out += f"; faults {d}: {c.summary()}"
        if self.faults:
            out += f"; lockstep skipped {self.lockstep_skipped}, not awaited {self.lockstep_not_expected}"
        return out


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, owner: "MockAutopilot") -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr) -> None:
        self.owner._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:   # ICMP port unreachable etc.: a peer went away
        pass


class MockAutopilot:
    """A simulated PX4 / ArduPilot multicopter on a UDP MAVLink endpoint."""

    def __init__(self, options: MockOptions | None = None) -> None:
        from offboard.settings import load_scenario, load_vehicle   # late: keeps `import server` light
        from .disturbance import Disturbances
        from .plant import Plant

        o = options or MockOptions()
        self.options = o
        self.personality = personality(o.autopilot)
        seed = o.seed
        disturbance = o.disturbance
        vehicle = o.vehicle
        if o.scenario_path is not None:
            sc = load_scenario(o.scenario_path)
            vehicle = vehicle or sc.vehicle
            disturbance = disturbance if disturbance is not None else sc.file.disturbance
            seed = sc.file.seed if seed is None else seed
        if vehicle is None:
            vehicle = load_vehicle(o.vehicle_path or DEFAULT_VEHICLE)
        self.vehicle = vehicle
        self.seed = 1 if seed is None else int(seed)
        dist = Disturbances.from_settings(disturbance, self.seed, o.physics_dt_s) if disturbance is not None else None
        self.plant = Plant(vehicle, dist, physics_dt_s=o.physics_dt_s)
        self.commander = Commander(self.plant, self.personality, o.prearm_fail)
        self.stats = Stats()
        dialect = mav if self.personality.name == "px4" else mav_ap
        self._mav = dialect.MAVLink(None, o.sysid, o.compid)
        self._mav.robust_parsing = True
        self._parser = dialect.MAVLink(None, 255, 0)
        self._parser.robust_parsing = True
        self.signing: Signing | None = None
        if o.signing_key is not None:
            self.signing = Signing.from_file(o.signing_key, o.signing_link_id, o.allow_unsigned,
                                             persist=o.signing_persist)
            self.signing.configure(self._mav)
            self.signing.configure(self._parser, sign_outgoing=False)
            self.stats.signing = self.signing.stats
        self._reject_announce_us = -REJECT_ANNOUNCE_US
        self._reject_suppressed = 0
        self._chunk_id = 0
        fs = o.faults
        self._rx_faults = FaultyLink(fs, "rx") if fs is not None and fs.applies_to("rx") else None
        self._tx_faults = FaultyLink(fs, "tx") if fs is not None and fs.applies_to("tx") else None
        self._faulty = self._rx_faults is not None or self._tx_faults is not None
        if self._rx_faults is not None:
            self.stats.faults["rx"] = self._rx_faults.counts
        if self._tx_faults is not None:
            self.stats.faults["tx"] = self._tx_faults.counts
        self._next_release_us = 1 << 62
        self._wall_send = False                      # sends triggered by the wall clock use their own fault streams
        self._stepping = False                       # physics (mock time) is running: no start-up handshake
        self._wall_used = False                      # a fault wall line holds datagrams (clock.py 10.)
        self._last_gated_ms = -1
        self._sample_msgs: dict[int, tuple] = {}     # t_ms -> the sample's messages (for re-sending it)
        self._dt_us = int(round(o.physics_dt_s * 1e6))
        if self._dt_us <= 0 or self._dt_us > 10000:
            raise ValueError(f"physics_dt_s: {o.physics_dt_s!r} must be in (0, 0.01] s")
        self.t_us = 0
        self._next_tick_us = 0
        self._streams: dict[int, list] = {}          # msg id -> [interval_us (0 = off), next_due_us]
        self._emitters: dict[int, Callable[[], None]] = {}
        for name, msg_id, hz in STREAMS:
            self._streams[msg_id] = [self._round_interval(1e6 / hz), 0]
            self._emitters[msg_id] = getattr(self, "_emit_" + name.lower())
        self._default_interval = {m: self._round_interval(1e6 / hz) for _, m, hz in STREAMS}
        self._next_stream_us = 0
        self._sample_sent = False
        self._dests: list = []
        if o.remote is not None:
            self._dests.append(tuple(o.remote))
        self._transport: asyncio.DatagramTransport | None = None
        self._task: asyncio.Task | None = None
        self._wake: asyncio.Future | None = None
        self.gate = LockstepGate(o.lockstep_grace_s, o.lockstep_idle_speed) if o.lockstep else None
        self.pacer = RealTimePacer(o.speed)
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
        }
        self._param_queue: list = []
        self.home = (o.home_lat_deg, o.home_lon_deg, o.home_alt_m)
        self._cos_lat = math.cos(math.radians(o.home_lat_deg))

    # --- lifecycle ------------------------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6

    @property
    def address(self) -> tuple[str, int]:
        assert self._transport is not None, "start() first"
        return self._transport.get_extra_info("sockname")[:2]

    @property
    def port(self) -> int:
        return self.address[1]

    async def start(self) -> "MockAutopilot":
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(lambda: _Protocol(self),
                                                                 local_addr=tuple(self.options.bind))
        sock = self._transport.get_extra_info("socket")
        try:     # bursts (fuzzers, several peers) must not overflow the kernel buffer while physics runs
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        except (OSError, AttributeError):
            pass
        if self.signing is not None:
            self._save_signing()
        if self.options.announce:
            host, port = self.address
            print(f"mock-autopilot: listening on {host}:{port}", flush=True)
        self._task = asyncio.ensure_future(self._run())
        return self

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
            self._task = None
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        if self.signing is not None:
            self._save_signing()

    def _save_signing(self) -> None:
        try:
            self.signing.save()
        except OSError as exc:
            print(f"mock-autopilot: warning: cannot save the signing timestamp: {exc}", file=sys.stderr)

    async def __aenter__(self) -> "MockAutopilot":
        return await self.start()

    async def __aexit__(self, *exc) -> None:
        await self.stop()

    def add_remote(self, addr: tuple[str, int]) -> None:
        """Also send everything to addr (as --remote)."""
        addr = tuple(addr)
        if addr not in self._dests:
            self._dests.append(addr)

    # --- the simulation loop --------------------------------------------------------------------------------

    async def _run(self) -> None:
        self._stepping = True
        try:
            self._run_streams()                  # t = 0: first heartbeat, first sample
            self._flush_outbox()
        finally:
            self._stepping = False
        if self.gate is None:
            await self._run_realtime()
        else:
            await self._run_lockstep()

    async def _run_realtime(self) -> None:
        loop = asyncio.get_running_loop()
        pacer = self.pacer
        pacer.rebase(loop.time(), self.t_us)
        while True:
            target = pacer.target_us(loop.time(), self.t_us)
            self._advance_to(target)
            await asyncio.sleep(WALL_TICK_S)

    async def _run_lockstep(self) -> None:
        loop = asyncio.get_running_loop()
        gate = self.gate
        last_hb_wall = loop.time()
        while True:
            if gate.pending_ms is not None:
                # wait for the answer (forever before the first one), re-announcing ourselves meanwhile; before
                # the first answer the faults' wall lines are drained by the wall clock (clock.py 10.)
                t_wait = loop.time()
                t_check = t_wait + gate.grace_s
                while gate.pending_ms is not None:
                    fut = loop.create_future()
                    self._wake = fut
                    t_next = t_check
                    if self._wall_used:
                        t_next = min(t_next, loop.time() + max(0.0, self._next_wall_s() - time.monotonic()))
                    handle = loop.call_at(t_next, _set_if_pending, fut)
                    await fut
                    handle.cancel()
                    self._wake = None
                    if self._wall_used:
                        self._drain_wall()
                    if gate.pending_ms is None:
                        break
                    now = loop.time()
                    if now < t_check:
                        continue
                    t_check = now + gate.grace_s
                    if gate.ever_answered and now - t_wait >= gate.grace_s:
                        if self._faulty and gate.skips < LOCKSTEP_MAX_SKIPS:
                            gate.skip()                  # faults: a delivered sample the peer did not answer
                            self.stats.lockstep_skipped += 1
                            break
                        gate.timed_out()
                        gate.idle.rebase(now, self.t_us)
                        break
                    self._wall_send = True
                    try:
                        if now - last_hb_wall >= 1.0:
                            last_hb_wall = now
                            self._emit_heartbeat()
                        self._resend_pending_sample()
                    finally:
                        self._wall_send = False
            if gate.free_running:
                target = gate.idle.target_us(loop.time(), self.t_us)
                self._advance_to(target, stop_at_sample=True)
                if not self._sample_sent:
                    await asyncio.sleep(WALL_TICK_S)
                else:
                    await asyncio.sleep(0)
                if not gate.free_running:            # an answer came back: lockstep from the next sample on
                    gate.pending_ms = None
            else:
                self._advance_to(None, stop_at_sample=True)
                await asyncio.sleep(0)

    def _advance_to(self, target_us: int | None, stop_at_sample: bool = False) -> None:
        """Step physics until t_us reaches target_us (None: forever) or, if stop_at_sample, a sample went out."""
        if self._wall_used:
            self._unfreeze()
        self._stepping = True
        try:
            self._step_to(target_us, stop_at_sample)
        finally:
            self._stepping = False

    def _step_to(self, target_us: int | None, stop_at_sample: bool) -> None:
        plant_step = self.plant.step
        dt = self._dt_us
        self._sample_sent = False
        while target_us is None or self.t_us + dt <= target_us:
            plant_step()
            t = self.t_us = self.t_us + dt
            if t >= self._next_release_us:
                self._release_due()               # delayed datagrams first: a setpoint due now acts now
            if t >= self._next_tick_us:
                self._next_tick_us += int(TICK_S * 1e6)
                self.commander.tick(t * 1e-6)
                if self.commander.outbox:
                    self._flush_outbox()
            if t >= self._next_stream_us:
                self._run_streams()
            if stop_at_sample and self._sample_sent:
                return

    # --- streams --------------------------------------------------------------------------------------------

    def _round_interval(self, interval_us: float) -> int:
        dt = self._dt_us if hasattr(self, "_dt_us") else 1000
        return max(dt, max(1000, int(round(interval_us / dt)) * dt))

    def _run_streams(self) -> None:
        t = self.t_us
        nxt = 1 << 62
        streams = self._streams
        for msg_id, st in streams.items():
            interval, due = st
            if interval <= 0:
                continue
            if t >= due:
                st[1] = due + interval if due + interval > t else t + interval
                self._emitters[msg_id]()
            if st[1] < nxt:
                nxt = st[1]
        # a sample restarts its members' timers; recompute the minimum after emitters ran
        nxt = min((st[1] for st in streams.values() if st[0] > 0), default=1 << 62)
        self._next_stream_us = nxt

    def set_message_interval(self, msg_id: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, > 0 interval in us. Returns MAV_RESULT."""
        if msg_id not in self._streams:
            return mav.MAV_RESULT_DENIED if msg_id not in mav.mavlink_map else mav.MAV_RESULT_UNSUPPORTED
        if msg_id == MSG_LPN and self.gate is not None and interval_us < 0:
            return mav.MAV_RESULT_DENIED          # lockstep needs the sample stream
        if not math.isfinite(interval_us):
            return mav.MAV_RESULT_DENIED
        st = self._streams[msg_id]
        if interval_us < 0:
            st[0] = 0
        elif interval_us == 0:
            st[0] = self._default_interval[msg_id]
        else:
            st[0] = self._round_interval(interval_us)
        st[1] = self.t_us + st[0]
        if st[0] > 0:
            self._next_stream_us = min(self._next_stream_us, st[1])
        return mav.MAV_RESULT_ACCEPTED

    # --- output ---------------------------------------------------------------------------------------------

    def _send(self, msg, sample_ms: int | None = None) -> None:
        """Pack and send to every destination (through the tx faults, if any). sample_ms: this is the
        LOCAL_POSITION_NED closing the state sample stamped sample_ms (the lockstep gate follows its delivery)."""
        m = self._mav
        buf = msg.pack(m)
        m.seq = (m.seq + 1) & 0xFF
        tr = self._transport
        if tr is None:
            return
        self.stats.tx += 1
        f = self._tx_faults
        if f is None:
            for addr in self._dests:
                tr.sendto(buf, addr)
            if sample_ms is not None:
                self._sample_released(sample_ms)
            return
        hs = self._in_handshake()
        stream = (msg.id, "wall") if self._wall_send or hs else msg.id
        for item, copy in f.push(self.t_us, stream, (buf, sample_ms), time.monotonic() if hs else None):
            self._tx_now(item, copy)
        if hs and f.in_flight:
            self._wall_pushed()
        if f.next_release_us < self._next_release_us:
            self._next_release_us = f.next_release_us

    def _tx_now(self, item: tuple, copy: bool) -> None:
        buf, sample_ms = item
        tr = self._transport
        if tr is None:
            return
        for addr in self._dests:
            tr.sendto(buf, addr)
        if sample_ms is not None and not copy:
            self._sample_released(sample_ms)

    def _sample_released(self, t_ms: int) -> None:
        """A sample's closing LOCAL_POSITION_NED went out on the wire: an answer is due (unless it is stale, i.e.
        overtaken by a newer sample, which a peer must not answer)."""
        if t_ms <= self._last_gated_ms:
            self.stats.lockstep_not_expected += 1
            return
        self._last_gated_ms = t_ms
        self._sample_sent = True
        if self.gate is not None:
            self.gate.sample_sent(t_ms)

    def _release_due(self) -> None:
        """Hand on the delayed datagrams (both directions) whose release time (mock time) has come."""
        t = self.t_us
        rx, tx = self._rx_faults, self._tx_faults
        if tx is not None and tx.next_release_us <= t:
            for item, copy in tx.due(t):
                self._tx_now(item, copy)
        if rx is not None and rx.next_release_us <= t:
            for (data, addr, wall), _ in rx.due(t):
                self._process_rx(data, addr, wall)
        self._next_release_us = min(rx.next_release_us if rx is not None else 1 << 62,
                                    tx.next_release_us if tx is not None else 1 << 62)

    # --- lockstep start-up handshake under faults (clock.py 10.) --------------------------------------------

    def _in_handshake(self) -> bool:
        """Mock time is frozen before the first answer (the peer is still being found)."""
        g = self.gate
        return g is not None and not g.ever_answered and not self._stepping

    def _wall_pushed(self) -> None:
        """A datagram went into a wall line: the waiting loop must wake up for its release."""
        self._wall_used = True
        w = self._wake
        if w is not None and not w.done():
            w.set_result(None)

    def _next_wall_s(self) -> float:
        rx, tx = self._rx_faults, self._tx_faults
        return min(rx.next_wall_s if rx is not None else math.inf, tx.next_wall_s if tx is not None else math.inf)

    def _drain_wall(self) -> None:
        """Frozen clock: hand on the wall-line datagrams whose wall-clock delay is over (at the frozen t_us)."""
        now = time.monotonic()
        rx, tx = self._rx_faults, self._tx_faults
        if tx is not None and tx.next_wall_s <= now:
            for item, copy in tx.due_wall(now):
                self._tx_now(item, copy)
        if rx is not None and rx.next_wall_s <= now:
            for (data, addr, wall), _ in rx.due_wall(now):
                self._process_rx(data, addr, wall)

    def _unfreeze(self) -> None:
        """Mock time moves again: wall-line leftovers go on in mock time (entry + delay)."""
        self._wall_used = False
        for f in (self._rx_faults, self._tx_faults):
            if f is not None:
                f.unfreeze()
                if f.next_release_us < self._next_release_us:
                    self._next_release_us = f.next_release_us

    def _process_rx(self, data: bytes, addr, wall: bool) -> None:
        """A datagram out of the rx faults; one that entered during the handshake answers on the wall streams."""
        if not wall or self._wall_send:
            self._process_datagram(data, addr)
            return
        self._wall_send = True
        try:
            self._process_datagram(data, addr)
        finally:
            self._wall_send = False

    def _resend_pending_sample(self) -> None:
        """Lockstep wait: send the pending sample again (re-packed: new sequence number and signature)."""
        msgs = self._sample_msgs.get(self.gate.pending_ms) if self.gate is not None else None
        if msgs is None:
            self._emit_sample(resend=True)
            return
        for msg in msgs:
            self._send(msg)

    def _flush_outbox(self) -> None:
        out = self.commander.outbox
        while out:
            sev, text = out.pop(0)
            raw = text.encode()
            if len(raw) <= STATUSTEXT_LEN:
                self._send(self._mav.statustext_encode(sev, raw))
                continue
            self._chunk_id = self._chunk_id % 65535 + 1       # MAVLink 2 chunked STATUSTEXT (as PX4)
            chunks = [raw[i:i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)]
            for k, chunk in enumerate(chunks):
                self._send(self._mav.statustext_encode(sev, chunk, self._chunk_id, k))

    def statustext(self, severity: int, text: str) -> None:
        self.commander.say(severity, text)
        self._flush_outbox()

    def _emit_heartbeat(self) -> None:
        c = self.commander
        base, custom = self.personality.encode_mode(c.mode, c.armed)
        if c.failsafe is not None:
            status = mav.MAV_STATE_CRITICAL
        else:
            status = mav.MAV_STATE_ACTIVE if c.armed else mav.MAV_STATE_STANDBY
        self._send(self._mav.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, self.personality.autopilot_type,
                                              base, custom, status, 3))

    def _emit_attitude(self) -> None:
        dyn = self.plant.dynamics
        w, x, y, z = dyn.quaternion_tuple
        p, q, r = dyn.rates_tuple
        roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        self._send(self._mav.attitude_encode(self.t_us // 1000, roll, pitch, yaw, p, q, r))

    def _emit_attitude_quaternion(self) -> None:
        dyn = self.plant.dynamics
        w, x, y, z = dyn.quaternion_tuple
        p, q, r = dyn.rates_tuple
        msg = self._mav.attitude_quaternion_encode(self.t_us // 1000, w, x, y, z, p, q, r)
        self._send(msg)
        return msg

    def _emit_local_position_ned(self) -> None:
        """LOCAL_POSITION_NED's stream is the STATE SAMPLE."""
        self._emit_sample()

    def _emit_sample(self, resend: bool = False) -> None:
        t = self.t_us
        st = self._streams
        aq = self._emit_attitude_quaternion()
        odom = self._emit_odometry()
        dyn = self.plant.dynamics
        px, py, pz = dyn.position_tuple
        vx, vy, vz = dyn.velocity_tuple
        lpn = self._mav.local_position_ned_encode(t // 1000, px, py, pz, vx, vy, vz)
        if resend:
            self._send(lpn)
            return
        t_ms = t // 1000
        if self.gate is not None:
            sm = self._sample_msgs
            sm[t_ms] = (aq, odom, lpn)
            if len(sm) > 256:
                for k in sorted(sm)[:128]:
                    del sm[k]
        self._send(lpn, sample_ms=t_ms)
        for m in (MSG_AQ, MSG_ODOM):
            if st[m][0] > 0:
                st[m][1] = t + st[m][0]

    def _emit_odometry(self) -> None:
        dyn = self.plant.dynamics
        w, x, y, z = dyn.quaternion_tuple
        p, q, r = dyn.rates_tuple
        px, py, pz = dyn.position_tuple
        vn, ve, vd = dyn.velocity_tuple
        # velocity NED -> body FRD: v_b = R^T v_n
        r00 = 1 - 2 * (y * y + z * z); r01 = 2 * (x * y - w * z); r02 = 2 * (x * z + w * y)
        r10 = 2 * (x * y + w * z); r11 = 1 - 2 * (x * x + z * z); r12 = 2 * (y * z - w * x)
        r20 = 2 * (x * z - w * y); r21 = 2 * (y * z + w * x); r22 = 1 - 2 * (x * x + y * y)
        vbx = r00 * vn + r10 * ve + r20 * vd
        vby = r01 * vn + r11 * ve + r21 * vd
        vbz = r02 * vn + r12 * ve + r22 * vd
        msg = self._mav.odometry_encode(self.t_us, mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_FRD,
                                        px, py, pz, (w, x, y, z), vbx, vby, vbz, p, q, r,
                                        _NAN21, _NAN21, 0, mav.MAV_ESTIMATOR_TYPE_NAIVE, 100)
        self._send(msg)
        return msg

    def _latlon(self) -> tuple[int, int, float]:
        px, py, pz = self.plant.dynamics.position_tuple
        lat0, lon0, alt0 = self.home
        lat = lat0 + math.degrees(px / EARTH_RADIUS_M)
        lon = lon0 + math.degrees(py / (EARTH_RADIUS_M * self._cos_lat))
        return int(round(lat * 1e7)), int(round(lon * 1e7)), alt0 - pz

    def _emit_global_position_int(self) -> None:
        lat, lon, alt = self._latlon()
        dyn = self.plant.dynamics
        vn, ve, vd = dyn.velocity_tuple
        w, x, y, z = dyn.quaternion_tuple
        hdg = math.degrees(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))) % 360.0
        rel = -dyn.position_tuple[2]
        self._send(self._mav.global_position_int_encode(
            self.t_us // 1000, lat, lon, int(round(alt * 1000)), int(round(rel * 1000)),
            _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), int(hdg * 100) % 36000))

    def _emit_altitude(self) -> None:
        rel = -self.plant.dynamics.position_tuple[2]
        amsl = self.home[2] + rel
        self._send(self._mav.altitude_encode(self.t_us, amsl, amsl, rel, rel, math.nan, rel))

    def _emit_extended_sys_state(self) -> None:
        self._send(self._mav.extended_sys_state_encode(mav.MAV_VTOL_STATE_MC, self.commander.landed_state))

    def _emit_sys_status(self) -> None:
        c = self.commander
        health = _SENSORS | (mav.MAV_SYS_STATUS_PREARM_CHECK if c.prearm_ok else 0)
        b = c.battery
        self._send(self._mav.sys_status_encode(
            _SENSORS | mav.MAV_SYS_STATUS_PREARM_CHECK, _SENSORS | mav.MAV_SYS_STATUS_PREARM_CHECK, health,
            100, int(b.voltage_v * 1000), int(b.current_a * 100), int(round(b.remaining * 100)),
            0, 0, 0, 0, 0, 0))

    def _emit_home_position(self) -> None:
        lat0, lon0, alt0 = self.home
        self._send(self._mav.home_position_encode(int(round(lat0 * 1e7)), int(round(lon0 * 1e7)),
                                                  int(round(alt0 * 1000)), 0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0),
                                                  0.0, 0.0, 0.0, self.t_us))

    def _emit_battery_status(self) -> None:
        b = self.commander.battery
        cell_mv = int(b.voltage_v * 1000 / b.cells)
        volts = [cell_mv] * b.cells + [65535] * (10 - b.cells)
        self._send(self._mav.battery_status_encode(
            0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 2500, volts, int(b.current_a * 100),
            int(b.used_mah), -1, int(round(b.remaining * 100))))

    def _emit_debug_vect(self) -> None:
        fx, fy, fz = (float(v) for v in self.plant.disturbance_force_ned_n)
        tx, ty, tz = (float(v) for v in self.plant.disturbance_torque_frd_n_m)
        self._send(self._mav.debug_vect_encode(b"DIST_F", self.t_us, fx, fy, fz))
        self._send(self._mav.debug_vect_encode(b"DIST_T", self.t_us, tx, ty, tz))

    def _emit_autopilot_version(self) -> None:
        px4 = self.personality.name == "px4"
        caps = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        if px4:
            caps |= mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | 1024   # 1024: SET_ACTUATOR_TARGET
            version = (1 << 24) | (15 << 16) | (0 << 8) | 255                 # v1.15.0 release
        else:
            caps |= mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            version = (4 << 24) | (5 << 16) | (0 << 8) | 255                  # 4.5.0 official
        self._send(self._mav.autopilot_version_encode(
            caps, version, version, 0, 0, b"mock\0\0\0\0", b"\0" * 8, b"\0" * 8, 0, 0,
            0x4D4F434B00000000 | self.options.sysid))

    # --- intake ---------------------------------------------------------------------------------------------

    def _on_datagram(self, data: bytes, addr) -> None:
        self.stats.rx_datagrams += 1
        f = self._rx_faults
        if f is None:
            self._process_datagram(data, addr)
            return
        try:
            stream = _peek_msgid(data)
            hs = self._in_handshake()
            if hs:                            # frozen before the first answer: wall streams, wall-clock delay
                stream = (stream, "wall")
            now = f.push(self.t_us, stream, (data, addr, hs), time.monotonic() if hs else None)
            if hs and f.in_flight:
                self._wall_pushed()
            if f.next_release_us < self._next_release_us:
                self._next_release_us = f.next_release_us
            if not any(item[0] is data for item, _ in now):
                self._peek_answer(data)       # dropped or delayed: the peer did answer (lockstep must go on)
            for (d, a, w), _ in now:
                self._process_rx(d, a, w)
        except Exception as exc:              # never let a datagram kill the endpoint
            self.stats.rx_bad += 1
            print(f"mock-autopilot: error in rx faults: {exc!r}", file=sys.stderr)

    def _peek_answer(self, data: bytes) -> None:
        """Lockstep under rx faults: a datagram that is dropped or delayed on its way in may still be the answer
        the gate waits for; release the gate on its first message's timestamp (before signature checks: the
        answer only paces simulated time, whether the setpoint acts is decided when it is delivered)."""
        gate = self.gate
        if gate is None or gate.pending_ms is None:
            return
        t_ms = _peek_answer_ms(data)
        if t_ms is not None and gate.answer(t_ms):
            w = self._wake
            if w is not None and not w.done():
                w.set_result(None)

    def _process_datagram(self, data: bytes, addr) -> None:
        stats = self.stats
        stats.rx_parsed += 1
        peer = stats.peers.get(addr)
        if peer is None:
            peer = stats.peers[addr] = PeerStats()
        p = self._parser
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = 8
        p.have_prefix_error = False
        try:
            msgs = p.parse_buffer(data) or ()
        except Exception:                        # robust_parsing should prevent this; never let it escape
            msgs = ()
        bad = 1 if p.buf_len() > 0 or not msgs else 0     # truncated / unparsable / empty datagram
        unknown = rejected = 0
        for m in msgs:
            msg_id = m.get_msgId()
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
            if addr not in self._dests:
                self._dests.append(addr)
            h = self._handlers.get(msg_id)
            if h is not None:
                try:
                    h(m, peer)
                except Exception as exc:         # a handler bug must not kill the endpoint
                    stats.rx_bad += 1
                    print(f"mock-autopilot: error handling {m.get_type()}: {exc!r}", file=sys.stderr)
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
            self._flush_outbox()

    def _on_signing_rejection(self, peer: PeerStats, addr) -> None:
        """Count it; STATUSTEXT at most once per second of mock time (with the number suppressed since)."""
        r = self.signing.take_rejection()
        peer.signing_rejected += 1
        if self.t_us - self._reject_announce_us < REJECT_ANNOUNCE_US:
            self._reject_suppressed += 1
            return
        self._reject_announce_us = self.t_us
        what = f"{r.reason} {r.msg_name}" if r is not None else "packet"
        host, port = addr[0], addr[1]
        text = f"Rejected {what} from {host}:{port}"
        if self._reject_suppressed:
            text += f" (+{self._reject_suppressed} since)"
            self._reject_suppressed = 0
        self.statustext(4, text)
        if self.options.announce:
            print(f"mock-autopilot: {text}", flush=True)

    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        o = self.options
        if target_system not in (0, o.sysid):
            self.stats.ignored_other_system += 1
            return False
        return target_component is None or target_component in (0, o.compid)

    def _on_heartbeat(self, m, peer: PeerStats) -> None:
        peer.sysid = m.get_srcSystem()

    def _on_timesync(self, m, peer: PeerStats) -> None:
        if m.tc1 == 0:
            self._send(self._mav.timesync_encode(self.t_us * 1000, m.ts1))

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
        t = self.t_s
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                return c.arm(t, p[1])[0], None
            return c.disarm(t, p[1])[0], None
        if command == mav.MAV_CMD_DO_SET_MODE:
            mode = self.personality.decode_mode(p[0], p[1], p[2])
            return c.set_mode(t, mode)[0], None
        if command == mav.MAV_CMD_NAV_TAKEOFF:
            return c.takeoff(t, p[6], self.home[2])[0], None
        if command == mav.MAV_CMD_NAV_LAND:
            return c.land(t)[0], None
        if command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return c.rtl(t)[0], None
        if command == mav.MAV_CMD_NAV_LOITER_UNLIM:
            return c.set_mode(t, Mode.HOLD)[0], None
        if command == mav.MAV_CMD_NAV_GUIDED_ENABLE and self.personality.name == "px4":
            return c.set_mode(t, Mode.OFFBOARD if p[0] > 0.5 else Mode.HOLD)[0], None
        if command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self.set_message_interval(int(p[0]), p[1]), None
        if command == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = int(p[0])
            if msg_id not in self._streams:
                return mav.MAV_RESULT_DENIED, None
            iv = self._streams[msg_id][0]
            return mav.MAV_RESULT_ACCEPTED, lambda: self._send(
                self._mav.message_interval_encode(msg_id, iv if iv > 0 else -1))
        if command == mav.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int(p[0]))
        if command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return mav.MAV_RESULT_ACCEPTED, self._emit_autopilot_version
        if command == mav.MAV_CMD_GET_HOME_POSITION:
            return mav.MAV_RESULT_ACCEPTED, self._emit_home_position
        return mav.MAV_RESULT_UNSUPPORTED, None

    def _request_message(self, msg_id: int) -> tuple[int, Callable | None]:
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return mav.MAV_RESULT_ACCEPTED, self._emit_autopilot_version
        if msg_id == MSG_LPN:
            return mav.MAV_RESULT_ACCEPTED, lambda: self._emit_sample(resend=True)
        if msg_id in self._emitters:
            return mav.MAV_RESULT_ACCEPTED, self._emitters[msg_id]
        return mav.MAV_RESULT_UNSUPPORTED, None

    def _on_set_mode(self, m, peer: PeerStats) -> None:
        if not self._for_us(m.target_system):
            return
        main, sub = self.personality.split_custom_mode(m.custom_mode)
        result, _ = self.commander.set_mode(self.t_s, self.personality.decode_mode(m.base_mode, main, sub))
        command = mav.MAV_CMD_DO_SET_MODE if self.personality.name == "px4" else mav.MAVLINK_MSG_ID_SET_MODE
        self._send(self._mav.command_ack_encode(command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))

    # setpoints

    def _reject(self, peer: PeerStats, reason: str) -> None:
        st = self.stats
        st.setpoints_rejected += 1
        peer.setpoints_rejected += 1
        st.reject_reasons[reason] = st.reject_reasons.get(reason, 0) + 1

    def _intake(self, peer: PeerStats, t_ms: int, sp: Setpoint | None, reason: str | None) -> None:
        self.stats.setpoints += 1
        peer.setpoints += 1
        if sp is None:
            self._reject(peer, reason or "invalid")
        elif not self.commander.setpoint(self.t_s, sp):
            self._reject(peer, "not accepted in this mode")
        gate = self.gate
        if gate is not None and gate.answer(t_ms):
            w = self._wake
            if w is not None and not w.done():
                w.set_result(None)

    def _on_set_attitude_target(self, m, peer: PeerStats) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        sp, reason = decode_attitude_target(m.type_mask, m.q, m.body_roll_rate, m.body_pitch_rate,
                                            m.body_yaw_rate, m.thrust)
        self._intake(peer, m.time_boot_ms, sp, reason)

    def _on_set_position_target(self, m, peer: PeerStats) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        sp, reason = decode_position_target(m.coordinate_frame, m.type_mask, (m.x, m.y, m.z),
                                            (m.vx, m.vy, m.vz), (m.afx, m.afy, m.afz), m.yaw)
        self._intake(peer, m.time_boot_ms, sp, reason)

    def _on_set_actuator_control_target(self, m, peer: PeerStats) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        sp, reason = decode_actuator_control(m.group_mlx, m.controls)
        self._intake(peer, m.time_usec // 1000, sp, reason)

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
            self.statustext(4, f"unknown parameter {name}")
            return
        value = table.decode(prm, m.param_value, m.param_type)
        if value is None:
            self.statustext(4, f"{name}: value out of range [{prm.min:g}, {prm.max:g}]")
        else:
            table.set(name, value)
        self._send_param(prm)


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
    if not _finite(thrust) or not 0.0 <= thrust <= 1.0:
        return None, "thrust outside 0..1"
    if use_att:
        if not _finite(*q):
            return None, "non-finite quaternion"
        n = math.sqrt(sum(v * v for v in q))
        if abs(n - 1.0) > 0.1:
            return None, "quaternion not normalized"
        ff = None
        if yaw_rate_given:
            if not _finite(yaw_rate) or abs(yaw_rate) > MAX_RATE_RAD_S:
                return None, "body rate out of range"
            ff = (0.0, 0.0, float(yaw_rate))
        return Setpoint("attitude", thrust=float(thrust), q=tuple(v / n for v in q), rates_ff=ff), None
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


def _i16(v: float) -> int:
    return max(-32768, min(32767, int(round(v))))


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


def _set_if_pending(fut: asyncio.Future) -> None:
    if not fut.done():
        fut.set_result(None)


async def run(options: MockOptions, stop: asyncio.Event | None = None) -> Stats:
    """Run a mock until `stop` is set (or the task is cancelled); returns the counters."""
    mock = MockAutopilot(options)
    await mock.start()
    try:
        if stop is None:
            await asyncio.Event().wait()
        else:
            await stop.wait()
    finally:
        await mock.stop()
    return mock.stats


__all__ = ["MockAutopilot", "MockOptions", "Stats", "PeerStats", "run", "decode_attitude_target",
           "decode_position_target", "decode_actuator_control"]
